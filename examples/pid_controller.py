"""A user's controller for ``excavator-mj evaluate`` (docs/benchmark.md): PID + feed-forward per
joint, written from a design file's numbers alone, seeing only what the sensors give (angles,
velocities, chamber pressures) and the reference.

    u = kp (θ_r − θ) + ki ∫(θ_r − θ) dt + kd (θ̇_r − θ̇) + P_n⁻¹ θ_r,   saturated to [−1, 1]

with ``P_n⁻¹ θ_r = (θ̈_r + a1 θ̇_r + a0 (θ_r − θ0)) / b0`` from the design's nominal plants (on
deviations from the start pose θ0) and the integrator held while a valve is saturated
(anti-windup). With ``ki = kd = 0`` it is our P + FF (``p+ff``) to rounding: the tests check
that through ``evaluate``. Run it against the baselines on the paper line's test split::

    excavator-mj evaluate examples/pid_controller.py:make --suite paper_line --out pid/

``make(reference)`` is the factory ``evaluate`` calls once per scenario; ``reference`` is the
scenario's joint reference (``reference.t``, ``.theta``, ``.theta_d``, ``.theta_dd`` on its
1 kHz grid, ``reference.at(times)`` in between).
"""

from __future__ import annotations

import numpy as np

import excavator_mj as ex


class PIDFeedForward:
    """The controller protocol: ``period`` [s], ``reset(t, q, qd, p1, p2)``, ``step(...)`` -> 3
    valve commands in [-1, 1]; rad, rad/s, Pa."""

    def __init__(self, reference, design="paper.toml", ki=None, kd=None):
        d = ex.load_design(design)
        self.period = d.period
        self.reference = reference
        self.kp = np.array([d[j].kp for j in ex.JOINTS])
        # integral gain [1/s per rad]: its zero at 1 rad/s by default, below the P loop's ~5 rad/s crossover
        self.ki = self.kp * 1.0 if ki is None else np.broadcast_to(np.asarray(ki, float), (3,)).copy()
        self.kd = np.zeros(3) if kd is None else np.broadcast_to(np.asarray(kd, float), (3,)).copy()
        self.ff = np.array([ex.feedforward_coefficients(d[j].plant)[0] for j in ex.JOINTS])  # (3, [c0, c1, c2])

    def reset(self, t, q, qd=None, p1=None, p2=None):
        self.q0 = np.array(q, float)
        self.integral = np.zeros(3)

    def step(self, t, q, qd=None, p1=None, p2=None):
        r = self.reference
        k = min(max(int(round(t / r.period)), 0), len(r.t) - 1)
        th, thd, thdd = r.theta[k], r.theta_d[k], r.theta_dd[k]
        self.ref = th  # recorded as the run's reference angles
        e = th - q
        u = self.kp * e + self.ff[:, 0] * (th - self.q0) + self.ff[:, 1] * thd + self.ff[:, 2] * thdd
        if np.any(self.ki):
            u = u + self.ki * self.integral
        if np.any(self.kd) and qd is not None:
            u = u + self.kd * (thd - np.asarray(qd, float))
        out = np.clip(u, -1.0, 1.0)
        free = out == u  # anti-windup: integrate only the joints whose valve is not saturated
        self.integral = self.integral + np.where(free, e, 0.0) * self.period
        return out


def make(reference):
    """PID + FF with the paper design's gains and models (the factory ``evaluate`` calls)."""
    return PIDFeedForward(reference)


def make_pff(reference):
    """The same with ``ki = kd = 0``: our P + FF (``p+ff`` with ``paper.toml``) reimplemented."""
    return PIDFeedForward(reference, ki=0.0, kd=0.0)
