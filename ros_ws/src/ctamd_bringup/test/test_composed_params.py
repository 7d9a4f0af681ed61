"""The composed engine's parameters: composed of the driver's and the sim's schemas, and the engine
YAML's driver: and sim: sections taken as the separate nodes take them."""
import pytest
import yaml

from ctamd_runtime.schema import SHARED, ConfigError

from ctamd_bringup.composed_params import (COMPOSED, DRIVER, DRIVER_LEFT_OUT, SIM, SIM_LEFT_OUT, from_params_files,
                                      params_files, sub_config)


@pytest.mark.parametrize('prefix,schema,left_out', [('driver', DRIVER, DRIVER_LEFT_OUT), ('sim', SIM, SIM_LEFT_OUT)])
def test_every_parameter_of_the_two_nodes_is_there_once_under_its_section(prefix, schema, left_out):
    for p in schema:
        if p.name in SHARED:
            assert p.name in COMPOSED and f'{prefix}.{p.name}' not in COMPOSED
        elif p.name in left_out:
            assert f'{prefix}.{p.name}' not in COMPOSED
        else:
            q = COMPOSED[f'{prefix}.{p.name}']       # the same rules, under the section's name
            assert (q.default, q.lo, q.hi, q.choices, q.live, q.description) == \
                (p.default, p.lo, p.hi, p.choices, p.live, p.description)
    assert set(left_out) <= {p.name for p in schema}


def test_the_defaults_give_the_separate_nodes_defaults():
    cfg = COMPOSED.resolve()
    for prefix, schema in (('driver', DRIVER), ('sim', SIM)):
        mine = sub_config(cfg, schema, prefix)
        want = schema.resolve()
        assert {k: v for k, v in mine.items() if k != 'use_sim_time'} == \
            {k: v for k, v in want.items() if k != 'use_sim_time'}
    assert cfg['use_sim_time'] is False          # it is the clock


def test_the_driver_s_cross_field_check_still_applies():
    with pytest.raises(ConfigError, match='half the control rate'):
        COMPOSED.resolve({'driver.observer.bandwidth_hz': 15000.0})
    with pytest.raises(ConfigError, match='gas.window_end_deg'):
        COMPOSED.resolve({'sim.gas': {'window_start_deg': 100.0, 'window_end_deg': 50.0}})


def test_the_engine_yaml_driver_and_sim_sections_become_composed_parameters(tmp_path):
    a, b = tmp_path / 'a.yaml', tmp_path / 'b.yaml'
    a.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'use_sim_time': True, 'control_rate_hz': 20000.0}},
        'driver': {'ros__parameters': {'plan_method': 'baseline', 'plans': {'deadband_rpm': 4.0},
                                       'wait_for_subscribers': 2}},
        'sim': {'ros__parameters': {'joint_states_every': 7, 'watchdog_timeout': 60.0, 'crank': {
            'initial_speed_rpm': 3000.0}}},
        'planner': {'ros__parameters': {'max_evaluations': 10}}}))
    b.write_text(yaml.safe_dump({'/driver': {'ros__parameters': {'plan_method': 'reference'}}}))
    got = from_params_files([a, b])
    # the later file wins; the transport's keys (left out) and the suite-wide ones (from /** via rcl) are dropped
    assert got == {'driver.plan_method': 'reference', 'driver.plans.deadband_rpm': 4.0,
                   'sim.joint_states_every': 7, 'sim.crank.initial_speed_rpm': 3000.0}
    assert COMPOSED.resolve(got)['driver.plan_method'] == 'reference'


def test_params_files_are_read_from_the_ros_arguments():
    argv = ['composed', '--params-file', 'not_ros.yaml', '--ros-args', '-r', '__node:=composed', '--params-file',
            'a.yaml', '-p', 'x:=1', '--params-file', 'b.yaml', '--', 'other', '--params-file', 'c.yaml']
    assert params_files(argv) == ['a.yaml', 'b.yaml']
    assert params_files(None) == []
