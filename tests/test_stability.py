"""The 20 t machine's tipping margin (plant/stability.py) against MuJoCo's own generalised
forces on the base's pitch joint (an independent route: recursive Newton-Euler and J^T F)."""

import numpy as np
import pytest

from excavator_mj.plant.params import load_params
from excavator_mj.plant.sim import Simulator
from excavator_mj.plant.stability import tipping_margin, tipping_margins
from excavator_mj.task.scenario import load_scenario, machine_scenario
from excavator_mj.task.runner import run_task


@pytest.fixture(scope="module")
def sim():
    return Simulator(load_params("machine"))


def _edge_moments(sim, q, f):
    """Stability and load moments about the front edge from the pitch joint's generalised
    forces: the pitch axis (the tracks' centre c) carries gravity's moment (qfrc_bias) and the
    tip force's (J_tip^T F); moving the axis to the edge e adds W (c_x - e_x) and F_z (e_x - c_x)."""
    m, d = sim.model, sim.data
    sim.set_state(q)
    pitch = m.joint("base_pitch")
    c = d.xanchor[pitch.id]
    e = d.site_xpos[m.site("tipping_front").id]
    W = float(np.linalg.norm(m.opt.gravity)) * float(m.body_subtreemass[m.body("base").id])
    # the hinge axis is -y: a positive generalised force turns the machine x -> z (nose up)
    grav_c = -d.qfrc_bias[pitch.dofadr[0]]  # nose-up moment of the weights about c
    jac = sim._tip_jac_full()[[0, 2]][:, pitch.dofadr[0]]
    load_c = float(jac @ f)  # nose-up moment of the tip force about c
    # moved to the edge e (on the ground like c): + (c - e) x F
    stab = grav_c + W * (e[0] - c[0])  # nose-up moment of the weights about e
    load = -(load_c + f[1] * (c[0] - e[0]))  # nose-down moment of the tip force about e
    return stab, load


@pytest.mark.parametrize("q_deg, f", [((30, -110, -50), (0.0, 0.0)), ((30, -110, -50), (2e3, -2e4)),
                                      ((0, -30, 0), (0.0, -3e4)), ((45, -140, -100), (-5e3, 1e4))])
def test_margin_against_the_pitch_joint(sim, q_deg, f):
    q = np.radians(q_deg)
    stab, load = _edge_moments(sim, q, np.array(f))
    expected = (stab - load) / stab
    got = tipping_margin(sim, q, f)
    assert got <= expected + 1e-9
    if f[1] <= 0:  # a downward tip force: the front edge is the one that binds
        assert got == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_no_load_is_one_and_a_tipping_load_is_zero(sim):
    q = np.radians([0.0, -30.0, 0.0])  # full reach
    assert tipping_margin(sim, q) == pytest.approx(1.0)
    lo, hi = 0.0, 2e5
    for _ in range(60):  # the downward tip force that puts the machine on its front edge
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if tipping_margin(sim, q, (0.0, -mid)) > 0 else (lo, mid)
    stab, _ = _edge_moments(sim, q, np.zeros(2))
    sim.set_state(q)
    arm = sim.data.site_xpos[sim.info.tip_site][0] - sim.data.site_xpos[sim.model.site("tipping_front").id][0]
    assert lo == pytest.approx(stab / arm, rel=1e-9)
    # about 4 t at 9.6 m from the swing centre: a 20 t class machine's tipping load at full reach
    assert 25e3 < lo < 60e3


def test_the_task_reports_it():
    # training scenario T2 of docs/control.md (10 s path, 6 + 6 kN at 1 Hz), not the held-out one
    scn = machine_scenario(load_scenario(None, {"controller.kind": "p+ff", "disturbance.frequency": 1.0}),
                           "machine", duration=10.0)
    r = run_task(scn)
    assert 0.0 < r.metrics["tipping_margin"] < 1.0
    rows = tipping_margins(Simulator(load_params("machine")), np.asarray(r.record["q"]),
                           np.asarray(r.record["f_ext"]), every=1)
    assert r.metrics["tipping_margin"] == pytest.approx(np.nanmin(rows), abs=2e-3)  # every 10 ms vs every step


def test_the_paper_plant_has_none():
    sim = Simulator(load_params("paper"))
    assert tipping_margin(sim, sim.home_q) is None


def _margins_python(sim, Q, F, swing):
    """The margin of each row by the Python bindings: ``linkage.close_loop`` (its Newton on
    numpy's solve) and MuJoCo's kinematics, every edge at the row's swing angle (the module
    docstring's moments, written out again)."""
    import math

    import mujoco

    from excavator_mj.plant.linkage import close_loop

    m, info = sim.model, sim.info
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    base = m.body("base").id
    weight = float(np.linalg.norm(m.opt.gravity)) * float(m.body_subtreemass[base])
    edges = [(m.site(name).id, axis, sign) for name, axis, sign in
             (("tipping_front", 0, 1.0), ("tipping_rear", 0, -1.0), ("tipping_left", 1, 1.0), ("tipping_right", 1, -1.0))]
    out = []
    for q, (fx, fz), psi in zip(Q, F, swing):
        d.qpos[list(info.joint_qpos)] = q
        d.qpos[info.swing_qpos] = 0.0
        close_loop(m, d, info.linkage)  # from the reference pose every row: no warm start
        d.qpos[info.swing_qpos] = psi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        g, p = d.subtree_com[base], d.site_xpos[info.tip_site]
        worst = math.inf
        for site, axis, sign in edges:
            e = d.site_xpos[site]
            stab = sign * weight * (e[axis] - g[axis])
            load = sign * ((p[2] - e[2]) * fx - (p[0] - e[0]) * fz) if axis == 0 else sign * (-(p[1] - e[1]) * fz)
            worst = min(worst, (stab - load) / stab)
        out.append(worst)
    return np.array(out)


def test_the_compiled_rows_equal_the_python_closure_on_a_swinging_machine():
    """``tipping_margins``' compiled loop (its own Newton, warm from row to row) against the Python
    closure from the reference pose at every row, over a bucket sweep of 160 deg in 2 deg steps
    (the warm start and the continuation both used), swung 0-180 deg under a changing tip force."""
    sim = Simulator(load_params("machine", {"plant.model": "machine_swing"}))
    lo, hi = sim.info.joint_range[2]
    n = 81
    Q = np.stack([np.full(n, 0.5), np.full(n, -1.6), np.linspace(lo + 0.05, hi - 0.05, n)], axis=1)
    Q[40:44, 2] += np.radians([0.0, 20.0, -15.0, 30.0])  # jumps beyond a continuation step: a cold closure
    F = np.stack([np.linspace(-2e4, 2e4, n), np.linspace(-4e4, 1e4, n)], axis=1)
    swing = np.linspace(0.0, np.pi, n)
    rows = tipping_margins(sim, Q, F, swing=swing)
    ref = _margins_python(sim, Q, F, swing)
    np.testing.assert_allclose(rows, ref, rtol=1e-9, atol=1e-12)
    assert np.all(np.isfinite(rows)) and rows.min() < 0.9
