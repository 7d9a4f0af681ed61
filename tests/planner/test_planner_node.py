"""The planner node between real processes: the installed executable, a client in this process.

One node serves the whole module (start-up ≈ 2 s), started from a params file
with the suite's shared /** section (control_rate_hz used as the default
sample rate) and a pre-solved cache of 3000 and 6000 rpm.  Its last test stops
it with SIGINT while a solve is running.
"""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import (GRID, NODE_BUDGET, REFERENCE_TIME_LIMIT, Client, NodeProcess, copy_cache, ros_env,
                      unique_domain_id, write_params)

CONTROL_RATE = 10000.0
pytest.importorskip('ctamd_interfaces.srv')
from ctamd_interfaces.srv import PlanTrajectory  # noqa: E402

_R = PlanTrajectory.Response          # result codes as the generated type defines them
SUCCESS, INVALID, INFEASIBLE, SOLVER_FAILED, INTERNAL = (_R.SUCCESS, _R.INVALID_REQUEST, _R.INFEASIBLE,
                                                         _R.SOLVER_FAILED, _R.INTERNAL_ERROR)
NAN, INF = float('nan'), float('inf')
MAP = (3000.0, 3250.0)                # the node's map nodes


@pytest.fixture(scope='module')
def planner(have_ros, presolved_cache, tmp_path_factory):
    d = tmp_path_factory.mktemp('planner_node')
    cache = copy_cache(presolved_cache, d / 'cache')
    domain = unique_domain_id()
    params = write_params(d / 'params.yaml', {
        'cache_dir': str(cache), 'speed_grid_rpm': list(GRID), 'max_evaluations': NODE_BUDGET,
        'presolve': True, 'sample_rate_hz': 0.0, 'reference_time_limit': REFERENCE_TIME_LIMIT,
        'executor_threads': 6, 'solver_threads': 2,
        # a small dense map: 3000 rpm is pre-solved, 3250 is solved at start-up (continuation), 3125
        # polished into a node (the second pass);
        # the uncached speeds of the tests lie outside it (solved exactly, as before)
        'map.min_rpm': MAP[0], 'map.max_rpm': MAP[1], 'map.step_rpm': MAP[1] - MAP[0],
    }, shared={'use_sim_time': True, 'control_rate_hz': CONTROL_RATE, 'model_file': ''})
    proc = NodeProcess([str(have_ros)], ros_env(domain), d / 'planner.log', ros_args=['--params-file', str(params)])
    proc.start()
    client = Client(domain)
    try:
        assert client.wait_for_service(30.0), proc.log()
        yield SimpleNamespace(proc=proc, client=client, domain=domain, dir=d, cache=cache)
    finally:
        client.close()
        proc.stop()


def check_trajectory(resp, rpm, kind='intake', direction='open', rate=CONTROL_RATE):
    assert resp.code == SUCCESS, resp.message
    tr = resp.trajectory
    assert (tr.valve_kind, tr.direction, tr.engine_speed_rpm) == (kind, direction, rpm)
    t = np.asarray(tr.time)
    n = t.size
    assert n >= 3 and t[0] == 0.0 and np.all(np.diff(t) > 0)
    for k in ('theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'):
        a = np.asarray(getattr(tr, k))
        assert a.size == n and np.all(np.isfinite(a)), k
    assert tr.sample_period == pytest.approx(1.0 / rate)
    lift = np.asarray(tr.lift)
    full = max(lift[0], lift[-1])
    lo, hi = 0.05 * full, 0.95 * full
    if direction == 'open':
        t595 = np.interp(hi, lift, t) - np.interp(lo, lift, t)
    else:
        t595 = np.interp(-lo, -lift, t) - np.interp(-hi, -lift, t)
    m = tr.metrics
    assert m.t_5_95_limit == pytest.approx(3.5e-3 * 6000.0 / rpm)
    assert t595 <= m.t_5_95_limit * (1 + 1e-3)
    assert t[-1] <= m.duration_limit * (1 + 1e-3)
    cur = np.asarray(tr.current)
    if tr.method != 'baseline':
        assert np.all(cur <= 0.05) or np.all(cur >= -0.05), 'one current sign'
        assert m.current_sign in (-1, 1) and m.switches_needed == 1
        assert np.max(np.abs(np.asarray(tr.voltage))) <= 24.0 * 1.02
    assert m.landing_velocity <= 0.3 and m.peak_current <= 100.0
    assert tr.params_digest and tr.topology == 'h_bridge'
    return tr


