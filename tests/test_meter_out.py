"""The rod port's separate meter-out notch (per joint ``rod_meter_out_ratio``; docs/plant.md
"The machine circuit"): when the cylinder extends the rod chamber meters out to tank through
``rod_meter_out_ratio x k a``, when it retracts the rod side is the meter-in through
``rod_port_ratio x k a``. 0 (the default) = the same as rod_port_ratio: every preset's
records are the commit before's bit for bit."""

import hashlib
import math
import platform

import mujoco
import numpy as np
import pytest

from excavator_mj.plant import kernel as kn
from excavator_mj.plant.batch import BatchSimulator
from excavator_mj.plant.params import load_params
from excavator_mj.plant.sim import Simulator
from record_checks import assert_batch_equals_singles, hand_tuned_design, metering_openings

J = ("boom", "arm", "bucket")


def _digest(rec):
    """sha256 over every field of a record (sorted names, float64 bytes)."""
    h = hashlib.sha256()
    for k in sorted(rec):
        h.update(k.encode())
        h.update(np.ascontiguousarray(rec[k], dtype=np.float64).tobytes())
    return h.hexdigest()


def _reversals(t):
    """Full reversals on every joint every 0.6 s (into the relief on the paper plant)."""
    s = 1.0 if int(t / 0.6) % 2 == 0 else -1.0
    return (s, -s, s) if t > 0.1 else (0.0, 0.0, 0.0)


def _open_loop(preset, overrides=None):
    return Simulator(load_params(preset, overrides)).run(2.0, command=_reversals)


def _paper_task(overrides=None):
    """The paper task's closed loop (the hand-tuned H-inf DOB design), 1 s."""
    from excavator_mj.synthesis.controllers import make_controller
    from excavator_mj.task import runner
    from excavator_mj.task.scenario import load_scenario, scenario_params

    scn = load_scenario(None, dict(overrides or {}))
    des = hand_tuned_design()
    sim = Simulator(scenario_params(scn))
    ref = runner.build_reference(scn, sim, des.period)
    ctl = make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period)
    return sim.run(1.0, q0=ref.theta[0], controller=ctl, f_ext=runner.build_load(scn, ref, sim.dt))


def _machine_task(overrides=None):
    """Training scenario T2 (10 s path, 6 + 6 kN at 1 Hz) on machine under P+FF, the task runner."""
    from excavator_mj.task.runner import run_task
    from excavator_mj.task.scenario import load_scenario, machine_scenario

    o = {"controller.kind": "p+ff", "disturbance.frequency": 1.0, **(overrides or {})}
    return run_task(machine_scenario(load_scenario(None, o), "machine", duration=10.0)).record


def _batch(overrides=None):
    """A batch of the paper, paper_circuit and machine plants under the reversals, 1 s."""
    ps = [load_params(p, overrides) for p in ("paper", "paper_circuit", "machine")]
    steps = int(round(1.0 / 5e-4)) + 1
    commands = np.array([[_reversals(i * 5e-4) for i in range(steps)]] * len(ps))
    res = BatchSimulator(ps, nthread=1).run(1.0, commands=commands)
    h = hashlib.sha256()
    for r in res:
        assert r.error is None
        h.update(_digest(r.record).encode())
    return h.hexdigest()


#: the field at its default on every joint (machine's preset sets the arm's: this is the preset before)
#: (and the head's notch, head_meter_out_ratio: machine's preset sets the boom's; 0 = the plant before it)
DEFAULT = {**{f"{j}.rod_meter_out_ratio": 0.0 for j in J}, **{f"{j}.head_meter_out_ratio": 0.0 for j in J}}

