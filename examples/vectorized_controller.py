"""A vectorised controller on the batch engine (docs/interfaces.md, "The vectorised controller").

A P + feed-forward controller with gravity-free PD damping, written once for the n plants of a
shard: ``run_tasks(scenarios, controller=VecPD)`` calls its ``step`` once per control period for
the whole shard (arrays (n, 3)), the compiled step loop in between. Runs it over a small grid of
loads beside our P + FF, and prints the max tip error of each.

Run: python examples/vectorized_controller.py [--quick] [--loads 0,4000,8000]
"""

import argparse

import numpy as np

import excavator_mj as ex
from excavator_mj.studies.batch_runner import run_tasks
from excavator_mj.synthesis.controllers import feedforward_coefficients

QUICK = {"trajectory.end": [7.2, -0.9], "trajectory.duration": 0.6, "trajectory.hold": 0.1}  # --quick: 0.32 m in 0.6 s


class VecPD:
    """u = kp (θ_r − θ) − kd θ̇ + P_n⁻¹ θ_r (the paper design's feed-forward), for n plants."""

    vectorized = True  # step on arrays of n plants: one call per control period per shard

    def __init__(self, references, design="paper.toml", kd=0.3):
        d = ex.load_design(design)
        self.period = d.period  # s
        self.refs = references  # one JointReference per plant (on a 1 ms grid)
        self.kp = np.array([d[j].kp for j in ex.JOINTS])
        self.kd = kd
        self.ff = np.array([feedforward_coefficients(d[j].plant)[0] for j in ex.JOINTS])  # (3, [c0, c1, c2])
        self.tables = np.stack([np.concatenate([r.theta, r.theta_d, r.theta_dd], axis=1) for r in references])

    def reset(self, t, q, qd, p1, p2):  # (n, 3) each: rad, rad/s, Pa, Pa
        self.q0 = q.copy()

    def step(self, t, q, qd, p1, p2):
        k = min(int(round(t / self.refs[0].period)), self.tables.shape[1] - 1)
        row = self.tables[:, k]  # (n, 9): θ_r, θ̇_r, θ̈_r
        th, thd, thdd = row[:, 0:3], row[:, 3:6], row[:, 6:9]
        self.ref = th  # recorded as rec["ref"]
        u = (self.kp * (th - q) - self.kd * qd + self.ff[:, 0] * (th - self.q0) + self.ff[:, 1] * thd
             + self.ff[:, 2] * thdd)
        return np.clip(u, -1.0, 1.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 0.32 m piece of the path in 0.6 s (the tests)")
    ap.add_argument("--loads", default="0,4000,8000", help="load amplitudes [N]")
    a = ap.parse_args(argv)
    over = QUICK if a.quick else {}
    scns = [ex.load_scenario(overrides={**over, "disturbance.amplitude": float(f)}) for f in a.loads.split(",")]
    mine = run_tasks(scns, controller=VecPD, label="vectorised PD + FF")
    ours = run_tasks([(s, "p+ff", "paper.toml") for s in scns])
    for s, m, o in zip(scns, mine, ours):
        print(f"load {s['disturbance']['amplitude']:6.0f} N: {m.label} {m.metrics['tip_error_max_m'] * 100:.2f} cm, "
              f"{o.label} {o.metrics['tip_error_max_m'] * 100:.2f} cm")
    return mine, ours


if __name__ == "__main__":
    main()
