"""The one free-domain picker: a ROS_DOMAIN_ID no one else on this machine uses.

A domain is free when
- no UDP socket is bound in Fast DDS's port range for it (7400 + 250·D ...
  +249): no participant lives there, and
- no live process holds a lease on it: a file <tmp>/ctamd_ros_domains/<D>
  naming its PID and start time.  The lease covers the moment between the
  pick and the first bound port, so two runs that pick at once (six test runs
  share this machine) still get different domains.

Domains are 1..101 (0 is everyone's default; ids above 101 overrun the Linux
ephemeral port range).  A stale lease (its process is gone) is taken over.

    python -m ctamd_testing.domain --owner $$     # prints a free domain leased to the shell
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

DOMAINS = range(1, 102)
LEASES = Path(tempfile.gettempdir()) / 'ctamd_ros_domains'


def _bound_udp_ports() -> set[int]:
    ports = set()
    for f in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            parts = ln.split()
            if len(parts) > 1:
                ports.add(int(parts[1].rsplit(':', 1)[1], 16))
    return ports


def domain_busy(domain_id: int, ports: set[int] | None = None) -> bool:
    """True if some DDS participant already binds a port of this domain."""
    ports = _bound_udp_ports() if ports is None else ports
    lo = 7400 + 250 * domain_id
    return any(lo <= p < lo + 250 for p in ports)


def _start_time(pid: int) -> str | None:
    """The process's start time (clock ticks since boot): a PID and this name one process."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _lease_alive(path: Path) -> bool:
    try:
        pid, started = path.read_text().split()
    except (OSError, ValueError):
        return False
    return _start_time(int(pid)) == started


def _take_lease(domain_id: int, owner: int) -> bool:
    started = _start_time(owner)
    if started is None:
        raise ValueError(f'no process {owner} to lease a domain to')
    LEASES.mkdir(parents=True, exist_ok=True)
    path = LEASES / str(domain_id)
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if _lease_alive(path):
                return False
            path.unlink(missing_ok=True)     # stale; a racing taker of the same stale lease is caught by O_EXCL
            continue
        with os.fdopen(fd, 'w') as f:
            f.write(f'{owner} {started}\n')
        return True
    return False


def free_domain(owner: int | None = None) -> int:
    """A free domain, leased to ``owner`` (default: this process) until it exits or :func:`release` it."""
    owner = os.getpid() if owner is None else owner
    ports = _bound_udp_ports()
    taken = os.environ.get('ROS_DOMAIN_ID')
    base = owner * 7 + int.from_bytes(os.urandom(2), 'little')
    for i in range(len(DOMAINS)):
        d = DOMAINS[(base + 37 * i) % len(DOMAINS)]      # 37 is prime to 101: every domain once
        if str(d) != taken and not domain_busy(d, ports) and _take_lease(d, owner):
            return d
    raise RuntimeError(f'no free ROS domain in {DOMAINS.start}..{DOMAINS.stop - 1}')


def release(domain_id: int, owner: int | None = None) -> None:
    """Give the lease back (only the owner's own lease)."""
    owner = os.getpid() if owner is None else owner
    path = LEASES / str(domain_id)
    try:
        pid = int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return
    if pid == owner:
        path.unlink(missing_ok=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m ctamd_testing.domain', description=__doc__.split('\n')[0])
    ap.add_argument('--owner', type=int, default=os.getppid(),
                    help='PID that holds the lease (default: the parent; from a shell pass $$)')
    a = ap.parse_args(argv)
    print(free_domain(a.owner))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
