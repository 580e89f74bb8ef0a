"""The machine circuit wired into the kernel (issue 11 items 1-4), on the full simulator: the
paper preset is today's plant bit for bit, the machine runs the same kernel in the single run
and the batch, starts at rest, and its supply node, energy, load sensing, flow sharing, seal
friction and step-size convergence are physics checks that can fail."""

import hashlib
import math
import platform

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from excavator_mj.plant import circuit as c
from excavator_mj.plant import kernel as kn
from excavator_mj.plant.batch import BatchSimulator
from excavator_mj.plant.hydraulics import HydraulicCylinders
from excavator_mj.plant.params import default_params, load_params
from excavator_mj.plant.sim import Simulator
from record_checks import metering_openings

MACHINE = load_params("paper_circuit")
PAPER = load_params("paper")
LEGACY = load_params("paper_legacy")  # the first version's update (hydraulic_substeps = 0)
J = ("boom", "arm", "bucket")


def _run(params, command, duration, **kw):
    return Simulator(params).run(duration, command=command, **kw)


def _reversals(t):
    """Full-amplitude reversals on every joint every 0.6 s (into the relief on the paper plant)."""
    s = 1.0 if int(t / 0.6) % 2 == 0 else -1.0
    return (s, -s, s) if t > 0.1 else (0.0, 0.0, 0.0)


def _sines(t):
    return (0.3 * math.sin(2 * math.pi * 0.4 * t), 0.3 * math.sin(2 * math.pi * 0.3 * t + 1.0),
            0.4 * math.sin(2 * math.pi * 0.5 * t))


def _meter_in(rec, a):
    """Meter-in flow of each function (N, 3) [m^3/s]: into the head side when a > 0, the rod side when a < 0."""
    return np.where(a > 0, rec["q1"], np.where(a < 0, -rec["q2"], 0.0))


def _oil(p, vol, params):
    """Oil content of a volume (kernel.oil_content), vectorised over p."""
    oil, pl = params.oil, params.plant
    return np.array([kn.oil_content(x, vol, oil.hose_fraction * vol, pl.bulk_modulus, oil.air_fraction,
                                    oil.polytropic_index, oil.atmospheric_pressure, oil.hose_bulk_modulus) for x in p])


# -- the paper plant is today's --------------------------------------------------------------
#: sha256 of today's records (fields before p_supply/q_pump) on x86-64 (MuJoCo 4.1.0 and 4.2.0 give the same bits: the legacy preset, 2026-12-21),
#: taken before the machine circuit was wired in (commit 51f8282)
TODAY = {"open_loop_reversals": "a29a1919140efd186f86c83f50032570c896224bf0cc7831d9d3820a3a81e95a",
         "closed_loop_task": "2551b34c7a345f6ef97eb69b4f3937900f95d52e2b398e21c6dca9744cc1cc9f"}
OLD_FIELDS = ("t", "q", "qd", "tip", "h", "hd", "p1", "p2", "force", "spool", "command", "f_ext", "q1", "q2", "ref", "dhat")


def _digest(rec):
    h = hashlib.sha256()
    for k in OLD_FIELDS:
        h.update(np.ascontiguousarray(rec[k], dtype=np.float64).tobytes())
    return h.hexdigest()


def _today_cmd(t):
    s = 1.0 if (int(t / 0.4) % 2 == 0) else -1.0
    return (s, -s if t > 0.2 else 0.3, s)


@pytest.mark.skipif(platform.machine() != "x86_64" or mujoco.__version__ not in ("4.1.0", "4.2.0"),
                    reason="the digests are of x86-64 floating point, checked on MuJoCo 4.1.0 and 4.2.0 (the same bits)")
def test_paper_preset_reproduces_todays_records_exactly():
    from excavator_mj.synthesis.controllers import make_controller
    from excavator_mj.synthesis.design import load_design
    from excavator_mj.task import runner
    from excavator_mj.task.scenario import load_scenario, scenario_params

    assert _digest(Simulator(LEGACY).run(1.5, command=_today_cmd)) == TODAY["open_loop_reversals"]
    from record_checks import hand_tuned_design

    scn = load_scenario(None, {"plant.hydraulic_substeps": 0})
    des = hand_tuned_design()  # the design the digest was taken with (tuned.toml before its re-tune)
    sim = Simulator(scenario_params(scn))
    ref = runner.build_reference(scn, sim, des.period)
    ctl = make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period)
    rec = sim.run(1.0, q0=ref.theta[0], controller=ctl, f_ext=runner.build_load(scn, ref, sim.dt))
    assert _digest(rec) == TODAY["closed_loop_task"]


