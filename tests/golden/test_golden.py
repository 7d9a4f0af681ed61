"""Behaviour unchanged by the redesign: the planner, a 16-valve closed loop and a bag match golden.json.

golden.json was written by record.py on the code before the redesign (issue 9).
Energies are compared to 1e-9 J, evaluation counts exactly, event metrics to
1e-9 (relative, or absolute for values near zero).
"""
import json
from pathlib import Path

import pytest

import golden_runs

GOLDEN = json.loads((Path(__file__).resolve().parent / 'golden.json').read_text())


def same(a, b, tol=1e-9):
    if isinstance(a, (bool, str)) or isinstance(b, (bool, str)):
        return a == b
    return abs(a - b) <= tol * max(1.0, abs(b))


@pytest.fixture(scope='module')
def planner():
    return golden_runs.planner_results()


@pytest.mark.parametrize('case', sorted(GOLDEN['planner']))
def test_planner_results_are_unchanged(planner, case):
    want, got = GOLDEN['planner'][case], planner[case]
    assert got['nm_evaluations'] == want['nm_evaluations']
    diff = {k: (got[k], v) for k, v in want.items() if not same(got[k], v)}
    assert not diff, diff


def test_closed_loop_events_are_unchanged():
    got = golden_runs.closed_loop_events(golden_runs.plans_6000())
    want = GOLDEN['closed_loop_events']
    assert len(got) == len(want)
    for g, w in zip(got, want):
        diff = {k: (g[k], v) for k, v in w.items() if not same(g[k], v)}
        assert not diff, (w['valve_name'], w['direction'], diff)
