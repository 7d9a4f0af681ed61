"""Network isolation: the suite's DDS traffic stays on this machine (plain Python, no rclpy).

Measured with the Fast DDS of the ros-jazzy wheels (issue 12 item 21):

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` alone binds UDP sockets on
  0.0.0.0 and on the eth0 address; a participant on eth0 sees the topics.
- LOCALHOST *plus* the loopback profile still opens one socket on 0.0.0.0 and
  one on eth0 (rmw_fastrtps adds locators of its own for LOCALHOST).
- ``SYSTEM_DEFAULT`` plus the profile puts every socket on 127.0.0.1 (and the
  discovery multicast group 239.255.0.1, joined on loopback only); discovery
  and data still work between local processes.
- Fast DDS 2.x reads ``FASTRTPS_DEFAULT_PROFILES_FILE``;
  ``FASTDDS_DEFAULT_PROFILES_FILE`` alone is ignored (all sockets on 0.0.0.0).

So the rule is: the profile (config/fastdds_loopback.xml of this package) through
``FASTRTPS_DEFAULT_PROFILES_FILE``, with discovery range SYSTEM_DEFAULT.
:func:`isolate` sets that in an environment; :func:`refusal` says why an
environment is not isolated; :func:`require_isolation` (called by ``run_node``
before rclpy starts) exits 2 with one line when it is not.
``CTAMD_ALLOW_NETWORK=1`` is the explicit opt-out for a real multi-machine
deployment: the node starts with a warning, and :func:`isolate` leaves the
environment alone.
"""
from __future__ import annotations

import ipaddress
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import MutableMapping

PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
OPT_OUT_ENV = 'CTAMD_ALLOW_NETWORK'
RANGE = 'SYSTEM_DEFAULT'      # with the profile; LOCALHOST reopens 0.0.0.0 (see above)
PROFILE_NAME = 'fastdds_loopback.xml'
ISOLATION_ERROR = 2
_NETWORK_TRANSPORTS = ('UDPv4', 'UDPv6', 'TCPv4', 'TCPv6')


def profile_path() -> Path:
    """The shipped profile: the installed share/ctamd_runtime/config, else the source tree."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            p = Path(get_package_share_directory('ctamd_runtime')) / 'config' / PROFILE_NAME
            if p.is_file():
                return p
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    return Path(__file__).resolve().parent.parent / 'config' / PROFILE_NAME


def opted_out(env=None) -> bool:
    return (os.environ if env is None else env).get(OPT_OUT_ENV, '') == '1'


def isolate(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Set the isolation variables in ``env`` (os.environ or a child's copy); returns it.

    Left alone under the opt-out, so a multi-machine deployment keeps its own DDS setup.
    """
    if not opted_out(env):
        env[PROFILE_ENV] = str(profile_path())
        env[RANGE_ENV] = RANGE
        env.pop('ROS_LOCALHOST_ONLY', None)     # deprecated; rmw maps it to LOCALHOST
    return env


def _local(token: str) -> str:
    return token.rsplit('}', 1)[-1]


def _loopback(addr: str) -> bool:
    if addr.strip() == 'lo':
        return True
    try:
        return ipaddress.ip_address(addr.strip()).is_loopback
    except ValueError:
        return False


def profile_refusal(path: str) -> str | None:
    """Why the profile file at ``path`` does not confine DDS to loopback (None: it does)."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        return f'{PROFILE_ENV}={path} is not a readable Fast DDS profile ({e})'
    for el in root.iter():
        el.tag = _local(el.tag)
    default = [p for p in root.iter('participant') if p.get('is_default_profile') == 'true']
    if len(default) != 1:
        return f'{path} has no default participant profile (is_default_profile="true")'
    rtps = default[0].find('rtps')
    if rtps is None or (rtps.findtext('useBuiltinTransports') or '').strip() != 'false':
        return f'{path}: the default participant keeps the builtin transports (useBuiltinTransports must be false)'
    descriptors = {(d.findtext('transport_id') or '').strip(): d for d in root.iter('transport_descriptor')}
    ids = [(t.text or '').strip() for t in rtps.findall('userTransports/transport_id')]
    if not ids:
        return f'{path}: the default participant has no user transports'
    for tid in ids:
        d = descriptors.get(tid)
        if d is None:
            return f'{path}: user transport {tid!r} is not defined'
        kind = (d.findtext('type') or '').strip()
        if kind not in _NETWORK_TRANSPORTS:
            continue                                   # SHM: this machine only by construction
        allowed = [(a.text or a.get('name') or '').strip() for a in d.findall('interfaceWhiteList/*')]
        if not allowed or not all(_loopback(a) for a in allowed):
            return f'{path}: transport {tid!r} ({kind}) is not whitelisted to loopback only (got {allowed or "none"})'
    return None


def refusal(env=None) -> str | None:
    """Why DDS started with ``env`` (default os.environ) could leave this machine; None if it cannot."""
    env = os.environ if env is None else env
    rmw = env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if not rmw.startswith('rmw_fastrtps'):
        return f'RMW_IMPLEMENTATION={rmw}: the loopback profile is for Fast DDS (rmw_fastrtps_cpp)'
    path = env.get(PROFILE_ENV, '')
    if not path:
        return f'{PROFILE_ENV} is not set (the loopback profile, {profile_path()})'
    why = profile_refusal(path)
    if why:
        return why
    if env.get(RANGE_ENV, '') == 'LOCALHOST' or env.get('ROS_LOCALHOST_ONLY', '') == '1':
        return (f'{RANGE_ENV}=LOCALHOST with the profile still binds 0.0.0.0 and the LAN address; '
                f'use {RANGE_ENV}={RANGE}')
    return None


def require_isolation(name: str, env=None) -> None:
    """Exit 2 with one line unless ``env`` isolates DDS (a warning under CTAMD_ALLOW_NETWORK=1)."""
    env = os.environ if env is None else env
    why = refusal(env)
    if why is None:
        return
    if opted_out(env):
        print(f'[{name}] WARNING: {OPT_OUT_ENV}=1: DDS may be reachable from the network ({why})',
              file=sys.stderr, flush=True)
        return
    print(f'[{name}] refusing to start without network isolation: {why} '
          f'(source scripts/env.sh, or set {OPT_OUT_ENV}=1 for a multi-machine deployment)',
          file=sys.stderr, flush=True)
    raise SystemExit(ISOLATION_ERROR)
