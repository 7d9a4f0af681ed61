import sys
from pathlib import Path

# Plain-pytest runs from the source tree (no colcon install needed).
_src = Path(__file__).resolve().parents[2]
for pkg in ('ctamd_sim', 'ctamd_model', 'ctamd_runtime'):
    p = str(_src / pkg)
    if p not in sys.path:
        sys.path.insert(0, p)

import pytest  # noqa: E402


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
