"""Forward simulation of a planned voltage through ctamd_model.state_derivative."""
import numpy as np
from scipy.integrate import solve_ivp

from ctamd_model import state_derivative


def simulate_voltage(a, t_plan, v_plan, theta0, i0, t_end, opening=True, ext=None, held=False):
    """RK45 at rtol 1e-10 from rest on the start contact with the plan's initial
    current; the start contact holds the valve while the net torque pushes into it.
    held: each voltage sample is held until the next (served samples, as the driver
    applies them); else the voltage is linear between the points (a plan's nodes)."""
    d = 1.0 if opening else -1.0
    t_plan, v_plan = np.asarray(t_plan, dtype=float), np.asarray(v_plan, dtype=float)

    def volt(t):
        if held:
            return v_plan[min(max(int(np.searchsorted(t_plan, t, side='right')) - 1, 0), v_plan.size - 1)]
        return np.interp(t, t_plan, v_plan)

    def rhs(t, y):
        th, om, cur = y
        v = volt(t)
        tq = 0.0 if ext is None else ext(t)
        dth, alpha, didt = state_derivative(a, th, om, cur, v, tq)
        if d * (th - theta0) <= 0 and d * om <= 0 and d * alpha < 0:
            return [0.0, 0.0, float(didt)]
        return [float(dth), float(alpha), float(didt)]

    sol = solve_ivp(rhs, (0.0, t_end), [theta0, 0.0, i0], method='RK45', rtol=1e-10, atol=1e-12,
                    max_step=2e-6, dense_output=True)
    return sol


def replay_in_plant(a, samples, opening=True, substeps=4, extra_steps=400):
    """A plan's voltage samples replayed open loop in the sim's plant (ctamd_sim.Plant, RK4,
    each sample held over its control step as the sim holds the driver's command).

    Starts latched on the start contact with the plan's first current.  Returns (impact time,
    impact valve speed in m/s, times and lifts at every sub-step) at the first contact reached."""
    from ctamd_sim.plant import SEAT, STOP, Plant
    from ctamd_model import lift

    dt = float(samples['sample_period'])
    v = np.asarray(samples['voltage'], dtype=float)
    plant = Plant(a, 1)
    plant.set_state(a.theta_m_seat if opening else a.theta_m_stop, 0.0, float(samples['current'][0]),
                    latched=SEAT if opening else STOP)
    h = dt / substeps
    ts, lifts = [0.0], [float(lift(a, plant.th[0]))]
    far = STOP if opening else SEAT
    for k in range(v.size + extra_steps):
        V = np.array([v[min(k, v.size - 1)]])
        for j in range(substeps):
            t = k * dt + j * h
            plant.substep(t, h, V, np.zeros(1))
            ts.append(t + h)
            lifts.append(float(lift(a, plant.th[0])))
            for tc, _i, side, om in plant.impacts:
                if side == far:
                    return tc, abs(a.r * om), np.array(ts), np.array(lifts)
    raise AssertionError('the replayed valve never reached the far contact')
