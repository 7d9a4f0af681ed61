"""ctamd_runtime.network: which environments isolate DDS (plain pytest, no ROS)."""
import pytest

from ctamd_runtime.network import isolate, profile_path, refusal, require_isolation


def test_the_shipped_profile_isolates():
    env = isolate({})
    assert profile_path().is_file() and refusal(env) is None


@pytest.mark.parametrize('change, why', [
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': ''}, 'is not set'),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/nonexistent.xml'}, 'not a readable'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, 'LOCALHOST'),
    ({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, 'Fast DDS'),
])
def test_what_is_refused(change, why):
    env = dict(isolate({}), **change)
    assert why in refusal(env)


@pytest.mark.parametrize('whitelist, ok', [('<address>127.0.0.1</address>', True),
                                           ('<address>192.0.2.2</address>', False), ('', False)])
def test_a_udp_transport_must_be_whitelisted_to_loopback(tmp_path, whitelist, ok):
    p = tmp_path / 'p.xml'
    p.write_text(f'''<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><transport_descriptors>
      <transport_descriptor><transport_id>u</transport_id><type>UDPv4</type>
      <interfaceWhiteList>{whitelist}</interfaceWhiteList></transport_descriptor></transport_descriptors>
      <participant profile_name="x" is_default_profile="true"><rtps><userTransports><transport_id>u</transport_id>
      </userTransports><useBuiltinTransports>false</useBuiltinTransports></rtps></participant></profiles>''')
    assert (refusal(dict(isolate({}), FASTRTPS_DEFAULT_PROFILES_FILE=str(p))) is None) == ok


def test_refused_exits_2_and_the_opt_out_warns(capsys):
    with pytest.raises(SystemExit) as e:
        require_isolation('n', {})
    assert e.value.code == 2 and 'refusing to start' in capsys.readouterr().err
    require_isolation('n', {'CTAMD_ALLOW_NETWORK': '1'})
    assert 'WARNING' in capsys.readouterr().err
    assert isolate({'CTAMD_ALLOW_NETWORK': '1'}) == {'CTAMD_ALLOW_NETWORK': '1'}
