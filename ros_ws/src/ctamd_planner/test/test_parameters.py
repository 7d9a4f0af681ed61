"""The planner's parameter schema: defaults, bad values, cross-field rules, what the node builds from it."""
from pathlib import Path

import pytest

from ctamd_model import SuiteParams
from ctamd_planner import parameters
from ctamd_planner.dense_map import MapConfig
from ctamd_planner.service import ServiceConfig
from ctamd_planner.solvers import METHODS
from ctamd_runtime.schema import SHARED, ConfigError

SCHEMA = parameters.SCHEMA


def test_every_own_parameter_is_read_only_and_numbers_have_ranges():
    own = [p for p in SCHEMA if p.name not in SHARED]
    assert len(own) == 31 and not SCHEMA.live
    for p in own:
        if p.scalar_type in (int, float):
            assert p.lo is not None and p.hi is not None, p.name
    assert SCHEMA['method'].choices == METHODS == ('nelder_mead', 'reference', 'collocation', 'baseline')


def test_defaults_are_the_service_defaults():
    cfg = SCHEMA.resolve()
    assert parameters.service_config(cfg) == ServiceConfig()
    fe = parameters.front_end_config(cfg)
    assert (fe.executor_threads, fe.request_timeout, fe.presolve) == (6, 300.0, True)
    assert fe.polish_processes == 1            # the node polishes in a worker process (the in-process default: 0)
    assert fe.grid == (1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0)
    assert parameters.map_config(cfg) == MapConfig()        # one continuation chain per solve worker
    assert parameters.map_config(SCHEMA.resolve({'map.enabled': False})) is None
    assert parameters.map_config(SCHEMA.resolve({'solver_threads': 1})).chains == 1
    assert parameters.cache_dir(cfg, Path('/x')) == Path('/x')
    assert parameters.cache_dir({'cache_dir': '~/plans'}, Path('/x')) == Path.home() / 'plans'


def test_a_zero_sample_rate_means_the_control_rate():
    cfg = SCHEMA.resolve({'sample_rate_hz': 0.0, 'control_rate_hz': 25000.0})
    assert parameters.service_config(cfg).sample_rate_hz == 25000.0


@pytest.mark.parametrize('user, text', [
    ({'method': 'simplex'}, "planner config method: must be one of ('nelder_mead', 'reference', 'collocation', 'baseline')"),
    ({'hump_velocity': 0.5}, 'planner config hump_velocity: 0.5 is above the maximum 0.29'),
    ({'max_evaluations': 2.5}, 'planner config max_evaluations: expected an integer'),
    ({'solver_threads': 0}, 'planner config solver_threads: 0 is below the minimum 1'),
    ({'presolve': 'yes'}, 'planner config presolve: expected true/false'),
    ({'speed_grid_rpm': [3000.0, -1.0]}, 'planner config speed_grid_rpm: -1.0 is below the minimum 1.0'),
    ({'min_speed_rpm': 5000.0, 'max_speed_rpm': 4000.0}, 'min_speed_rpm 5000 must be below max_speed_rpm 4000'),
    ({'max_speed_rpm': 5000.0}, 'speed_grid_rpm holds 6000, outside [100, 5000] rpm'),
    ({'sample_rate_hz': 500.0}, 'sample_rate_hz 500 Hz is outside the sample rates [1000, 1e+06] Hz'),
    ({'sample_rate_hz': 0.0, 'control_rate_hz': 100.0}, 'control_rate_hz (sample_rate_hz is 0) 100 Hz is outside'),
    ({'map': {'min_rpm': 5000.0, 'max_rpm': 4000.0}}, 'map.min_rpm 5000 must be below map.max_rpm 4000'),
    ({'min_speed_rpm': 600.0, 'speed_grid_rpm': [6000.0]}, 'the map [500, 7000] rpm must lie within [600, 20000] rpm'),
    ({'map': {'step_rpm': 1.0}}, 'planner config map.step_rpm: 1.0 is below the minimum 10.0'),
    ({'reference_time_limt': 5.0}, "unknown key 'reference_time_limt'; did you mean reference_time_limit"),
])
def test_bad_values_are_one_line_config_errors(user, text):
    with pytest.raises(ConfigError) as e:
        SCHEMA.resolve(user)
    assert text in str(e.value) and '\n' not in str(e.value)


def test_the_model_comes_from_model_file_with_the_shared_overrides(tmp_path):
    suite, src = parameters.load_model(SCHEMA.resolve())
    assert src.endswith('config/actuator.yaml') and suite.digest() == SuiteParams.from_yaml(Path(src)).digest()
    cfg = SCHEMA.resolve({'model': {'drive': {'bus_voltage': 36.0}, 'limits': {'landing_velocity_max': 0.25}}})
    over, src2 = parameters.load_model(cfg)
    assert over.drive.bus_voltage == 36.0 and over.limits.landing_velocity_max == 0.25
    assert over.actuator == suite.actuator and 'model.* overrides' in src2
    f = tmp_path / 'model.yaml'
    f.write_text('drive:\n  bus_voltage: 48.0\n')
    from_file, src3 = parameters.load_model(SCHEMA.resolve({'model_file': str(f)}))
    assert from_file.drive.bus_voltage == 48.0 and src3 == str(f)