#: runs whose records must not change with the field at its default: name -> digest of its record(s)
CASES = {
    "paper_open_loop": lambda o=None: _digest(_open_loop("paper", o)),
    "paper_legacy_open_loop": lambda o=None: _digest(_open_loop("paper_legacy", o)),
    "paper_circuit_open_loop": lambda o=None: _digest(_open_loop("paper_circuit", o)),
    "machine_open_loop": lambda o=None: _digest(_open_loop("machine", o)),
    "paper_task": lambda o=None: _digest(_paper_task(o)),
    "machine_task": lambda o=None: _digest(_machine_task(o)),
    "batch": _batch,
}
#: the digests of CASES on the commit before the field (5abdbd4), x86-64, MuJoCo 4.2.0
#: (computed there with /work/scratch/meter_out/digests.py: the same functions on a `git archive` of it)
#: the soft-oil plants' (paper_circuit, machine, batch; named machine, machine then) re-taken after the soft oil's solves changed (issue 21
#: item 4: the same law solved in fewer passes; pressures within 1e-9 of p + p_atm per solve, tests/test_oil_solves.py)
BEFORE = {
    "paper_open_loop": "cfcdf6319be762bc05ea503fa459f35a680768a841b3314bca6e68cb1e1ac1e6",
    "paper_legacy_open_loop": "53464e0f7dfe8acb3be7287953e3432ea4ba4b42cf8c99d85e6ccf7ff7bf817e",
    "paper_circuit_open_loop": "343025eb0599c6e05169e30ece0cba3ab07c502f7d2c5c30744dfb8359dad21b",
    "machine_open_loop": "f261e1f3630d82cdf9477afa6b3b56adfbd0ba486efda0c5607a310bee936916",
    "paper_task": "cf313688ddabaa50d00d78e3f775750f445ce1757d09939707d60381ef2e6f47",
    "machine_task": "482f96617509ecd95a15e7cc810c3480262067a296b012fc0d4580c42757de79",
    "batch": "2fc99a62d11dbde9aab1118a9e21d172c0354528b2fa127a38f7aab585c89d77",
}


# -- (1) the default is the plant before, bit for bit --------------------------------------------
@pytest.mark.skipif(platform.machine() != "x86_64" or mujoco.__version__ != "4.2.0",
                    reason="the digests are of this build's floating point (x86-64, MuJoCo 4.2.0)")
@pytest.mark.parametrize("case", list(CASES))
def test_the_default_reproduces_the_records_before_the_field_bit_for_bit(case):
    assert CASES[case](DEFAULT) == BEFORE[case]


def test_the_default_is_the_rod_port_ratio_in_the_kernel_constants():
    for preset in ("paper", "paper_legacy", "paper_circuit"):
        p = load_params(preset)
        cyl, _ = kn.constants(p, 5e-4, (1, -1, 1))
        for i, j in enumerate(p.joints):
            assert j.rod_meter_out_ratio == 0.0
            assert cyl[i, kn.KRO] == cyl[i, kn.KR]
    p = load_params("paper", {"arm.rod_meter_out_ratio": 0.3, "arm.rod_port_ratio": 0.6})
    cyl, _ = kn.constants(p, 5e-4, (1, -1, 1))
    assert cyl[1, kn.KRO] == pytest.approx(0.3 * cyl[1, kn.K], rel=1e-15)
    assert cyl[1, kn.KR] == pytest.approx(0.6 * cyl[1, kn.K], rel=1e-15)
    assert cyl[0, kn.KRO] == cyl[0, kn.KR]


@pytest.mark.parametrize("value,match", [(-0.1, r"^arm\.rod_meter_out_ratio: must be >= 0"),
                                         (1.5, r"^arm\.rod_meter_out_ratio: must be <= 1"),
                                         (math.nan, r"^arm\.rod_meter_out_ratio: must be a finite number")])
def test_bad_values_name_the_field(value, match):
    from excavator_mj.errors import UserError

    with pytest.raises(UserError, match=match):
        load_params("machine", {"arm.rod_meter_out_ratio": value})
    with pytest.raises(UserError, match=r"^arm\.rod_meter_out_ratio: expected a number"):
        load_params("machine", {"arm.rod_meter_out_ratio": "0.25"})