@pytest.mark.parametrize("substeps", [0, 1, 2])
def test_the_circuit_body_with_every_element_off_is_the_paper_plant_bit_for_bit(substeps):
    """The paper plant forced through the machine's loop body (kernel._circuit_one) gives the
    paper body's numbers exactly, reversals into the relief included: every element's off value
    is today's law, so the two bodies are one physics; also with the valve aligned and sub-steps
    (plant.hydraulic_substeps: kernel._paper_substeps against kernel._circuit_substeps)."""
    params = PAPER.with_overrides({"plant.hydraulic_substeps": substeps})
    paper = _run(params, _reversals, 2.0)
    sim = Simulator(params)
    sim.hydraulics = HydraulicCylinders(params, sim.dt, sim.valve_sign, machine=True)
    forced = sim.run(2.0, command=_reversals)
    assert paper["p1"].max() == PAPER.plant.relief_pressure  # really into the relief
    for name in paper:
        assert np.array_equal(paper[name], forced[name], equal_nan=True), name
    # the supply of the paper plant: P_s, and the flow drawn from it (a step's mean over its
    # sub-steps: compared where the opening kept its sign over the step)
    sign = sim.valve_sign
    a = metering_openings(paper, PAPER, sign)
    assert np.all(paper["p_supply"] == PAPER.plant.supply_pressure)
    keep = np.ones(len(a), dtype=bool) if substeps < 2 else np.all(np.sign(a[1:]) == np.sign(a[:-1]), axis=1)
    keep = keep if substeps < 2 else np.concatenate([[True], keep])
    np.testing.assert_allclose(paper["q_pump"][keep], _meter_in(paper, a).sum(axis=1)[keep], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("key,value", [
    ("supply.mode", "load_sensing"), ("supply.mode", "constant_pressure"), ("supply.check_valves", True),
    ("oil.air_fraction", 0.005), ("oil.hose_bulk_modulus", 1e9), ("boom.spool_overlap", 0.15),
    ("arm.spool_natural_frequency", 40.0), ("bucket.internal_leakage", 5e-12), ("boom.external_leakage", 5e-12),
    ("arm.static_friction", 3000.0), ("boom.metering_spool", [0.0, 0.5, 1.0]),
])
def test_every_element_switches_on_alone_in_the_kernel(key, value):
    over = {key: value}
    if key == "boom.metering_spool":
        over["boom.metering_area"] = [0.0, 0.2, 1.0]
    if key == "supply.mode" and value == "constant_pressure":
        over["plant.supply_pressure"] = 12e6
    params = PAPER.with_overrides(over)
    assert kn.machine_circuit(params) == (key != "arm.static_friction")
    assert kn.stribeck(params) == (key == "arm.static_friction")
    rec, paper = _run(params, _reversals, 1.2), _run(PAPER, _reversals, 1.2)
    for k in rec:
        assert np.all(np.isfinite(rec[k]) | np.isnan(paper[k])), k
    assert not np.array_equal(rec["p1"], paper["p1"])  # the element acts


# -- the same kernel in the batch ---------------------------------------------------------------
def test_batch_of_machine_plants_equals_their_single_runs_bit_for_bit():
    from excavator_mj.synthesis.controllers import make_controller
    from excavator_mj.synthesis.design import load_design
    from excavator_mj.task import runner
    from excavator_mj.task.scenario import load_scenario

    variants = [MACHINE, MACHINE.with_overrides({"plant.payload_kg": 300.0}),
                MACHINE.with_overrides({"supply.mode": "constant_pressure", "plant.supply_pressure": 20e6}),
                MACHINE.with_overrides({"supply.compensator": "none", "supply.max_flow": 3e-3}),
                MACHINE.with_overrides({"supply.mode": "ideal", "plant.supply_pressure": 10e6}),
                PAPER, PAPER.with_overrides({"oil.air_fraction": 0.01}),
                MACHINE.with_overrides({f"{j}.static_friction": 0.0 for j in J}),
                PAPER.with_overrides({"plant.hydraulic_substeps": 2}), MACHINE.with_overrides({"plant.hydraulic_substeps": 0})]
    scn = load_scenario(None, {"trajectory.duration": 2.0, "trajectory.hold": 0.2})
    des = load_design("tuned.toml")
    dur = 1.0
    singles, ctls, loads, q0 = [], [], [], []
    for k, p in enumerate(variants):
        sim = Simulator(p)
        ref = runner.build_reference(scn, sim, des.period)
        load = runner.build_load(scn, ref, sim.dt)
        if k % 2 == 0:
            kind = ("p+ff", "p+ff+hinf-dob", "p+ff+dob", "p")[(k // 2) % 4]
            singles.append(sim.run(dur, q0=ref.theta[0], controller=make_controller(kind, des, reference=ref,
                                                                                     period=des.period), f_ext=load))
            ctls.append(make_controller(kind, des, reference=ref, period=des.period))
            loads.append(load)
        else:
            singles.append(sim.run(dur, q0=ref.theta[0], command=_reversals))
            ctls.append(None)
            loads.append(None)
        q0.append(ref.theta[0])
    steps = int(round(dur / 5e-4)) + 1
    commands = np.array([[_reversals(i * 5e-4) for i in range(steps)]] * len(variants))
    res = BatchSimulator(variants, nthread=2).run(dur, q0=q0, controllers=ctls, loads=loads, commands=commands)
    assert MACHINE.supply.mode == "load_sensing" and singles[0]["q_pump"].max() > 1e-3
    for single, r in zip(singles, res):
        assert r.error is None
        for name in single:
            assert np.array_equal(single[name], r.record[name], equal_nan=True), name


# -- at rest without a transient -------------------------------------------------------------------
NO_LEAK = {**{f"{j}.internal_leakage": 0.0 for j in J}, **{f"{j}.external_leakage": 0.0 for j in J}}


@pytest.mark.parametrize("over", [{}, NO_LEAK, {"oil.air_fraction": 0.0, "oil.hose_bulk_modulus": 0.0},
                                  {"supply.mode": "constant_pressure", "plant.supply_pressure": 20e6, **NO_LEAK},
                                  {"plant.payload_kg": 800.0}])
def test_the_machine_starts_at_rest_without_a_transient(over):
    """Valves closed (inside the overlap, behind check valves), pumps at standby: the machine
    holds its pose from the first step; only the leakage moves it (tens of micrometres in 1 s;
    without leakage it does not move and the forces are the holding forces to round-off)."""
    params = MACHINE.with_overrides(over)
    rec = _run(params, lambda t: (0.0, 0.0, 0.0), 1.0)
    sp = params.supply
    leaks = params.boom.external_leakage > 0
    assert np.max(np.linalg.norm(rec["tip"] - rec["tip"][0], axis=1)) < (1e-4 if leaks else 1e-7)
    assert np.max(np.abs(rec["hd"])) < (1e-4 if leaks else 1e-7)
    assert np.ptp(rec["p_supply"]) < 1e3
    target = sp.ls_margin if sp.mode == "load_sensing" else params.plant.supply_pressure
    assert rec["p_supply"][0] == pytest.approx(target, rel=0.01)
    assert rec["q_pump"].max() < 0.03 * sp.max_flow  # standby: the pump makes up the leakage only
    hold = Simulator(params).holding_forces(rec["q"][0])
    force = rec["force"][0] + params.plant.viscous_friction * rec["hd"][0]
    np.testing.assert_allclose(force, hold, rtol=1e-3 if leaks else 1e-9, atol=1e-6)
    assert np.all(rec["q1"] == 0.0) and np.all(rec["q2"] == 0.0)


# -- the supply node over a run with saturation ----------------------------------------------------
def _saturating(t):
    """Every function opened (demand 560 L/min > the pumps' 400), the boom into its end stop at
    t ~ 1.4 s (the pump line up to the cut-off, over the main relief), the boom alone held
    against the stop, closing."""
    if t < 0.1:
        return (0.0, 0.0, 0.0)
    if t < 1.9:
        return (1.0, 0.7, 0.9)
    if t < 2.3:
        return (0.5, 0.0, 0.0)
    return (0.0, 0.0, 0.0)


def _saturated(substeps):
    # the pumps at full flow into the main relief: without the engine, whose torque limiter would
    # destroke them at 35 MPa (tests/test_engine.py)
    params = MACHINE.with_overrides({"supply.pressure_cutoff": 35e6,  # cut-off at the relief: it overshoots
                                     "plant.hydraulic_substeps": substeps, "engine.model": "none"})
    sim = Simulator(params)
    q0 = sim.home_q.copy()
    q0[0] = 0.857  # boom cylinder at 90 % of its stroke
    return params, sim, sim.run(2.8, q0=q0, command=_saturating)


@pytest.fixture(scope="module")
def saturated():
    return _saturated(MACHINE.plant.hydraulic_substeps)


def test_supply_node_mass_balance_over_a_run_with_saturation():
    """pump flow = sum of meter-in flows + relief + leakage + compression of the node, step by
    step, to 1e-6 of the throughput, read back from the record (the meter-in flows from q1/q2
    and the openings, relief and leakage from their laws at p_supply, compression from the oil
    content of the node). With one hydraulic sub-step per record row, so that every term can
    be read back from the record (with n sub-steps a row holds the step's mean flows and its
    end pressure: relief and leakage at the end pressure are not their means); the machine's n
    sub-steps are this update at dt/n, bit for bit (tests/test_kernel.py), so it holds per
    sub-step."""
    params, sim, rec = _saturated(1)
    sp = params.supply
    dt = sim.dt
    a = metering_openings(rec, params, sim.valve_sign)
    q_in = _meter_in(rec, a).sum(axis=1)
    ps = rec["p_supply"]
    relief = np.where(ps > sp.main_relief_pressure, sp.max_flow / sp.relief_override * (ps - sp.main_relief_pressure), 0.0)
    leak = sp.leakage * (ps - params.plant.tank_pressure)
    w = np.array([c.oil_specific_volume(x, params.plant.bulk_modulus, params.oil.air_fraction,
                                        params.oil.polytropic_index, params.oil.atmospheric_pressure) for x in ps])
    m = _oil(ps, sp.volume, params)
    comp = w[:-1] * np.diff(m) / dt
    q = rec["q_pump"][1:]
    assert q.max() == pytest.approx(sp.max_flow, rel=1e-6)  # the pumps saturated
    assert relief.max() > 0.05 * sp.max_flow  # the main relief carried flow
    assert (ps > 34e6).sum() > 10
    resid = q - q_in[1:] - relief[1:] - leak[1:] - comp
    throughput = np.sum(q)
    assert abs(resid.sum()) <= 1e-6 * throughput
    assert np.max(np.abs(resid)) <= 1e-6 * sp.max_flow
    # and no oil ever flowed from a cylinder back into the supply (check valves)
    assert _meter_in(rec, a).min() >= 0.0


def test_energy_pump_work_is_mechanical_work_plus_losses(saturated):
    """Pump work = piston work + throttling (meter-in incl. compensators, meter-out) + main
    relief + leakage (node, across the pistons, to tank) + oil stored, within 1 %, over the
    run with saturation and relief (no port relief or cavitation acting)."""
    params, sim, rec = saturated
    pl, sp = params.plant, params.supply
    dt = sim.dt
    assert rec["p1"].max() < pl.relief_pressure and rec["p2"].max() < pl.relief_pressure
    assert rec["p1"].min() > pl.vapour_pressure and rec["p2"].min() > pl.vapour_pressure
    a = metering_openings(rec, params, sim.valve_sign)
    ps, p1, p2, q1, q2 = rec["p_supply"], rec["p1"], rec["p2"], rec["q1"], rec["q2"]
    e_pump = np.sum(ps * rec["q_pump"]) * dt
    relief = np.where(ps > sp.main_relief_pressure, sp.max_flow / sp.relief_override * (ps - sp.main_relief_pressure), 0.0)
    e_relief = np.sum(ps * relief) * dt
    e_leak = np.sum(ps * sp.leakage * ps) * dt
    p_in = np.where(a > 0, p1, p2)
    e_throttle = np.sum((ps[:, None] - p_in) * _meter_in(rec, a)) * dt
    e_throttle += np.sum(np.where(a > 0, p2 * q2, np.where(a < 0, -p1 * q1, 0.0))) * dt  # meter-out to tank at 0
    a1 = np.array([j.head_area for j in params.joints])
    a2 = np.array([j.rod_area for j in params.joints])
    ci = np.array([j.internal_leakage for j in params.joints])
    ce = np.array([j.external_leakage for j in params.joints])
    e_leak += np.sum(ci * (p1 - p2) ** 2 + ce * p1 ** 2 + ce * p2 ** 2) * dt
    force = a1 * p1 - a2 * p2
    e_piston = np.sum(force[:-1] * np.diff(rec["h"], axis=0))
    # oil stored: the node and the chambers, start to end (small: the run starts and ends at rest)
    vols = lambda k: [(j.head_area * (rec["h"][k, i] - j.closed_length) + j.dead_volume_head,  # noqa: E731
                       j.rod_area * (j.closed_length + j.stroke - rec["h"][k, i]) + j.dead_volume_rod)
                      for i, j in enumerate(params.joints)]

    oil = params.oil

    def elastic(p, vol, hose):  # integral of p C(p) dp from 0 gauge at the volume vol [J]
        x = np.linspace(0.0, p, 401)
        cap = [c.chamber_capacitance(v, vol, hose, pl.bulk_modulus, oil.air_fraction,
                                     oil.polytropic_index, oil.atmospheric_pressure, oil.hose_bulk_modulus) for v in x]
        return np.trapezoid(x * np.array(cap), x)

    def stored(k):
        e = elastic(ps[k], sp.volume, oil.hose_fraction * sp.volume)
        for i, (v1, v2) in enumerate(vols(k)):
            j = params.joints[i]
            e += elastic(p1[k, i], v1, oil.hose_fraction * j.dead_volume_head)
            e += elastic(p2[k, i], v2, oil.hose_fraction * j.dead_volume_rod)
        return e

    e_stored = stored(-1) - stored(0)
    out = e_piston + e_throttle + e_relief + e_leak + e_stored
    print(f"pump {e_pump / 1e3:.1f} kJ = piston {e_piston / 1e3:.1f} + throttling {e_throttle / 1e3:.1f} + relief "
          f"{e_relief / 1e3:.2f} + leakage {e_leak / 1e3:.2f} + stored {e_stored / 1e3:.3f} kJ; "
          f"imbalance {(e_pump - out) / e_pump:.3%}")
    assert e_pump > 5e4 and e_relief > 0.02 * e_pump
    assert out == pytest.approx(e_pump, rel=0.01)


# -- load sensing and flow sharing ----------------------------------------------------------------
def _tail(x, n=600):
    return x[-n:].mean(axis=0)


def test_load_sensing_keeps_the_margin_in_steady_flow():
    """Boom and arm opened within the pumps' flow: the pump pressure sits at the highest load
    pressure plus the margin (less its regulator band), within 5 %."""
    params = MACHINE
    sim = Simulator(params)
    rec = sim.run(4.0, command=lambda t: (0.6, -0.5, 0.0) if t > 0.1 else (0.0, 0.0, 0.0))
    a = metering_openings(rec, params, sim.valve_sign)
    p_in = np.where(a > 0, rec["p1"], np.where(a < 0, rec["p2"], -np.inf))
    p_ls = p_in.max(axis=1)
    tail = slice(-1000, None)
    target = p_ls[tail] + params.supply.ls_margin
    assert rec["q_pump"][tail].max() < 0.95 * params.supply.max_flow  # not saturated
    assert np.all(np.abs(rec["p_supply"][tail] - target) <= 0.05 * target)
    # every function at its compensated flow law k a sqrt(p_s - p_LS)
    q_in = _meter_in(rec, a)[tail].mean(axis=0)
    dp = (rec["p_supply"] - p_ls)[tail].mean()
    pl = params.plant
    for i in (0, 1):
        jp = params.joints[i]
        kk = pl.discharge_coefficient * jp.orifice_width * jp.max_spool_stroke * math.sqrt(2 / pl.density)
        kk *= abs(a[-1, i]) * (1.0 if a[-1, i] > 0 else jp.rod_port_ratio)
        assert q_in[i] == pytest.approx(kk * math.sqrt(dp), rel=0.02)


def _sharing(max_flow):
    params = MACHINE.with_overrides({"supply.max_flow": max_flow})
    sim = Simulator(params)
    return sim.run(2.0, command=lambda t: (0.8, -0.9, -0.9) if t > 0.1 else (0.0, 0.0, 0.0))  # all lifting/pushing


def test_saturated_pumps_slow_every_function_by_the_same_factor():
    free, sat = _sharing(0.05), _sharing(MACHINE.supply.max_flow)
    tail = slice(-2000, None)
    v_free, v_sat = np.abs(free["hd"][tail]).mean(axis=0), np.abs(sat["hd"][tail]).mean(axis=0)
    assert free["q_pump"][tail].mean() > 1.3 * MACHINE.supply.max_flow  # demand well above the pumps
    factor = v_sat / v_free
    print(f"slow-down factors boom/arm/bucket {factor}")
    assert np.all(factor < 0.85)
    assert np.ptp(factor) <= 0.05 * factor.mean()


# -- seal friction: Stribeck as frictionloss at F_s plus the sliding give-back ----------------------
def _tendon_rig(params):
    """The boom tendon pushed by a force with gravity off (MuJoCo's friction constraint at F_s,
    kernel.seal_friction_step adding back F_s - g(v) while sliding)."""
    sim = Simulator(params)
    m = sim.model
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[:3] = sim.home_q
    mujoco.mj_forward(m, d)
    cyl, _ = kn.constants(params, sim.dt, sim.valve_sign)
    return m, d, cyl[None].copy()


def _push(m, d, cyl, force, steps, v0=0.0):
    ctrl, hd = d.ctrl[None], d.ten_velocity[None]
    status = np.zeros(1, dtype=np.int64)
    if v0:
        from excavator_mj.plant.model import tendon_jacobian

        d.qvel[0] = v0 / tendon_jacobian(m, d)[0, 0]
    vs = []
    for k in range(steps):
        mujoco.mj_step1(m, d)
        ctrl[0, :] = 0.0
        ctrl[0, 0] = force(k * m.opt.timestep)
        kn.seal_friction_step(hd, cyl, status, ctrl)
        mujoco.mj_step2(m, d)
        vs.append(d.ten_velocity[0])
    return np.array(vs)


def test_stribeck_seal_friction_breaks_away_at_the_static_level_and_slides_at_coulomb():
    """Boom tendon, gravity off, pushed by a slow force ramp: it sticks (MuJoCo's soft friction
    constraint creeps at < 1e-4 m/s) through the Coulomb level and breaks away at the static
    level; a force between the two keeps a sliding cylinder at the Coulomb + viscous speed
    (F - F_c)/D, and does not move it from rest. Without the static level: the paper's Coulomb."""
    p = MACHINE
    fc, fs = p.boom.seal_friction, p.boom.static_friction
    m, d, cyl = _tendon_rig(p)
    assert m.tendon_frictionloss[0] == fs
    ramp = lambda t: 0.8 * fc + 500.0 * t  # noqa: E731  N
    v = _push(m, d, cyl, ramp, 12000)
    f_break = ramp(np.argmax(np.abs(v) > 2e-4) * m.opt.timestep)
    print(f"breakaway at {f_break:.0f} N (F_c {fc:.0f}, F_s {fs:.0f})")
    assert f_break == pytest.approx(fs, rel=0.05)
    f = 0.5 * (fc + fs)
    v_term = (f - fc) / p.plant.viscous_friction
    m, d, cyl = _tendon_rig(p)
    v = _push(m, d, cyl, lambda t: f, 4000, v0=v_term)
    mc, dc, cylc = _tendon_rig(p.with_overrides({"boom.static_friction": 0.0}))  # Coulomb F_c alone
    vc = _push(mc, dc, cylc, lambda t: f, 4000, v0=v_term)
    print(f"sliding at {f:.0f} N from {v_term:.3f} m/s: Stribeck {v[-1]:.4f} m/s, Coulomb {vc[-1]:.4f} m/s")
    assert v.min() > 0.5 * v_term  # keeps sliding (with F_s it would stop within 1 s)
    np.testing.assert_allclose(v, vc, rtol=1e-3)  # far above v_s the friction is F_c
    m, d, cyl = _tendon_rig(p)
    v = _push(m, d, cyl, lambda t: f, 2000)
    assert np.max(np.abs(v)) < 1e-4
    m, d, cyl = _tendon_rig(p.with_overrides({"boom.static_friction": 0.0}))
    ramp = lambda t: 0.5 * fc + 500.0 * t  # noqa: E731
    v = _push(m, d, cyl, ramp, 12000)
    assert ramp(np.argmax(np.abs(v) > 2e-4) * m.opt.timestep) == pytest.approx(fc, rel=0.05)


# -- convergence at the default step --------------------------------------------------------------
def _grid_reversals(t):
    """``_reversals`` switching on both grids: at t = 0.1 s and every 0.6 s, whole steps at dt and
    dt/10 (``t > 0.1`` switched at 0.1005 s at 0.5 ms and at 0.10005 s at 0.05 ms: a 0.45 ms later
    start of the coarse run, which is the command's sampling, not the simulator; it alone made
    0.6 of the paper plant's 2.07 mm)."""
    s = 1.0 if int(t / 0.6 + 1e-9) % 2 == 0 else -1.0
    return (s, -s, s) if t > 0.1 - 1e-9 else (0.0, 0.0, 0.0)


def _convergence(params, command, duration, r=10, until=None):
    """Max tip distance [m] and max pressure error (chambers per joint and the supply, relative
    to their peaks) against a step r times finer, over [0, until] (default: the whole run)."""
    a = _run(params, command, duration)
    b = _run(params.with_overrides({"plant.timestep": params.plant.timestep / r}), command, duration)
    b = {k: b[k][::r] for k in ("t", "tip", "p1", "p2", "p_supply")}
    m = a["t"] <= (duration if until is None else until) + 1e-9
    tip = np.max(np.linalg.norm(a["tip"][m] - b["tip"][m], axis=1))
    rel = max(np.max(np.max(np.abs(a[k][m] - b[k][m]), axis=0) / np.max(np.abs(b[k]), axis=0)) for k in ("p1", "p2"))
    rel_s = np.max(np.abs(a["p_supply"][m] - b["p_supply"][m])) / np.max(np.abs(b["p_supply"]))
    return tip, rel, rel_s


#: the paper plant with the machine's integration (plant.hydraulic_substeps = 2: its default since issue 18)
PAPER_SUB = PAPER.with_overrides({"plant.hydraulic_substeps": MACHINE.plant.hydraulic_substeps})


def test_machine_converges_at_the_default_step_on_smooth_commands():
    """Sines (as test_hydraulics, 5 s): tip within 1 mm of a 10x finer step; pressures within 2 %
    until 2.5 s. From 2.5 to 3 s the bucket slides at about its Stribeck speed (5-30 mm/s, v_s
    10 mm/s: the falling friction is negative damping) while the LS pump destrokes and restrokes
    every 30-50 ms; that hunting is sensitive to any perturbation: dt/10 against dt/40 differs
    there by 3.3 % (supply) and 1.0 % (chambers), as much as dt against dt/40 (3.5 %, 2.5 %),
    while before it the error falls as dt (supply 0.72 / 0.17 / 0.06 % at dt, dt/4, dt/10;
    docs/plant.md). Over the whole run: chambers within 3 %, supply within 5 % (the hunting's
    phase, not the step: scaling the boom and bucket sines by 1 +- 1e-4 or 1e-3 moves this supply
    error over 2.3-4.5 % (1.0-4.4 % before the tied-load flow-sharing fix, issue 18 item 7), the
    chambers' over 0.8-1.2 % (0.6-2.7 % before))."""
    tip, rel, rel_s = _convergence(MACHINE, _sines, 5.0)
    tip_e, rel_e, rel_se = _convergence(MACHINE, _sines, 5.0, until=2.5)
    print(f"machine, sines: tip {tip * 1e3:.2f} mm, chambers {rel:.2%}, supply {rel_s:.2%} of a 10x finer step; "
          f"until 2.5 s: chambers {rel_e:.2%}, supply {rel_se:.2%}")
    assert tip < 1e-3 and rel < 0.03 and rel_s < 0.05
    assert rel_e < 0.02 and rel_se < 0.02


@pytest.mark.parametrize("name,params", [("machine", MACHINE), ("paper, 2 sub-steps", PAPER_SUB),
                                         ("paper legacy", LEGACY)])
def test_convergence_through_full_reversals_into_the_relief(name, params):
    """Full-amplitude reversals: every scheme converges in first order (dt/2 halves the error)."""
    tip, rel, rel_s = _convergence(params, _grid_reversals, 3.0)
    half = params.with_overrides({"plant.timestep": params.plant.timestep / 2})
    tip2, rel2, rel_s2 = _convergence(half, _grid_reversals, 3.0, r=5)
    rel, rel2 = max(rel, rel_s), max(rel2, rel_s2)
    print(f"{name}, reversals: dt 0.5 ms tip {tip * 1e3:.2f} mm, pressures {rel:.2%}; "
          f"dt 0.25 ms tip {tip2 * 1e3:.2f} mm, pressures {rel2:.2%}")
    assert tip2 < 0.65 * tip and rel2 < 0.65 * rel
    assert tip < 2e-3 and rel < 0.06


@pytest.mark.parametrize("name,params", [("machine", MACHINE), ("paper, 2 sub-steps", PAPER_SUB)])
def test_reversals_meet_1_mm_and_2_percent_at_the_default_step(name, params):
    """The issue's target, full reversals into the relief at 0.5 ms, with the valve aligned with
    the step and the pressures in 2 sub-steps (plant.hydraulic_substeps; docs/plant.md)."""
    tip, rel, rel_s = _convergence(params, _grid_reversals, 3.0)
    print(f"{name}, reversals: tip {tip * 1e3:.2f} mm, chambers {rel:.2%}, supply {rel_s:.2%}")
    assert tip < 1e-3 and rel < 0.02 and rel_s < 0.02


def test_the_paper_preset_is_the_aligned_update_and_the_legacy_one_misses_1_mm_and_2_percent():
    """Issue 18 item 9: the paper preset integrates as the machine (2 sub-steps); the first
    version's update stays as the preset paper_legacy (the earlier records bit for bit), which
    misses the target through full reversals (1.39 mm / 5.0 %: the spool a step ahead of the
    chambers; docs/plant.md)."""
    assert PAPER.plant.hydraulic_substeps == 2 and PAPER == PAPER_SUB and LEGACY.plant.hydraulic_substeps == 0
    tip, rel, rel_s = _convergence(LEGACY, _grid_reversals, 3.0)
    assert not (tip < 1e-3 and rel < 0.02 and rel_s < 0.02)
    assert tip > 1.2e-3 and rel > 0.04


# -- the command line ---------------------------------------------------------------------------
def test_simulate_runs_the_machine_preset(tmp_path, capsys):
    from excavator_mj.cli import main
    from excavator_mj.plant.record import Record

    out = tmp_path / "m.npz"
    assert main(["simulate", "--params", "paper_circuit", "--doublet", "arm", "--duration", "1.5", "--record", str(out)]) == 0
    rec = Record.load(out)
    assert rec.meta["params"]["supply"]["mode"] == "load_sensing"
    assert rec["p_supply"].shape == rec["t"].shape and rec["q_pump"].max() > 1e-3


# -- abuse -------------------------------------------------------------------------------------
_segment = st.tuples(st.floats(0.05, 1.0), *(st.sampled_from([-1.0, -0.6, -0.2, 0.0, 0.1, 0.3, 0.7, 1.0]),) * 3)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(segments=st.lists(_segment, min_size=1, max_size=5), payload=st.floats(0.0, 2000.0),
       mode=st.sampled_from(["load_sensing", "constant_pressure"]))
def test_abuse_random_valve_sequences_on_the_machine_stay_physical(segments, payload, mode):
    """Random reversals, saturation and end stops on the machine: finite, pressures within
    [vapour, port relief], supply within [vapour, main relief + override], no reverse flow into
    the supply, no MuJoCo warnings."""
    params = MACHINE.with_overrides({"plant.payload_kg": payload, "supply.mode": mode, "plant.supply_pressure": 25e6})
    sim = Simulator(params)
    ends = np.cumsum([s[0] for s in segments])

    def command(t):
        return segments[min(int(np.searchsorted(ends, t, side="right")), len(segments) - 1)][1:]

    rec = sim.run(float(ends[-1]) + 0.3, command=command)
    pl, sp = params.plant, params.supply
    for key in rec:
        assert np.all(np.isfinite(rec[key]) | np.isnan(rec[key]) & (key in ("ref", "dhat", "q_sensed"))), key
    for key in ("p1", "p2"):
        assert rec[key].min() >= pl.vapour_pressure - 1.0 and rec[key].max() <= pl.relief_pressure + 1.0
    assert rec["p_supply"].min() >= pl.vapour_pressure - 1.0
    assert rec["p_supply"].max() <= sp.main_relief_pressure + sp.relief_override
    assert 0.0 <= rec["q_pump"].min() and rec["q_pump"].max() <= sp.max_flow * (1 + 1e-9)
    assert _meter_in(rec, metering_openings(rec, params, sim.valve_sign)).min() >= 0.0
    assert all(w.number == 0 for w in sim.data.warning)


@pytest.mark.parametrize("preset", ["paper", "paper_circuit"])
def test_params_to_dict_is_dataclasses_asdict(preset):
    """Every record's meta carries Params.to_dict (written out for speed): the same dict as
    dataclasses.asdict, keys in order and value types included, tables too."""
    import dataclasses

    p = load_params(preset, {"boom.metering_spool": [0.0, 0.5, 1.0], "boom.metering_area": [0.0, 0.4, 1.0]}) \
        if preset == "paper_circuit" else load_params(preset)
    want = {f.name: dataclasses.asdict(getattr(p, f.name)) for f in dataclasses.fields(p)}
    got = p.to_dict()
    assert got == want
    assert [list(v) for v in got.values()] == [list(v) for v in want.values()]
    assert all(type(got[s][k]) is type(want[s][k]) for s in want for k in want[s])


def test_a_state_dependent_load_gets_the_tips_world_velocity_with_the_base_rocking():
    """The tip velocity handed to a state-dependent tip load (the soil's) is the tip's world velocity
    (``mujoco.mj_objectVelocity``), the rocking base's pitch and heave included (kernel.tip_velocity +
    kernel.add_base_velocity); without the base's share it was off by up to 0.36 m/s on the machine's
    dig cycle (base pitch rate up to 0.048 rad/s, 7 m lever)."""
    import mujoco

    from excavator_mj.paths import scenarios_dir
    from excavator_mj.task.runner import run_task
    from excavator_mj.task.scenario import load_scenario

    scn = load_scenario(scenarios_dir() / "dig_machine.toml",
                        {"soil.preset": "clay", "trajectory.durations": [0.4, 0.9, 0.6, 0.05, 0.05]}, params="machine")
    log = []

    def wrap(sim, load):
        m, d = sim.model, sim.data
        v6 = np.zeros(6)

        def f(t, tip, vel):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, sim.info.tip_site, v6, 0)
            log.append((vel[0], vel[1], v6[3], v6[5], d.qvel[sim.info.base_dof[1]]))
            return load(t, tip, vel)

        return f

    r = run_task(scn, kind="p+ff+hinf-dob", design="machine.toml", wrap_load=wrap)
    a = np.array(log)
    assert r.error is None and len(a) > 3000
    assert np.abs(a[:, 4]).max() > 1e-3  # the base does rock
    err = np.hypot(a[:, 0] - a[:, 2], a[:, 1] - a[:, 3]).max()
    assert err <= 1e-9 * max(np.hypot(a[:, 2], a[:, 3]).max(), 1e-3), err