def test_valid_trajectories_at_several_speeds(planner):
    c = planner.client
    for rpm in GRID:
        for direction in ('open', 'close'):
            r = c.call(engine_speed_rpm=rpm, direction=direction)
            check_trajectory(r, rpm, direction=direction)
            assert r.from_cache, r.message
            assert r.trajectory.metrics.solve_wall_time == 0.0
    r = c.call(engine_speed_rpm=6000.0, valve_kind='exhaust', sample_rate_hz=20000.0)
    check_trajectory(r, 6000.0, kind='exhaust', rate=20000.0)
    # a speed off the grid: solved now (warm-started), reports the time it actually uses
    r = c.call(engine_speed_rpm=1000.0, timeout=120.0)
    tr = check_trajectory(r, 1000.0)
    assert not r.from_cache and tr.metrics.evaluations > 0 and tr.metrics.solve_wall_time > 0
    assert tr.metrics.t_5_95 < 0.5 * tr.metrics.t_5_95_limit and 'allowed' in r.message
    # the baseline, for comparison in the same run: bipolar, 4 switches, more loss
    b = c.call(engine_speed_rpm=6000.0, method='baseline')
    check_trajectory(b, 6000.0)
    nm = c.call(engine_speed_rpm=6000.0)
    assert b.trajectory.metrics.current_sign == 2 and b.trajectory.metrics.switches_needed == 4
    assert nm.trajectory.metrics.ohmic_loss < 0.5 * b.trajectory.metrics.ohmic_loss


BAD = [
    (dict(engine_speed_rpm=NAN), INVALID, 'engine_speed_rpm'),
    (dict(engine_speed_rpm=INF), INVALID, 'engine_speed_rpm'),
    (dict(engine_speed_rpm=-INF), INVALID, 'engine_speed_rpm'),
    (dict(engine_speed_rpm=0.0), INVALID, 'engine_speed_rpm'),
    (dict(engine_speed_rpm=-3000.0), INVALID, 'engine_speed_rpm'),
    (dict(engine_speed_rpm=25000.0), INVALID, 'out of range'),
    (dict(engine_speed_rpm=3000.0, valve_kind='diesel'), INVALID, 'valve_kind'),
    (dict(engine_speed_rpm=3000.0, valve_kind=''), INVALID, 'valve_kind'),
    (dict(engine_speed_rpm=3000.0, direction='sideways'), INVALID, 'direction'),
    (dict(engine_speed_rpm=3000.0, method='simplex'), INVALID, 'method'),
    (dict(engine_speed_rpm=3000.0, topology='triac'), INVALID, 'topology'),
    (dict(engine_speed_rpm=3000.0, bus_voltage=-12.0), INVALID, 'bus_voltage'),
    (dict(engine_speed_rpm=3000.0, current_limit=NAN), INVALID, 'current_limit'),
    (dict(engine_speed_rpm=3000.0, landing_velocity_max=-0.3), INVALID, 'landing_velocity_max'),
    (dict(engine_speed_rpm=3000.0, sample_rate_hz=-1.0), INVALID, 'sample_rate_hz'),
    (dict(engine_speed_rpm=3000.0, gas_force_peak=200.0), INVALID, 'exhaust opening'),
    (dict(engine_speed_rpm=3000.0, landing_velocity_max=0.1), INFEASIBLE, 'infeasible: landing_velocity'),
    (dict(engine_speed_rpm=3000.0, method='baseline', topology='single_switch'), INFEASIBLE,
     'infeasible: current_sign'),
    # these two solve (budget NODE_BUDGET, reference confirmation cut at REFERENCE_TIME_LIMIT)
    (dict(engine_speed_rpm=3000.0, bus_voltage=2.0), INFEASIBLE, 'infeasible: bus_voltage'),
    (dict(engine_speed_rpm=15000.0), INFEASIBLE, 'at 15000 rpm'),
]


