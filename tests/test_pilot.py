"""Pilot-operated valves (issue 18 item 4; docs/plant.md "Pilot-operated valves"): the command,
delayed by round(pilot_delay / dt) steps, drives a first-order pilot pressure, which drives the
second-order main spool, whose speed saturates at spool_max_speed.

Checks, each able to fail: the spool's step response against the analytic response of
e^{-sT} / ((tau s + 1)(s^2/wn^2 + 2 zeta s/wn + 1)) (scipy.signal.lsim, and the closed form
for zeta = 1); the speed limit on a large step; the delay exactly round(T/dt) steps; a batch
member equals its single run bit for bit; bad input names the field; the paper preset has no
pilot stage (its records are held bit for bit by the digest tests of test_kernel.py /
test_batch.py / test_hydraulics.py / test_machine.py)."""

import math

import numpy as np
import pytest
from scipy import signal

from excavator_mj.errors import UserError
from excavator_mj.plant import kernel as kn
from excavator_mj.plant.batch import BatchSimulator
from excavator_mj.plant.params import load_params
from excavator_mj.plant.sim import Simulator
from record_checks import assert_batch_equals_singles

MACHINE = load_params("paper_circuit")
PAPER = load_params("paper")
J = ("boom", "arm", "bucket")
T_STEP = 0.05  # s: the command's step time (a whole number of steps)


def _step(amplitude, joint=0, t0=T_STEP):
    def command(t):
        u = [0.0, 0.0, 0.0]
        if t >= t0 - 1e-12:
            u[joint] = amplitude
        return u
    return command


def _analytic_lsim(t, amplitude, t_on, tau, wn, zeta):
    """x(t) of X/U = 1/((tau s + 1)(s^2/wn^2 + 2 zeta s/wn + 1)) for u = amplitude from t_on on,
    by scipy.signal.lsim on the transfer function (the delay as the shifted input; the step lies
    on a sample, so the zero-order-hold input is the continuous step exactly)."""
    num = [1.0]
    den = np.polymul([tau, 1.0], [1.0 / wn ** 2, 2.0 * zeta / wn, 1.0])
    u = np.where(t >= t_on - 1e-12, amplitude, 0.0)
    _, y, _ = signal.lsim((num, den), u, t, interp=False)
    return y


def _analytic_critical(t, amplitude, t_on, tau, wn):
    """The same for zeta = 1 in closed form (partial fractions of a wn^2 / (s (s + a)(s + wn)^2),
    a = 1/tau): y = 1 + K1 e^{-a t} + (K2 + K3 t) e^{-wn t}."""
    a, w = 1.0 / tau, wn
    k1 = -w * w / (w - a) ** 2
    k2 = -a * (a - 2.0 * w) / (a - w) ** 2
    k3 = a * w / (w - a)
    s = np.clip(t - t_on, 0.0, None)
    y = 1.0 + k1 * np.exp(-a * s) + (k2 + k3 * s) * np.exp(-w * s)
    return amplitude * np.where(t >= t_on - 1e-12, y, 0.0)


def test_machine_preset_has_the_pilot_stage_on():
    for name in J:
        j = MACHINE.joint(name)
        assert j.pilot_delay == 0.02 and j.pilot_time_constant == 0.01 and j.spool_max_speed == 10.0
        assert j.spool_natural_frequency == pytest.approx(2 * math.pi * 7.5, rel=1e-3)


@pytest.mark.parametrize("substeps", [2, 0, 5])
def test_step_response_matches_the_analytic_form(substeps):
    """A 0.2 step on the boom (the speed limit not reached: peak ~2.3 /s < 10 /s). The kernel's
    update is the exact transition of the linear pilot + spool system with the command held over
    each (sub-)step, and the delay is a whole number of steps, so the recorded spool equals the
    continuous response at the sample times up to round-off (measured ~1e-15) and the 1e-9 snap
    of a settled spool onto its command: tolerance 1e-8 of the amplitude. A first-order
    integrator would miss by ~(wn dt)/2 ~ 1 % here, so the check can fail."""
    p = MACHINE.with_overrides({"plant.hydraulic_substeps": substeps})
    j = p.boom
    sim = Simulator(p)
    dt = sim.dt
    amp = 0.2
    rec = sim.run(0.9, command=_step(amp))
    x = rec["spool"][:, 0]
    d = round(j.pilot_delay / dt)
    assert d == 40
    # substeps >= 1: row i is the spool at t_i under the commands that acted before it; the first
    # version's update (0) moves the spool over the coming step, so row i is x(t_{i + 1})
    t = rec["t"] + (dt if substeps == 0 else 0.0)
    t_on = T_STEP + d * dt
    ref = _analytic_lsim(t, amp, t_on, j.pilot_time_constant, j.spool_natural_frequency, j.spool_damping)
    closed = _analytic_critical(t, amp, t_on, j.pilot_time_constant, j.spool_natural_frequency)
    assert np.max(np.abs(ref - closed)) < 1e-10 * amp
    err = np.max(np.abs(x - ref))
    assert err < 1e-8 * amp, err
    assert np.max(np.abs(np.diff(x))) / dt < j.spool_max_speed  # the limit stayed inactive
    assert x[-1] == amp  # settled and snapped


