"""load_suite: one fallback rule, overrides, clear errors."""
from pathlib import Path

import pytest

from ctamd_model import ParameterError, SuiteParams, default_model_file, load_suite

SHIPPED = Path(__file__).resolve().parents[1] / 'config' / 'actuator.yaml'


def test_empty_means_the_shipped_defaults():
    assert load_suite() == load_suite('') == SuiteParams() == SuiteParams.from_yaml(SHIPPED)
    f = default_model_file()
    assert f and SuiteParams.from_yaml(f) == load_suite('')


def test_file_then_overrides_nested_and_dotted(tmp_path):
    f = tmp_path / 'm.yaml'
    f.write_text('actuator: {Kc: 1.26}\ndrive: {topology: single_switch}\n')
    s = load_suite(str(f))
    assert s.actuator.Kc == 1.26 and s.drive.topology == 'single_switch'
    s2 = load_suite(str(f), {'actuator': {'R': 0.07}, 'drive.bus_voltage': 36.0})
    assert (s2.actuator.Kc, s2.actuator.R, s2.drive.bus_voltage, s2.drive.topology) == (1.26, 0.07, 36.0, 'single_switch')
    table = {'kind': 'table', 'angle_e_deg': [-180, -90, 0, 90, 135], 'value': [0.0, -1.0, 0.0, 1.0, 0.7]}
    s3 = load_suite('', {'actuator': {'electrical_shape': table}})     # a shape replaces whole
    assert s3.actuator.electrical_shape.kind == 'table'
    assert load_suite('', {}) == SuiteParams()


def test_ros_parameter_file(tmp_path):
    f = tmp_path / 'engine.yaml'
    f.write_text('/**:\n  ros__parameters:\n    model:\n      actuator: {Kc: 1.3}\n')
    assert load_suite(str(f)).actuator.Kc == 1.3
    assert load_suite(str(f), {'actuator.Kc': 1.2}).actuator.Kc == 1.2


@pytest.mark.parametrize('model_file, overrides, match', [
    ('/nonexistent/model.yaml', None, 'cannot read'),
    ('', {'actuator': {'Kx': 1.0}}, 'Kx'),
    ('', {'actuator.R': -1.0}, 'R must be'),
    ('', {'wheels': 4}, 'wheels'),
    ('', ['actuator'], 'mapping'),
    ('', {'': 1.0}, 'non-empty'),
    (3.0, None, 'path string'),
])
def test_bad_input_is_named(model_file, overrides, match):
    with pytest.raises(ParameterError, match=match):
        load_suite(model_file, overrides)
