"""The sim's config schema: the shared control rate, control_dt, and the /** model overrides."""
import pytest
import yaml

from ctamd_model import ParameterError
from ctamd_sim import EngineSim, load_suite
from ctamd_sim import config as simcfg

ONE = {'valves.names': ['cyl1_intake_a']}


def test_control_step_comes_from_the_shared_rate_unless_control_dt_is_set():
    assert simcfg.resolve()['control_dt'] == 5e-5               # 1/20000, the suite-wide default
    assert simcfg.resolve({'control_rate_hz': 40000.0})['control_dt'] == 2.5e-5
    assert simcfg.resolve({'control_rate_hz': 40000.0, 'control_dt': 1e-4})['control_dt'] == 1e-4
    with pytest.raises(ParameterError, match='control_dt 1e-08 s is below 1e-7 s'):
        simcfg.resolve({'control_dt': 1e-8})
    with pytest.raises(ParameterError, match='sim config control_rate_hz: 0.0 is below the minimum'):
        simcfg.resolve({'control_rate_hz': 0.0})


def test_params_file_model_overrides_apply_on_top_of_the_model_file(tmp_path):
    f = tmp_path / 'engine.yaml'
    f.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'control_rate_hz': 20000.0, 'model': {'drive': {'bus_voltage': 36.0},
                                                                          'actuator': {'Kc': 1.2}}}},
        'sim': {'ros__parameters': ONE}}))
    sim = EngineSim.from_yaml(f)
    assert sim.drive_params.bus_voltage == 36.0 and sim.nominal.Kc == 1.2
    assert sim.suite == load_suite('', {'drive': {'bus_voltage': 36.0}, 'actuator': {'Kc': 1.2}})
    assert EngineSim.from_yaml(f, suite=load_suite()).drive_params.bus_voltage == load_suite().drive.bus_voltage
    shape = {'kind': 'sinusoidal', 'order': 2, 'sign': -1}       # not a ROS override: the model file's
    f.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'model': {'drive': {'bus_voltage': 30},
                                                                       'actuator': {'cogging_shape': shape}}}}}))
    assert EngineSim.from_yaml(f).drive_params.bus_voltage == 30.0
    f.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'model': {'drive': {'topology': 'full_bridge'}}}}}))
    with pytest.raises(ParameterError, match='model.drive.topology: must be one of'):
        EngineSim.from_yaml(f)
    with pytest.raises(ParameterError, match='model override drive'):
        load_suite('', {'drive': {'volts': 1.0}})
    with pytest.raises(ParameterError):
        load_suite('', {'drive': {'bus_voltage': -1.0}})      # ctamd_model validates the physics