# -- (2) the orifice law of each direction -------------------------------------------------------
def _f(dp, dp_tr):
    """The kernel's orifice law: sign(dp) sqrt|dp|, linear dp/sqrt(dp_tr) below dp_tr."""
    return np.where(np.abs(dp) >= dp_tr, np.sign(dp) * np.sqrt(np.abs(dp)), dp / math.sqrt(dp_tr))


def _law_check(rec, params, sign, *, retracting):
    """Recorded rod flows q2 against the laws, on the steps where the rod pressure is not clipped
    (relief, vapour): extending (a > 0) q2 = r_o k a f(p2 - p_t); retracting (a < 0, an ideal
    source P_s) q2 = -r k |a| f(P_s - p2), and none where a check valve holds (p2 >= P_s).
    Returns the worst relative error and the samples checked."""
    pl = params.plant
    a = metering_openings(rec, params, sign)
    worst, n_ext, n_ret = 0.0, 0, 0
    for i, j in enumerate(params.joints):
        k = pl.discharge_coefficient * j.orifice_width * j.max_spool_stroke * math.sqrt(2 / pl.density)
        p2, q2 = rec["p2"][:, i], rec["q2"][:, i]
        free = (p2 > pl.vapour_pressure) & (p2 < pl.relief_pressure)
        ext = (a[:, i] > 0) & free
        law = j.rod_meter_out_ratio * k * a[:, i] * _f(p2 - pl.tank_pressure, pl.laminar_transition_pressure)
        err = np.abs(q2[ext] - law[ext]) / np.maximum(np.abs(law[ext]), 1e-9)
        worst = max(worst, err.max(initial=0.0))
        n_ext += ext.sum()
        if retracting:
            ret = (a[:, i] < 0) & free
            if params.supply.check_valves:  # an overrunning retraction: the check valve holds the rod side
                held = ret & (p2 >= pl.supply_pressure)
                assert np.all(q2[held] == 0.0)
                ret &= ~held
            law = -j.rod_port_ratio * k * -a[:, i] * _f(pl.supply_pressure - p2, pl.laminar_transition_pressure)
            err = np.abs(q2[ret] - law[ret]) / np.maximum(np.abs(law[ret]), 1e-9)
            worst = max(worst, err.max(initial=0.0))
            n_ret += ret.sum()
    return worst, n_ext, n_ret


#: per joint (rod_port_ratio, rod_meter_out_ratio): the two apart on every joint
RATIOS = {"boom": (0.6, 0.3), "arm": (0.5, 0.25), "bucket": (0.7, 0.45)}


def _ratios():
    return {**{f"{j}.rod_port_ratio": r for j, (r, _) in RATIOS.items()},
            **{f"{j}.rod_meter_out_ratio": ro for j, (_, ro) in RATIOS.items()}}


@pytest.mark.parametrize("preset,extra", [
    ("paper", {"plant.hydraulic_substeps": 1}),
    ("paper_legacy", {}),
    # the circuit body on an ideal source (soft oil, overlap, metering curve, check valves, pilot stage on),
    # leakage off so that the recorded p2 is the orifice's end pressure
    ("machine", {"plant.hydraulic_substeps": 1, "supply.mode": "ideal", "plant.supply_pressure": 20e6,
                    **{f"{j}.{w}_leakage": 0.0 for j in J for w in ("internal", "external")}}),
])
def test_extending_meters_out_through_the_notch_and_retracting_meters_in_through_the_port(preset, extra):
    """The backward-Euler orifice solve makes the step's flow k a f(dp_end) exactly (soft oil too:
    the secant capacitance's flow c (p - p0)/dt is g f(.) of the solve it ends on), so the laws
    hold to rounding: q2 = (p2_start - p2_end) C / dt loses |p2|/|p2_start - p2_end| of the
    16 digits, at most ~1e-10 relative here (1e-8 allowed)."""
    params = load_params(preset, {**_ratios(), **extra})
    sim = Simulator(params)
    rec = sim.run(2.0, command=_reversals)
    worst, n_ext, n_ret = _law_check(rec, params, sim.valve_sign, retracting=True)
    print(f"{preset}: worst relative error {worst:.2e} over {n_ext} extending and {n_ret} retracting samples")
    assert n_ext > 1000 and n_ret > 1000
    assert worst <= 1e-8


