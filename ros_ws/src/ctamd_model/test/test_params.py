"""Parameters: Table 1 defaults, YAML loading, and clear errors for bad values."""
import math

import pytest

from ctamd_model import ActuatorParams, DriveParams, ParameterError, SuiteParams, TorqueShape, ValveLimits


def test_table1_defaults_and_derived_values():
    p = ActuatorParams()
    assert p.J_eq == pytest.approx(8.75e-6 + 0.040 * 0.0129 ** 2)
    assert p.pole_pairs == 5
    # ±92° el seat/stop: 184° el = 36.8° mech on a 12.9 mm arm.
    assert p.full_lift == pytest.approx(0.0129 * math.radians(36.8))


@pytest.mark.parametrize('key, value', [
    ('J', 0.0), ('J', -1e-6), ('m', -0.01), ('r', 0.0), ('R', 0.0), ('R', -0.1),
    ('L', 0.0), ('Kt', float('nan')), ('Kc', float('inf')), ('poles', 9), ('poles', 0),
    ('stop_margin_e_deg', -1.0), ('J', 'heavy'),
])
def test_non_physical_actuator_values_are_rejected_by_name(key, value):
    with pytest.raises(ParameterError, match=key):
        ActuatorParams.from_dict({key: value})


def test_unknown_keys_are_named():
    with pytest.raises(ParameterError, match='Kx'):
        ActuatorParams.from_dict({'Kx': 1.0})
    with pytest.raises(ParameterError, match='wheels'):
        SuiteParams.from_dict({'wheels': {}})


@pytest.mark.parametrize('d, match', [
    ({'bus_voltage': 0.0}, 'bus_voltage'), ({'current_limit': -5}, 'current_limit'),
    ({'topology': 'full_bridge'}, 'topology'), ({'current_sign': 0}, 'current_sign'),
])
def test_bad_drive_values(d, match):
    with pytest.raises(ParameterError, match=match):
        DriveParams.from_dict(d)


def test_limits_scale_with_engine_speed_and_reject_bad_speeds():
    lim = ValveLimits()
    assert lim.t_5_95(6000) == pytest.approx(3.5e-3)
    assert lim.t_5_95(3000) == pytest.approx(7.0e-3)
    assert lim.total_time(6000) == pytest.approx(240 / 36000)
    for bad in (0.0, -100.0, float('nan'), float('inf')):
        with pytest.raises(ParameterError, match='engine speed'):
            lim.t_5_95(bad)
    with pytest.raises(ParameterError):
        ValveLimits(max_total_crank_deg=100.0)  # 2.8 ms < 3.5 ms: contradictory


def test_yaml_round_trip_and_digest(tmp_path):
    f = tmp_path / 'a.yaml'
    f.write_text('actuator: {Kc: 1.26}\ndrive: {topology: single_switch}\n')
    s = SuiteParams.from_yaml(f)
    assert s.actuator.Kc == 1.26 and s.actuator.R == 0.0678
    assert s.drive.switches == 1 and s.drive.unipolar
    assert SuiteParams.from_dict(s.to_dict()) == s
    assert s.digest() != SuiteParams().digest()
    assert SuiteParams.from_dict(s.to_dict()).digest() == s.digest()


def test_yaml_errors_name_the_file(tmp_path):
    f = tmp_path / 'bad.yaml'
    f.write_text('actuator: {R: -1}\n')
    with pytest.raises(ParameterError, match='bad.yaml.*R'):
        SuiteParams.from_yaml(f)
    with pytest.raises(ParameterError, match='cannot read'):
        SuiteParams.from_yaml(tmp_path / 'missing.yaml')
    f.write_text('actuator: [unclosed\n')
    with pytest.raises(ParameterError, match='not valid YAML'):
        SuiteParams.from_yaml(f)


def test_packaged_default_yaml_matches_defaults():
    from pathlib import Path
    cfg = Path(__file__).resolve().parents[1] / 'config' / 'actuator.yaml'
    assert SuiteParams.from_yaml(cfg) == SuiteParams()


def test_table_shape_validation():
    with pytest.raises(ParameterError, match='increasing'):
        TorqueShape('table', angle_e_deg=(0, 10, 5, 20), value=(0, 1, 2, 3))
    with pytest.raises(ParameterError, match='equal length'):
        TorqueShape('table', angle_e_deg=(0, 10, 20), value=(0, 1, 2, 3))
    narrow = {'kind': 'table', 'angle_e_deg': [-45, 0, 45, 60], 'value': [0, 1, 0, 1]}
    with pytest.raises(ParameterError, match='cover the stroke'):
        ActuatorParams.from_dict({'cogging_shape': narrow})


def test_model_section_of_a_ros_parameter_file(tmp_path):
    f = tmp_path / 'engine.yaml'
    f.write_text(
        '/**:\n  ros__parameters:\n    use_sim_time: true\n'
        '    model:\n      actuator: {Kc: 1.3}\n      drive: {bus_voltage: 36.0}\n'
        'planner:\n  ros__parameters: {method: nelder_mead}\n')
    s = SuiteParams.from_yaml(f)
    assert s.actuator.Kc == 1.3 and s.drive.bus_voltage == 36.0 and s.limits == ValveLimits()
