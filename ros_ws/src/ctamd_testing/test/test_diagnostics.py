"""Diagnostics values read back as typed fields."""
from types import SimpleNamespace as NS

from ctamd_testing.diagnostics import fields, typed, value


def test_values():
    assert value('True') is True and value('False') is False
    assert value('12') == 12 and isinstance(value('12'), int)
    assert value('998.1') == 998.1
    assert value('0.1 0.2 3') == [0.1, 0.2, 3.0]
    assert value("{'intake/open': [1500.0, 6000.0]}") == {'intake/open': [1500.0, 6000.0]}
    assert value('OK') == 'OK' and value('cyl1_intake_b:stuck') == 'cyl1_intake_b:stuck'
    assert value('') == '' and value('{not a literal') == '{not a literal'
    assert value("__import__('os').getcwd()") == "__import__('os').getcwd()"     # data only


def test_status_fields():
    st = NS(level=1, message='warn', values=[NS(key='states', value='5'), NS(key='faults', value='OK')])
    assert fields(st) == {'states': '5', 'faults': 'OK', '_level': 1, '_message': 'warn'}
    assert typed(st) == {'states': 5, 'faults': 'OK', '_level': 1, '_message': 'warn'}
