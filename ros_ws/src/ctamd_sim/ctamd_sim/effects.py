"""Sensor effects (encoder quantisation, current noise) and the exhaust gas-force timing.

Friction and the gas-force torque itself are terms of the one right-hand side
(ctamd_model.equations, parameters packed by the plant); here is what decides
*when* a gas force may start, and what the measurements look like.
"""
from __future__ import annotations

import math

import numpy as np


class Sensors:
    """Encoder quantisation and current-sensor noise from a seeded Generator.

    encoder_bits > 0: θ is rounded to 2π/2^bits (round-to-nearest, so the
    error is at most half a count).  current_noise: Gaussian, A rms, one draw
    per valve per step whatever the faults, so the stream stays reproducible.
    The draws come in blocks of NOISE_BLOCK steps (``noise``, row ``noise_row``
    next): the Generator gives the same numbers in blocks as one step at a
    time, and a compiled loop reads the rows too (ctamd_sim._kernel.sim_step).
    """
    NOISE_BLOCK = 1024

    def __init__(self, n: int, encoder_bits: int = 0, current_noise: float = 0.0,
                 measure_velocity: bool = True, seed: int = 0):
        self.n = n
        self.q = 2 * math.pi / 2 ** encoder_bits if encoder_bits else 0.0
        self.sigma = float(current_noise)
        self.measure_velocity = bool(measure_velocity)
        self.seed = int(seed)
        self.reset()

    def reset(self):
        self.rng = np.random.default_rng(self.seed)
        self.noise = np.zeros((0, self.n))
        self.noise_row = np.zeros(1, np.int64)     # (an array: the compiled loop advances it)

    def refill(self):
        """The next block of draws (the rest of the current block first)."""
        rest = self.noise[int(self.noise_row[0]):]
        self.noise = np.ascontiguousarray(np.concatenate([rest, self.rng.standard_normal((self.NOISE_BLOCK, self.n))]))
        self.noise_row[0] = 0

    def theta(self, th):
        if self.q:
            return np.rint(th / self.q) * self.q
        return th.copy()

    def omega(self, om):
        return om.copy() if self.measure_velocity else np.full(self.n, np.nan)

    def current(self, I):
        if self.sigma:
            if self.noise_row[0] >= self.noise.shape[0]:
                self.refill()
            k = int(self.noise_row[0])
            self.noise_row[0] = k + 1
            return I + self.sigma * self.noise[k]
        return I.copy()


class GasTiming:
    """Which exhaust valves may start a blow-down now.

    A cylinder's gas force can start once per engine cycle, when one of its
    exhaust valves leaves the seat while the crank is inside the window
    [start, end) degrees after that cylinder's firing TDC (default 90–270°:
    late expansion to early exhaust stroke).  The force then decays as
    F_peak·exp(−t/τ) (ctamd_model.equations) — the seat carries it while the valve is on it.
    """

    def __init__(self, is_exhaust, firing_tdc_deg, window_start_deg, window_end_deg):
        self.exhaust = np.asarray(is_exhaust, dtype=bool)
        self.tdc = np.asarray(firing_tdc_deg, dtype=float)
        self.ws, self.we = float(window_start_deg), float(window_end_deg)
        self.reset()

    def reset(self):
        self.fired_cycle = np.full(self.exhaust.shape, -10 ** 9, dtype=np.int64)

    def window(self, crank_total_deg):
        """(armed-eligible mask, the per-valve window cycle index)."""
        rel = crank_total_deg - self.tdc - self.ws
        cyc = np.floor(rel / 720.0).astype(np.int64)
        inside = (rel - cyc * 720.0) < (self.we - self.ws)
        return self.exhaust & inside & (cyc != self.fired_cycle), cyc
