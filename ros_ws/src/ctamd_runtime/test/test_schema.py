"""ctamd_runtime.schema: types from the default, ranges, choices, lists, unknown keys, checks, output."""
import math

import pytest
import yaml

from ctamd_runtime.schema import (SHARED, ConfigError, Param, Schema, flatten, model_overrides,
                                  nest, params_file_section)


def _window(cfg):
    if cfg['win.end'] <= cfg['win.start']:
        raise ConfigError('win.end must exceed win.start')


S = Schema('demo', (
    Param('rate', 20000.0, 'control rate', unit='Hz', lo=1.0, hi=1e6),
    Param('steps', 4, 'sub-steps', lo=1, hi=256),
    Param('enabled', True, 'switch'),
    Param('mode', 'a', 'mode', choices=('a', 'b')),
    Param('order', [1, 3, 4, 2], 'firing order', lo=1, hi=16),
    Param('grid', [1500.0, 6000.0], 'speed grid', unit='rpm', lo=0.0),
    Param('names', [''], "valves ([''] = all)"),
    Param('gain.kp', 1.0, 'position gain', unit='1/s', lo=0.0, live=True),
    Param('win.start', 90.0, 'window start', unit='deg', lo=0.0, hi=720.0),
    Param('win.end', 270.0, 'window end', unit='deg', lo=0.0, hi=720.0),
    Param('opt', None, 'optional value', type=float),
), check=_window)


def test_defaults_resolve_to_typed_values():
    cfg = S.resolve()
    assert cfg == {'rate': 20000.0, 'steps': 4, 'enabled': True, 'mode': 'a', 'order': [1, 3, 4, 2],
                   'grid': [1500.0, 6000.0], 'names': [], 'gain.kp': 1.0, 'win.start': 90.0,
                   'win.end': 270.0, 'opt': None}
    assert [p.type_name for p in S] == ['float', 'int', 'bool', 'str', 'int[]', 'float[]', 'str[]', 'float',
                                        'float', 'float', 'float']
    assert S.live == ('gain.kp',)


def test_nested_and_dotted_user_values_are_converted():
    cfg = S.resolve({'rate': 10000, 'gain': {'kp': 2}, 'grid': [1000, 2000.5], 'names': ['x', ''], 'opt': 3})
    assert cfg['rate'] == 10000.0 and isinstance(cfg['rate'], float)
    assert cfg['gain.kp'] == 2.0 and isinstance(cfg['gain.kp'], float)
    assert cfg['grid'] == [1000.0, 2000.5] and all(isinstance(x, float) for x in cfg['grid'])
    assert cfg['names'] == ['x'] and cfg['opt'] == 3.0
    assert S.resolve({'steps': 8.0})['steps'] == 8        # a whole float is an integer
    assert S.resolve({'names': []})['names'] == []


@pytest.mark.parametrize('user, match', [
    ({'rte': 1.0}, r"unknown key 'rte'; did you mean rate"),
    ({'gain': {'kd': 1.0}}, r"unknown key 'gain.kd'"),
    ({'rate': 0.5}, r'demo config rate: 0.5 is below the minimum 1.0'),
    ({'rate': 2e6}, r'above the maximum'),
    ({'rate': math.nan}, r'expected a finite number'),
    ({'rate': '1'}, r'expected a finite number'),
    ({'rate': True}, r'expected a finite number'),
    ({'steps': 2.5}, r'expected an integer'),
    ({'steps': 0}, r'below the minimum'),
    ({'enabled': 1}, r'expected true/false'),
    ({'mode': 'c'}, r"must be one of \('a', 'b'\)"),
    ({'mode': 3}, r'expected a string'),
    ({'order': [1, 17]}, r'order: 17 is above the maximum 16'),
    ({'order': [1, 2.5]}, r'expected an integer'),
    ({'order': 'abc'}, r'expected a list'),
    ({'names': [1]}, r'expected a string'),
    ({'grid': [-1.0]}, r'below the minimum'),
    ({'win': {'start': 300.0, 'end': 200.0}}, r'demo config: win.end must exceed win.start'),
])
def test_bad_values_raise_one_clear_config_error(user, match):
    with pytest.raises(ConfigError, match=match):
        S.resolve(user)


def test_base_is_overlaid_then_validated():
    base = S.resolve({'rate': 5000.0})
    cfg = S.resolve({'steps': 2}, base=base)
    assert cfg['rate'] == 5000.0 and cfg['steps'] == 2
    with pytest.raises(ConfigError, match='win.end must exceed'):
        S.resolve({'win.start': 500.0}, base=base)
    assert S.check_value('gain.kp', 3) == 3.0
    with pytest.raises(ConfigError, match='below the minimum'):
        S.check_value('gain.kp', -1.0)


@pytest.mark.parametrize('kw, err', [
    (dict(name='x', default=[]), TypeError),              # ROS cannot type an empty list
    (dict(name='x', default=[1, 'a']), TypeError),
    (dict(name='x', default={'a': 1}), TypeError),
    (dict(name='x', default=None), TypeError),            # optional needs type=
    (dict(name='x', default=1.0, type=float), TypeError),
    (dict(name='x', default='s', lo=0.0), TypeError),
    (dict(name='x', default=5.0, lo=10.0), ConfigError),  # the default breaks its own range
    (dict(name='x', default='z', choices=('a',)), ConfigError),
    (dict(name='x', default=1.0, lo=2.0, hi=1.0), ValueError),
    (dict(name='bad-name', default=1.0), ValueError),
    (dict(name='drive.on', default=1.0), ValueError),     # YAML 1.1 would read the key as True
    (dict(name='x', default=math.inf), ConfigError),
])
def test_a_malformed_param_fails_at_import_time(kw, err):
    with pytest.raises(err):
        Param(description='d', **kw)


