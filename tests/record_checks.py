"""Checks on run records that several test files share (imported as a plain module, like
planar_arm.py): the metering openings of recorded spools, and a batch against its single runs."""

import numpy as np

from excavator_mj.plant import circuit
from excavator_mj.plant.batch import BatchSimulator
from excavator_mj.plant.sim import Simulator


def metering_openings(rec, params, sign):
    """Metering openings a(x) (N, 3) of the recorded spools, valve sign applied."""
    a = np.zeros_like(rec["spool"])
    for i, j in enumerate(params.joints):
        ts, ta = np.array(j.metering_spool or [0.0]), np.array(j.metering_area or [0.0])
        for k, x in enumerate(rec["spool"][:, i]):
            a[k, i] = circuit.metering_opening(x * sign[i], j.spool_overlap, ts, ta, len(j.metering_spool))
    return a


def assert_batch_equals_singles(variants, duration, command, dt=5e-4):
    """Every plant of ``variants`` run alone and as one batch (one thread) under the open-loop
    ``command(t)``: every record field equal bit for bit. Returns the single runs' records."""
    singles = [Simulator(p).run(duration, command=command) for p in variants]
    steps = int(round(duration / dt)) + 1
    commands = np.array([[command(i * dt) for i in range(steps)]] * len(variants))
    res = BatchSimulator(variants, nthread=1).run(duration, commands=commands)
    for single, r in zip(singles, res):
        assert r.error is None
        for name in single:
            assert np.array_equal(single[name], r.record[name], equal_nan=True), name
    return singles


#: control/tuned.toml as it was when the record digests of the tests were taken (hand-tuned; the shipped file was
#: re-tuned on the paper line's train split since, docs/benchmark.md): the digest pins this design
HAND_TUNED = """name = "tuned (hand)"
rate_hz = 1000.0
gamma_margin = 1.05
plants = "inline"
[weights]
W1 = { num = [0.5, 8.0], den = [1.0, 0.008] }
W2 = { num = [0.01], den = [1.0] }
[classical_dob]
bandwidth_rad_s = 16.0
order = 2
[boom]
kp = 15.0
plant = { num = [5.4], den = [1.0, 15.0, 0.04] }
W1 = { num = [0.5, 3.0], den = [1.0, 0.003] }
W2 = { num = [1.0, 8.0], den = [1.0, 80.0] }
classical_dob = { bandwidth_rad_s = 7.0, order = 3 }
[arm]
kp = 10.0
plant = { num = [5.0], den = [1.0, 10.0, 0.5] }
[bucket]
kp = 15.0
plant = { num = [16.0], den = [1.0, 34.0, 0.8] }
"""


def hand_tuned_design():
    """:data:`HAND_TUNED` as a Design (the digest tests of the paper task pin it)."""
    import tomllib

    from excavator_mj.synthesis.design import parse_design

    return parse_design(tomllib.loads(HAND_TUNED), "hand_tuned.toml")