#: per joint head_meter_out_ratio (the boom-down notch of machine's boom, here on every joint)
HEAD_RATIOS = {"boom": 0.4, "arm": 0.55, "bucket": 0.7}


@pytest.mark.parametrize("preset,extra", [
    ("paper", {"plant.hydraulic_substeps": 1}),
    ("paper_legacy", {}),
    ("machine", {"plant.hydraulic_substeps": 1, "supply.mode": "ideal", "plant.supply_pressure": 20e6,
                    **{f"{j}.{w}_leakage": 0.0 for j in J for w in ("internal", "external")}}),
    ("machine", {"plant.hydraulic_substeps": 1, **{f"{j}.{w}_leakage": 0.0 for j in J for w in ("internal", "external")}}),
])
def test_retracting_meters_the_head_out_through_its_notch(preset, extra):
    """head_meter_out_ratio r_h: while the cylinder retracts (a < 0) the head chamber meters out to
    tank through r_h k |a|: q1 = -r_h k |a| f(p1 - p_t) on every step where p1 is not clipped, to
    rounding as the rod's law above; the load-sensing machine (last case) too, its meter-out is no
    compensated edge."""
    params = load_params(preset, {**{f"{j}.head_meter_out_ratio": r for j, r in HEAD_RATIOS.items()}, **extra})
    sim = Simulator(params)
    rec = sim.run(1.2, command=_reversals)
    pl = params.plant
    a = metering_openings(rec, params, sim.valve_sign)
    worst, n = 0.0, 0
    for i, j in enumerate(params.joints):
        k = pl.discharge_coefficient * j.orifice_width * j.max_spool_stroke * math.sqrt(2 / pl.density)
        p1, q1 = rec["p1"][:, i], rec["q1"][:, i]
        ret = (a[:, i] < 0) & (p1 > pl.vapour_pressure) & (p1 < pl.relief_pressure)
        law = -HEAD_RATIOS[J[i]] * k * -a[:, i] * _f(p1 - pl.tank_pressure, pl.laminar_transition_pressure)
        err = np.abs(q1[ret] - law[ret]) / np.maximum(np.abs(law[ret]), 1e-9)
        worst = max(worst, err.max(initial=0.0))
        n += ret.sum()
    assert n > 500
    assert worst <= 1e-8


def test_the_meter_out_law_holds_on_the_load_sensing_machine():
    """machine as shipped (load sensing, engine, soft oil, pilot stage), leakage off, one
    sub-step: the extending rod flow is r_o k a f(p2 - p_t); the retracting meter-in is the
    compensated k r |a| f(p_s - p_LS), not an orifice law of p2."""
    extra = {"plant.hydraulic_substeps": 1, **{f"{j}.{w}_leakage": 0.0 for j in J for w in ("internal", "external")}}
    params = load_params("machine", {**_ratios(), **extra})
    sim = Simulator(params)
    rec = sim.run(2.0, command=_reversals)
    worst, n_ext, _ = _law_check(rec, params, sim.valve_sign, retracting=False)
    assert n_ext > 1000
    assert worst <= 1e-8


def test_the_start_split_keeps_the_rod_port_ratio():
    """holding_pressures: the split of a small positive opening through the rod port's
    rod_port_ratio r, with or without the notch (a convention for the start, hydraulics.py):
    with load sensing p2 = p_t + margin (A2 / (A1 r))^2."""
    for r_out in (0.0, 0.25):
        params = load_params("machine", {"arm.rod_meter_out_ratio": r_out})
        sim = Simulator(params)
        a1, a2, r = params.arm.head_area, params.arm.rod_area, params.arm.rod_port_ratio
        p1, p2 = sim.hydraulics.holding_pressures(1, 30e3)
        assert p2 == pytest.approx(params.plant.tank_pressure + params.supply.ls_margin * (a2 / (a1 * r)) ** 2, rel=1e-12)
        assert a1 * p1 - a2 * p2 == pytest.approx(30e3, rel=1e-9)


