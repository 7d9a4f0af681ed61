"""Forward simulation of a planned voltage through ctamd_model.state_derivative."""
import numpy as np
from scipy.integrate import solve_ivp

from ctamd_model import state_derivative


def simulate_voltage(a, t_plan, v_plan, theta0, i0, t_end, opening=True, ext=None):
    """RK45 at rtol 1e-10 from rest on the start contact with the plan's initial
    current; the start contact holds the valve while the net torque pushes into it."""
    d = 1.0 if opening else -1.0

    def rhs(t, y):
        th, om, cur = y
        v = np.interp(t, t_plan, v_plan)
        tq = 0.0 if ext is None else ext(t)
        dth, alpha, didt = state_derivative(a, th, om, cur, v, tq)
        if d * (th - theta0) <= 0 and d * om <= 0 and d * alpha < 0:
            return [0.0, 0.0, float(didt)]
        return [float(dth), float(alpha), float(didt)]

    sol = solve_ivp(rhs, (0.0, t_end), [theta0, 0.0, i0], method='RK45', rtol=1e-10, atol=1e-12,
                    max_step=2e-6, dense_output=True)
    return sol
