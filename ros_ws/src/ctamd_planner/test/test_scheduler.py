"""SolveScheduler: a solve that is already finished when submit() registers its callback must not deadlock."""
import threading
from concurrent.futures import Future
from types import SimpleNamespace

from ctamd_planner.scheduler import SolveScheduler


class _DonePool:
    """A pool whose futures are complete before submit() returns (a cache hit, an immediate raise)."""

    def submit(self, fn, *args):
        f = Future()
        f.set_result('solved')
        return f

    def shutdown(self, **kw):
        pass


def test_an_already_finished_solve_neither_deadlocks_nor_stays_in_flight():
    sched = SolveScheduler(service=SimpleNamespace(solve=None), workers=1)
    sched.pool.shutdown(wait=False)
    sched.pool = _DonePool()
    out = []
    t = threading.Thread(target=lambda: out.append(sched.submit(SimpleNamespace(key='k'))), daemon=True)
    t.start()
    t.join(timeout=30.0)
    assert not t.is_alive(), 'submit() deadlocked on its own lock'
    f, shared = out[0]
    assert f.result() == 'solved' and shared is False
    assert sched.in_flight() == 0
