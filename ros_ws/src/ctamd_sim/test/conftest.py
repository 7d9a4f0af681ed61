import pytest


def _backends():
    from ctamd_sim import _kernel
    return ['numpy', 'numba'] if _kernel.available() else ['numpy']


@pytest.fixture(autouse=True, params=_backends())
def backend(request, monkeypatch):
    """Run every test on each integrator backend (numba only where it is installed)."""
    from ctamd_sim import config
    orig = config.defaults

    def defaults():
        d = orig()
        d['backend'] = request.param
        return d
    monkeypatch.setattr(config, 'defaults', defaults)
    return request.param