def test_the_speed_limit_holds_on_a_large_step_and_acts():
    """0 -> 1 -> -1: every step's spool travel stays within spool_max_speed * dt (1e-9 relative,
    round-off), the limit is reached, and without it the spool would be faster (the check can
    fail). The spool still arrives at its command."""
    def command(t):
        return (1.0 if 0.05 <= t < 0.3 else (-1.0 if t >= 0.3 else 0.0), 0.0, 0.0)

    sim = Simulator(MACHINE)
    dt = sim.dt
    vmax = MACHINE.boom.spool_max_speed
    x = sim.run(1.0, command=command)["spool"][:, 0]
    speed = np.abs(np.diff(x)) / dt
    assert speed.max() <= vmax * (1 + 1e-9)
    assert speed.max() >= vmax * (1 - 1e-9)
    assert np.sum(speed >= vmax * (1 - 1e-9)) > 50  # saturated over many steps, in both directions
    assert x[-1] == -1.0
    free = Simulator(MACHINE.with_overrides({"boom.spool_max_speed": 0.0})).run(1.0, command=command)["spool"][:, 0]
    assert np.max(np.abs(np.diff(free))) / dt > 1.5 * vmax
    # saturated, the spool lags the free one: it arrives later
    assert np.argmax(x >= 0.99) > np.argmax(free >= 0.99)


@pytest.mark.parametrize("delay,steps", [(0.0123, 25), (0.02, 40), (0.0002, 0), (0.0004, 1)])
def test_the_delay_is_exactly_round_T_over_dt_steps(delay, steps):
    """The spool under a delay T is the undelayed spool shifted by round(T / dt) rows, bit for
    bit (the pilot and spool do not depend on the pressures), and zero before."""
    def command(t):
        return (0.6 * math.sin(7.0 * t), 0.5 * math.sin(5.0 * t + 0.3) * (t > 0.01), -0.8 * math.sin(9.0 * t))

    base = {f"{j}.pilot_delay": 0.0 for j in J}
    ref = Simulator(MACHINE.with_overrides(base)).run(0.3, command=command)["spool"]
    rec = Simulator(MACHINE.with_overrides({**base, "arm.pilot_delay": delay})).run(0.3, command=command)["spool"]
    assert np.array_equal(rec[:, [0, 2]], ref[:, [0, 2]])
    n = len(ref)
    assert np.array_equal(rec[steps:, 1], ref[: n - steps, 1])
    assert np.all(rec[:steps, 1] == 0.0)
    if steps:
        assert not np.array_equal(rec[:, 1], ref[:, 1])


def test_a_batch_of_pilot_plants_equals_the_single_runs_bit_for_bit():
    """Members with different delay rings (and none, and the paper plant) in one shard."""
    variants = [MACHINE, MACHINE.with_overrides({"boom.pilot_delay": 0.0, "arm.pilot_delay": 0.0313}),
                MACHINE.with_overrides({f"{j}.pilot_delay": 0.0 for j in J}),
                MACHINE.with_overrides({"plant.hydraulic_substeps": 0, "bucket.spool_max_speed": 4.0}), PAPER]
    dur, dt = 0.5, 5e-4

    def command(t):
        s = 1.0 if int(t / 0.15) % 2 == 0 else -1.0
        return (s, -0.7 * s, 0.5 * s) if t > 0.02 else (0.0, 0.0, 0.0)

    assert_batch_equals_singles(variants, dur, command, dt)


def test_bad_pilot_input_names_the_field():
    with pytest.raises(UserError, match=r"^boom\.pilot_delay: must be >= 0"):
        MACHINE.with_overrides({"boom.pilot_delay": -0.01})
    with pytest.raises(UserError, match=r"^arm\.pilot_time_constant: the pilot stage drives a second-order"):
        PAPER.with_overrides({"arm.pilot_time_constant": 0.01})
    long = MACHINE.with_overrides({"boom.pilot_delay": 0.5})
    with pytest.raises(UserError, match=r"^boom\.pilot_delay: 0\.5 s is longer than the run \(0\.2 s\)$"):
        Simulator(long).run(0.2)
    with pytest.raises(UserError, match=r"^boom\.pilot_delay: 0\.5 s is longer than the run \(0\.2 s\)$"):
        BatchSimulator([MACHINE, long], nthread=1).run(0.2)
    Simulator(long).run(0.5)  # as long as the run: accepted


def test_the_paper_preset_has_no_pilot_stage():
    """Every pilot field 0 and the kernel's constants with it: no ring, no pilot columns, the
    paper body (the digest tests hold its records bit for bit)."""
    for name in J:
        j = PAPER.joint(name)
        assert j.pilot_delay == 0.0 and j.pilot_time_constant == 0.0 and j.spool_max_speed == 0.0
        assert not kn.pilot_stage(j)
    cyl, simc = kn.constants(PAPER, 5e-4, (1, 1, -1))
    assert simc[kn.MACHINE] == 0.0 and simc[kn.RLEN] == 0.0 and kn.state_rows(PAPER, 5e-4) == kn.NSTATE
    assert np.all(cyl[:, kn.PON:kn.DSTEPS + 1] == 0.0)
