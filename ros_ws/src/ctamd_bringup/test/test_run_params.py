"""The run's YAML (write_run_params) configures the planner to presolve what the driver will ask for.

Issue 12 item 7: ``method:=baseline`` / ``method:=reference`` set only the
driver's plan_method, so the planner presolved its own default, the
Nelder-Mead grid, which no request of the run then used.
"""
import threading
from concurrent.futures import Future
from pathlib import Path

import pytest
import yaml

from ctamd_bringup.suite import write_run_params
from ctamd_planner import parameters as planner_params
from ctamd_planner.frontend import PlannerFrontEnd
from ctamd_planner.service import PlannerService

BASE = Path(__file__).resolve().parents[1] / 'config' / 'engine.yaml'


class _Scheduler:
    """Records the presolve's jobs and answers none (the presolve stops at the first)."""

    def __init__(self):
        self.cancel, self.jobs = threading.Event(), []

    def submit(self, job):
        self.jobs.append(job)
        self.cancel.set()
        f = Future()
        f.set_exception(RuntimeError('not solved in this test'))
        return f, False


class _Log:
    def info(self, msg, **kw):
        pass

    warning = error = info


def _planner_cfg(path: Path) -> dict:
    doc = yaml.safe_load(path.read_text())
    user = {**doc['/**']['ros__parameters'], **doc['planner']['ros__parameters']}
    return planner_params.SCHEMA.resolve(user)


def _presolved_methods(cfg: dict) -> set:
    sched = _Scheduler()
    svc = PlannerService(config=planner_params.service_config(cfg), log=lambda msg: None)
    svc.lookup = lambda job: None           # no cache: every presolved job goes to the scheduler
    fe = PlannerFrontEnd(svc, sched, planner_params.front_end_config(cfg), _Log())
    fe.presolve()
    return {job.method for job in sched.jobs}


@pytest.mark.parametrize('method', ['baseline', 'reference', 'nelder_mead'])
def test_the_planner_presolves_the_method_the_driver_asks_for(tmp_path, method):
    out = write_run_params(BASE, tmp_path / 'engine.yaml', method=method)
    doc = yaml.safe_load(out.read_text())
    assert doc['driver']['ros__parameters']['plan_method'] == method
    cfg = _planner_cfg(out)
    assert cfg['method'] == method
    assert _presolved_methods(cfg) == {method}


def test_without_a_method_the_planner_presolves_the_yaml_drivers_method(tmp_path):
    base = yaml.safe_load(BASE.read_text())
    base['driver']['ros__parameters']['plan_method'] = 'reference'
    src = tmp_path / 'base.yaml'
    src.write_text(yaml.safe_dump(base))
    out = write_run_params(src, tmp_path / 'engine.yaml')
    assert _planner_cfg(out)['method'] == 'reference'