# -- (3) the batch runs the same kernel ----------------------------------------------------------
def test_a_batch_with_the_field_set_equals_its_single_runs_bit_for_bit():
    variants = [load_params("machine", {"arm.rod_meter_out_ratio": 0.25}),
                load_params("paper_circuit", _ratios()),
                load_params("paper_circuit", {**_ratios(), "plant.hydraulic_substeps": 0}),
                load_params("paper", _ratios()), load_params("paper_legacy", _ratios()),
                load_params("machine", DEFAULT)]
    dur, dt = 0.6, 5e-4
    singles = assert_batch_equals_singles(variants, dur, _reversals, dt)
    assert not np.array_equal(singles[0]["p2"], singles[-1]["p2"])  # the field acts


# -- (4) the 20 t machine's arm: the notch removes the meter-in cavitation -----------------------
#: the first design for the 20 t machine (K3 of the colleague's diagnosis: kp 5 / 4 / 6; P+FF uses the
#: gains, the compensation and the plants' feedforward) on the shipped identified plants, through the
#: valve compensation they were identified with
DESIGN_20T = """name = "machine K3"
rate_hz = 1000.0
gamma_margin = 1.05
plants = "{plants}"
valve_compensation = true

[weights]
W1 = { num = [0.5, 3], den = [1.0, 0.003] }
W2 = { num = [0.07], den = [1.0] }

[classical_dob]
bandwidth_rad_s = 5
order = 2

[boom]
kp = 5
W1 = { num = [0.5, 1.5], den = [1.0, 0.0015] }
W2 = { num = [4, 32], den = [1.0, 80.0] }
classical_dob = { bandwidth_rad_s = 3, order = 3 }

[arm]
kp = 4

[bucket]
kp = 6
"""


def _t1(r_out, design):
    """Training scenario T1 (10 s path, 3 kN + 9 kN at 0.2 Hz, no payload) under P+FF."""
    from excavator_mj.task.runner import run_task
    from excavator_mj.task.scenario import load_scenario, machine_scenario

    o = {"controller.kind": "p+ff", "controller.design": str(design), "disturbance.bias": 3e3,
         "disturbance.amplitude": 9e3, "disturbance.frequency": 0.2, "arm.rod_meter_out_ratio": r_out}
    return run_task(machine_scenario(load_scenario(None, o), "machine", duration=10.0))


def test_the_arm_in_meter_out_notch_removes_the_arm_head_cavitation_on_t1(tmp_path):
    from excavator_mj.paths import control_dir

    design = tmp_path / "p_ff_20t.toml"
    design.write_text(DESIGN_20T.replace("{plants}", (control_dir() / "identified_machine.toml").as_posix()))
    params = load_params("machine")
    vap = params.plant.vapour_pressure + 2e4  # at the vapour clip (the count of the notes)
    shared = _t1(0.0, design)  # one notch for both directions: rod_port_ratio 0.5
    notch = _t1(0.25, design)
    cav_shared = float((shared.record["p1"][:, 1] <= vap).mean())
    cav_notch = float((notch.record["p1"][:, 1] <= vap).mean())
    print(f"T1 P+FF arm head at vapour: r = 0.5 {cav_shared:.1%}, r_o = 0.25 {cav_notch:.1%}; tip max "
          f"{shared.metrics['tip_error_max_m'] * 100:.1f} -> {notch.metrics['tip_error_max_m'] * 100:.1f} cm")
    assert cav_shared > 0.10
    assert cav_notch == 0.0
    assert notch.metrics["tip_error_max_m"] < shared.metrics["tip_error_max_m"]