@pytest.mark.parametrize('fields,code,text', BAD, ids=[f'code{c}-{i}' for i, (_, c, _t) in enumerate(BAD)])
def test_bad_requests_get_their_error_code(planner, fields, code, text):
    r = planner.client.call(timeout=120.0, **fields)
    assert r.code == code, r.message
    assert text in r.message
    assert not r.from_cache and len(r.trajectory.time) == 0
    assert planner.proc.alive()


def test_above_the_feasible_range_names_a_limit(planner):
    r = planner.client.call(engine_speed_rpm=16000.0)      # known at once after 15000 rpm
    assert r.code == INFEASIBLE
    limit = r.message.split(':')[1].strip()
    assert limit in ('total_time', 't_5_95', 'bus_voltage', 'current_limit'), r.message


def test_survives_100_rapid_mixed_requests(planner):
    c = planner.client
    good = [dict(engine_speed_rpm=6000.0), dict(engine_speed_rpm=3000.0, direction='close'),
            dict(engine_speed_rpm=6000.0, valve_kind='exhaust', direction='close'),
            dict(engine_speed_rpm=4500.0, method='baseline'), dict(engine_speed_rpm=3000.0, sample_rate_hz=40000.0)]
    bad = [(dict(engine_speed_rpm=NAN), INVALID), (dict(engine_speed_rpm=-1.0), INVALID),
           (dict(engine_speed_rpm=1e9), INVALID), (dict(engine_speed_rpm=6000.0, valve_kind='steam'), INVALID),
           (dict(engine_speed_rpm=6000.0, direction=''), INVALID), (dict(engine_speed_rpm=6000.0, method='?'), INVALID),
           (dict(engine_speed_rpm=6000.0, bus_voltage=-1.0), INVALID),
           (dict(engine_speed_rpm=6000.0, landing_velocity_max=-1.0), INVALID),
           (dict(engine_speed_rpm=6000.0, landing_velocity_max=0.05), INFEASIBLE),
           (dict(engine_speed_rpm=6000.0, method='baseline', topology='single_switch'), INFEASIBLE)]
    plan = []
    for i in range(100):
        if i % 2 == 0:
            plan.append((good[(i // 2) % len(good)], SUCCESS))
        else:
            plan.append(bad[(i // 2) % len(bad)])
    t0 = time.monotonic()
    futs = [c.send(**f) for f, _ in plan]
    assert c.spin_until(lambda: all(f.done() for f in futs), 600.0), \
        f'{sum(f.done() for f in futs)}/100 answered'
    elapsed = time.monotonic() - t0
    for (fields, code), f in zip(plan, futs):
        r = f.result()
        assert r.code == code, (fields, r.message)
        if code == SUCCESS:
            check_trajectory(r, fields['engine_speed_rpm'], fields.get('valve_kind', 'intake'),
                             fields.get('direction', 'open'), fields.get('sample_rate_hz', CONTROL_RATE))
    assert planner.proc.alive()
    # and it still answers correctly
    r = c.call(engine_speed_rpm=6000.0, direction='close')
    check_trajectory(r, 6000.0, direction='close')
    assert r.from_cache
    print(f'\n100 mixed requests answered in {elapsed:.2f} s')


def test_cached_speed_answers_while_an_uncached_solve_runs(planner):
    c = planner.client
    slow = c.send(engine_speed_rpm=4200.0)                      # not cached: a Nelder–Mead solve
    twin = c.send(engine_speed_rpm=4200.0, valve_kind='exhaust')   # the same problem: shares that solve
    fast = [c.send(engine_speed_rpm=6000.0), c.send(engine_speed_rpm=3000.0, direction='close')]
    order = []
    pending = {'slow': slow, 'twin': twin, 'fast0': fast[0], 'fast1': fast[1]}

    def step():
        for k, f in list(pending.items()):
            if f.done():
                order.append(k)
                del pending[k]
        return not pending
    assert c.spin_until(step, 600.0), order
    assert set(order[:2]) == {'fast0', 'fast1'}, order          # cached answers did not wait for the solve
    for f in fast:
        assert f.result().code == SUCCESS and f.result().from_cache
    rs, rt = slow.result(), twin.result()
    check_trajectory(rs, 4200.0)
    check_trajectory(rt, 4200.0, kind='exhaust')
    assert not rs.from_cache and not rt.from_cache
    # one solve for both: the same optimiser run
    assert rs.trajectory.metrics.evaluations == rt.trajectory.metrics.evaluations > 0
    assert rs.trajectory.metrics.solve_wall_time == rt.trajectory.metrics.solve_wall_time > 0
    again = c.call(engine_speed_rpm=4200.0)
    assert again.code == SUCCESS and again.from_cache


def test_latched_topic_reaches_a_late_subscriber(planner):
    """A subscriber that joins late gets, per (valve kind, direction), the plan served last.

    Deterministic whatever ran before: the test itself serves one known plan per
    pair just before it subscribes, so the newest message of each pair's history
    is known (the planner keeps a transient-local history per pair).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from ctamd_interfaces.msg import ValveTrajectory
    c = planner.client
    want = {('intake', 'open'), ('intake', 'close'), ('exhaust', 'open'), ('exhaust', 'close')}
    for kind, direction in sorted(want):
        r = c.call(engine_speed_rpm=6000.0, valve_kind=kind, direction=direction)
        assert r.code == SUCCESS and r.from_cache, r.message
    got = []
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = c.node.create_subscription(ValveTrajectory, 'planned_trajectory', got.append, qos)
    try:
        assert c.spin_until(lambda: want <= {(m.valve_kind, m.direction) for m in got}, 60.0), \
            [(m.valve_kind, m.direction, m.engine_speed_rpm) for m in got]
        c.spin_until(lambda: False, 0.5)        # let the rest of each history arrive
    finally:
        c.node.destroy_subscription(sub)
    for m in got:
        assert len(m.time) == len(m.current) == len(m.lift) >= 3
        assert m.method in ('nelder_mead', 'reference', 'baseline')
    newest = {}
    for m in got:                               # each pair's history arrives oldest first
        newest[(m.valve_kind, m.direction)] = m
    assert {pair: m.engine_speed_rpm for pair, m in newest.items()} == {pair: 6000.0 for pair in want}


def test_parameters_are_described_with_type_range_and_read_only(planner):
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters

    from ctamd_planner.parameters import SCHEMA
    c = planner.client
    cli = c.node.create_client(DescribeParameters, '/planner/describe_parameters')
    try:
        assert c.spin_until(cli.service_is_ready, 30.0)
        names = [p.name for p in SCHEMA if not p.optional]        # model.* overrides are unset here
        f = cli.call_async(DescribeParameters.Request(names=names))
        assert c.spin_until(f.done, 30.0)
        got = {d.name: d for d in f.result().descriptors}
    finally:
        c.node.destroy_client(cli)
    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
    for name in names:
        p, d = SCHEMA[name], got[name]
        assert d.read_only and d.description.startswith(p.description[:20]), name
        if not p.is_list:
            assert d.type == types[p.scalar_type], name
        if p.scalar_type is float and not p.is_list and p.lo is not None:
            assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (p.lo, p.hi), name
        if p.scalar_type is int and p.lo is not None:
            assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (p.lo, p.hi), name
    assert 'nelder_mead' in got['method'].additional_constraints


def test_presolve_logged_progress(planner):
    planner.proc.wait_for_log(r'presolve done: ', 300.0)
    log = planner.proc.log()
    assert 'presolve: 6 plans (map of 2 nodes 3000..3250 rpm + 1 midpoint polished x 2 directions' in log
    assert 'presolve done: 6/6 plans' in log
    assert 'presolve 1/6: ' in log and '(nelder_mead, cached)' in log       # 3000 rpm: a pre-solved node
    assert 'Traceback' not in log


def test_a_speed_between_map_nodes_is_served_at_once_then_polished(planner):
    """Once the map is built, a speed between its nodes gets a plan for exactly that speed from the
    nodes (not the covering plan, not a solve), and its polish is published on the latched topic."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from ctamd_interfaces.msg import ValveTrajectory
    planner.proc.wait_for_log(r'presolve done: ', 300.0)
    c = planner.client
    got = []
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = c.node.create_subscription(ValveTrajectory, 'planned_trajectory', got.append, qos)
    try:
        r = c.call(engine_speed_rpm=3111.0)
        tr = check_trajectory(r, 3111.0)
        assert r.from_cache and 'interpolated between the map nodes 3000 and 3125 rpm' in r.message, r.message
        assert 'covering' not in r.message
        assert tr.metrics.evaluations == 0 and tr.metrics.solve_wall_time == 0.0    # no solve ran for it
        # the polish: a Nelder–Mead at exactly 3111 rpm, published when done
        assert c.spin_until(lambda: any(m.engine_speed_rpm == 3111.0 and m.metrics.evaluations > 0
                                        for m in got), 300.0), planner.proc.log()[-3000:]
    finally:
        c.node.destroy_subscription(sub)
    again = c.call(engine_speed_rpm=3111.0)
    check_trajectory(again, 3111.0)
    assert again.from_cache and 'interpolated' not in again.message and again.trajectory.metrics.evaluations > 0


def test_sigint_while_solving_exits_cleanly(planner):
    c = planner.client
    f = c.send(engine_speed_rpm=5300.0)                         # uncached: starts a solve
    c.spin_until(lambda: False, 0.5)
    t0 = time.monotonic()
    rc = planner.proc.stop(sigint_timeout=60.0)     # generous: a loaded host is slow, not wrong
    assert rc == 0, planner.proc.log()[-3000:]
    assert time.monotonic() - t0 < 60.0
    assert 'Traceback' not in planner.proc.log()
    del f


# -- separate processes: configuration ---------------------------------------------------
def test_model_from_a_ros_params_file_and_bad_parameters(have_ros, tmp_path):
    from ctamd_model import SuiteParams
    params = tmp_path / 'engine.yaml'
    write_params(params, {'presolve': False, 'cache_dir': str(tmp_path / 'cache'), 'sample_rate_hz': 0.0},
                 shared={'use_sim_time': True, 'control_rate_hz': 25000.0, 'model_file': str(params),
                         'model': {'limits': {'landing_velocity_max': 0.25}, 'drive': {'bus_voltage': 36.0}}})
    digest = SuiteParams.from_yaml(params).digest()
    assert digest != SuiteParams().digest()
    domain = unique_domain_id()
    proc = NodeProcess([str(have_ros)], ros_env(domain), tmp_path / 'p.log', ros_args=['--params-file', str(params)])
    proc.start()
    c = Client(domain)
    try:
        assert c.wait_for_service(30.0), proc.log()
        r = c.call(engine_speed_rpm=5000.0, method='baseline')
        check_trajectory(r, 5000.0, rate=25000.0)
        assert r.trajectory.params_digest == digest
    finally:
        c.close()
        rc = proc.stop()
        assert rc == 0, f'planner exit code {rc} on SIGINT; its log:\n{proc.log()[-3000:]}'
    # bad parameters (a value, a cross-field rule): a clear one-line message and exit code 2, no hang
    for i, (args, text) in enumerate(((['method:=simplex'], "planner config method: must be one of"),
                                      (['min_speed_rpm:=500.0', 'speed_grid_rpm:=[300.0]'],
                                       'speed_grid_rpm holds 300, outside [500, 20000] rpm'))):
        bad = NodeProcess([str(have_ros)], ros_env(domain), tmp_path / f'bad{i}.log',
                          ros_args=[a for arg in args + ['presolve:=false'] for a in ('-p', arg)])
        bad.start()
        try:
            bad.proc.wait(30.0)
        finally:
            rc = bad.stop()
        assert rc == 2 and text in bad.log() and 'Traceback' not in bad.log(), (rc, bad.log()[-3000:])
