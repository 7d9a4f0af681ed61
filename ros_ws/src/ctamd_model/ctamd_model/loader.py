"""The one way every node loads the engine model.

``load_suite(model_file, overrides)``: the file's model (a ctamd_model YAML, or a
ROS parameter file whose ``/**`` section holds a ``model`` mapping), with
``overrides`` laid over it key by key.  One fallback rule: ``''`` means the
shipped defaults, ``config/actuator.yaml`` (a test keeps that file equal to the
dataclass defaults, so they are read without a file lookup).
"""
from __future__ import annotations

from pathlib import Path

from .params import ActuatorParams, DriveParams, SuiteParams, ValveLimits
from .shapes import ParameterError

SECTIONS = {'actuator': ActuatorParams, 'drive': DriveParams, 'limits': ValveLimits}
SHIPPED = Path(__file__).resolve().parent.parent / 'config' / 'actuator.yaml'


def default_model_file() -> str:
    """Path of the shipped config/actuator.yaml (installed share dir, else the source tree), or ''."""
    try:
        from ament_index_python.packages import get_package_share_directory
        p = Path(get_package_share_directory('ctamd_model')) / 'config' / 'actuator.yaml'
        if p.is_file():
            return str(p)
    except Exception:   # not installed / no ament index: fall through
        pass
    return str(SHIPPED) if SHIPPED.is_file() else ''


def _merge(base: dict, over: dict, where: str) -> dict:
    out = dict(base)
    for k, v in over.items():
        if not isinstance(k, str) or not k:
            raise ParameterError(f'model overrides{where}: keys must be non-empty strings, got {k!r}')
        head, _, rest = k.partition('.')
        if rest:                                   # dotted key: 'actuator.Kc'
            v, k = {rest: v}, head
        if isinstance(v, dict) and isinstance(out.get(k), dict) and not k.endswith('_shape'):
            out[k] = _merge(out[k], v, f'{where}.{k}')
        else:
            out[k] = v
    return out


def load_suite(model_file: str = '', overrides: dict | None = None) -> SuiteParams:
    """The model of ``model_file`` ('' = the shipped defaults) with ``overrides`` applied.

    overrides: nested ({'actuator': {'Kc': 1.3}}) or dotted ({'actuator.Kc': 1.3}) keys; a
    torque shape given there replaces the file's shape whole.  Raises
    ParameterError naming the file or the key for anything unreadable or non-physical."""
    if not isinstance(model_file, (str, Path)):
        raise ParameterError(f'model_file must be a path string, got {type(model_file).__name__}')
    suite = SuiteParams.from_yaml(Path(model_file).expanduser()) if str(model_file) else SuiteParams()
    if not overrides:
        return suite
    if not isinstance(overrides, dict):
        raise ParameterError(f'model overrides must be a mapping, got {type(overrides).__name__}')
    merged = _merge(suite.to_dict(), overrides, '')
    parts = {}
    for section, cls in SECTIONS.items():
        try:
            parts[section] = cls.from_dict(merged.pop(section))
        except ParameterError as e:
            raise ParameterError(f'model override {section}: {e}') from None
    if merged:
        raise ParameterError(f'model override: unknown sections {sorted(merged)}; known: {sorted(SECTIONS)}')
    return SuiteParams(**parts)