def test_schema_rejects_duplicates_and_value_section_clashes():
    with pytest.raises(ValueError, match='twice'):
        Schema('s', (Param('a', 1, 'd'), Param('a', 2, 'd')))
    a = Param('a', 1, 'd')
    assert [p.name for p in Schema('s', (a, Schema('t', (a, Param('b', 1, 'd')))))] == ['a', 'b']
    with pytest.raises(ValueError, match='a parameter and a section'):
        Schema('s', (Param('a', 1, 'd'), Param('a.b', 2, 'd')))
    with pytest.raises(TypeError):
        Schema('s', (('a', 1),))


def test_included_schemas_bring_their_params_and_checks():
    inner = Schema('inner', (Param('win.start', 1.0, 'd'), Param('win.end', 2.0, 'd')), check=_window)
    outer = Schema('outer', (inner, Param('x', 1, 'd')))
    assert [p.name for p in outer] == ['win.start', 'win.end', 'x']
    with pytest.raises(ConfigError, match='outer config: win.end must exceed'):
        outer.resolve({'win.start': 3.0})


def test_yaml_reads_back_as_the_defaults_with_the_same_types():
    text = S.to_yaml('demo_node', header='generated')
    assert text.startswith('# generated\ndemo_node:\n  ros__parameters:\n')
    doc = yaml.safe_load(text)
    flat = flatten(doc['demo_node']['ros__parameters'])
    assert flat == {k: v for k, v in S.defaults().items() if k != 'opt'}
    assert [type(v) for v in flat.values()] == [type(v) for k, v in S.defaults().items() if k != 'opt']
    assert S.resolve(flat) == S.resolve()
    # a comment per key with the unit, the rule and live; optional keys commented out
    assert "mode: 'a'" in text and "(one of 'a', 'b')" in text
    assert 'kp: 1.0' in text and 'position gain [1/s] (≥ 0.0) (live)' in text
    assert '# opt: (unset)' in text


def test_yaml_floats_keep_a_decimal_point():
    s = Schema('f', (Param('dt', 5e-5, 'step'), Param('big', 1e22, 'big'), Param('i', 3, 'int')))
    text = s.to_yaml()
    assert 'dt: 5.0e-05' in text and 'big: 1.0e+22' in text and 'i: 3' in text
    assert flatten(yaml.safe_load(text)['f']['ros__parameters']) == {'dt': 5e-5, 'big': 1e22, 'i': 3}


def test_markdown_table_has_a_row_per_param():
    md = S.to_markdown().splitlines()
    assert md[0] == '| name | type | default | unit | range / choices | set at run time | description |'
    assert len(md) == 2 + len(S)
    assert '| `rate` | float | `20000.0` | Hz | 1.0 … 1000000.0 | read-only | control rate |' in md
    assert "| `names` | str[] | `['']` |  |  | read-only | valves ([''] = all) |" in md
    assert '| `gain.kp` | float | `1.0` | 1/s | ≥ 0.0 | live | position gain |' in md
    assert '| `opt` | float | unset |' in md[-1]


def test_shared_keys_and_model_overrides():
    cfg = SHARED.resolve()
    assert cfg['control_rate_hz'] == 20000.0 and cfg['model_file'] == '' and cfg['use_sim_time'] is False
    assert model_overrides(cfg) == {}
    cfg = SHARED.resolve({'model': {'drive': {'bus_voltage': 36, 'topology': 'single_switch'},
                                    'actuator': {'poles': 10}}})
    assert model_overrides(cfg) == {'drive': {'bus_voltage': 36.0, 'topology': 'single_switch'},
                                    'actuator': {'poles': 10}}
    with pytest.raises(ConfigError, match='unknown key'):
        SHARED.resolve({'model': {'drive': {'voltage': 1.0}}})
    with pytest.raises(ConfigError, match='below the minimum'):
        SHARED.resolve({'control_rate_hz': 0.0})


def test_shared_model_keys_are_ctamd_model_fields():
    params = pytest.importorskip('ctamd_model.params')
    import dataclasses
    want = {f'model.{sect}.{f.name}'
            for sect, cls in (('actuator', params.ActuatorParams), ('drive', params.DriveParams),
                              ('limits', params.ValveLimits))
            for f in dataclasses.fields(cls) if f.init and not f.name.endswith('_shape')}
    assert {p.name for p in SHARED if p.name.startswith('model.')} == want
    assert SHARED['model.drive.topology'].choices == params.TOPOLOGIES


def test_params_file_section_and_nest():
    doc = {'/**': {'ros__parameters': {'control_rate_hz': 1000.0, 'model': {'drive': {'bus_voltage': 12.0}}}},
           'demo': {'ros__parameters': {'rate': 5.0}}, '/other': {'ros__parameters': {'rate': 7.0}}}
    assert params_file_section(doc, 'demo') == {'control_rate_hz': 1000.0, 'model.drive.bus_voltage': 12.0,
                                                'rate': 5.0}
    assert params_file_section(doc, 'other')['rate'] == 7.0
    assert nest({'a.b': 1, 'a.c': 2, 'd': 3}) == {'a': {'b': 1, 'c': 2}, 'd': 3}
