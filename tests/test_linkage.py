"""The 20 t machine's bucket four-bar (models/machine.xml) against an independent planar solution.

The analytic reference closes the loop by intersecting two circles (rocker about G, H link
about the bucket's lever pin D) in the arm frame, from the pins read off the model at its
reference pose; the model closes it with MuJoCo's connect constraint (``plant.linkage``:
Newton on the constraint residual, then the chain map N for the rates).
"""

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from excavator_mj.errors import UserError
from excavator_mj.plant.linkage import close_loop, residual
from excavator_mj.plant.params import load_params
from excavator_mj.plant.sim import Simulator


@pytest.fixture(scope="module")
def sim():
    return Simulator(load_params("machine"))


def _arm_frame_pins(m):
    """G, C0, E0 (= D0), B, A in the arm frame at the model's reference pose (all angles 0)."""
    g = m.body_pos[m.body("rocker").id][[0, 2]]
    c0 = g + m.body_pos[m.body("hlink").id][[0, 2]]
    e0 = c0 + m.site_pos[m.site("hlink_end").id][[0, 2]]
    b = m.body_pos[m.body("bucket").id][[0, 2]]
    d0 = b + m.site_pos[m.site("bucket_lever").id][[0, 2]]
    a = m.site_pos[m.site("bucket_cyl_a").id][[0, 2]]
    c_site = g + m.site_pos[m.site("bucket_cyl_b").id][[0, 2]]
    assert np.allclose(c_site, c0) and np.allclose(e0, d0, atol=1e-12)
    return g, c0, b, d0, a


def analytic_h(m, theta):
    """Bucket cylinder length h(theta) [m] by circle intersection, on the reference branch."""
    g, c0, b, d0, a = _arm_frame_pins(m)
    lr, lh = np.linalg.norm(c0 - g), np.linalg.norm(d0 - c0)
    lever = d0 - b
    ld, delta = np.linalg.norm(lever), math.atan2(lever[1], lever[0])
    # the branch at the reference: which side of the line D -> G the pin C lies on
    u0, v0 = g - d0, c0 - d0
    side0 = np.sign(u0[0] * v0[1] - u0[1] * v0[0])
    out = []
    for th in np.atleast_1d(theta):
        d = b + ld * np.array([math.cos(th + delta), math.sin(th + delta)])
        e = g - d
        dist = np.linalg.norm(e)
        along = (lh**2 - lr**2 + dist**2) / (2 * dist)
        across = math.sqrt(lh**2 - along**2)
        u = e / dist
        n = np.array([-u[1], u[0]])
        c = d + along * u + side0 * across * n
        out.append(np.linalg.norm(c - a))
    return np.array(out)


def test_link_gain_against_analytic_four_bar(sim):
    lo, hi = sim.info.joint_range[2]
    thetas = np.linspace(lo, hi, 37)
    h_ref = analytic_h(sim.model, thetas)
    eps = 1e-6
    dh_ref = (analytic_h(sim.model, thetas + eps) - analytic_h(sim.model, thetas - eps)) / (2 * eps)
    for th, h, dh in zip(thetas, h_ref, dh_ref):
        q = np.array([0.2, -1.6, th])
        arms = sim.moment_arms(q)  # leaves the state at q
        assert abs(sim.data.ten_length[2] - h) <= 1e-6
        assert abs(arms[2] - dh) <= 1e-5 * abs(dh)
    assert np.all(dh_ref < 0)  # one sign over the whole range: the valve sign holds


def test_virtual_work(sim):
    """F hdot = tau thetadot: the cylinder's rate from MuJoCo's state (qvel = N qdot) against
    the torque gain of the analytic four-bar."""
    rng = np.random.default_rng(3)
    lo, hi = sim.info.joint_range[2]
    for _ in range(20):
        th = rng.uniform(lo, hi)
        qd = rng.normal(size=3)
        sim.set_state([0.1, -1.2, th], qd)
        eps = 1e-6
        gain = (analytic_h(sim.model, th + eps) - analytic_h(sim.model, th - eps))[0] / (2 * eps)
        force = 3.9e5
        assert abs(force * sim.data.ten_velocity[2] - force * gain * qd[2]) <= 1e-6 * abs(force * gain * qd[2])


def test_torque_transmission_through_the_constraint(sim):
    """Without gravity and friction, a cylinder force F balanced by a bucket torque
    -F dh/dtheta leaves the chain at rest: MuJoCo's constraint forces carry the gain (to the
    soft constraint's 1 - d = 1e-4 of the unbalanced acceleration)."""
    m = sim.model
    gravity, friction = m.opt.gravity.copy(), m.tendon_frictionloss.copy()
    m.opt.gravity[:] = 0
    m.tendon_frictionloss[:] = 0
    try:
        d = sim.data
        b = sim.info.joint_dof[2]
        for th in np.linspace(*sim.info.joint_range[2], 7):
            gain = sim.moment_arms([0.3, -1.5, th])[2]
            d.ctrl[:] = 0
            d.ctrl[2] = 1e5
            mujoco.mj_forward(m, d)
            free = d.qacc[b]
            d.qfrc_applied[b] = -1e5 * gain
            mujoco.mj_forward(m, d)
            assert abs(d.qacc[b]) <= 2e-4 * abs(free)
    finally:
        m.opt.gravity[:] = gravity
        m.tendon_frictionloss[:] = friction
        sim.data.qfrc_applied[:] = 0


def test_full_range_sweep_keeps_the_loop_closed(sim):
    """Bucket valve fully open one way, then the other: the bucket turns through its whole
    range (>= 160 deg), the loop-closure violation stays <= 1e-5 m at every step."""
    violation = []
    link = sim.info.linkage

    def command(t):
        violation.append(np.linalg.norm(residual(sim.model, sim.data, link)))
        return [0.0, 0.0, 1.0 if t < 4.0 else -1.0]

    rec = sim.run(9.0, command=command)
    q = rec["q"][:, 2]
    assert math.degrees(q.max() - q.min()) >= 160.0
    lo, hi = sim.info.joint_range[2]
    assert q.min() <= lo + 0.02 and q.max() >= hi - 0.02  # end stop to end stop
    assert max(violation) <= 1e-5


def test_bucket_rotation_range(sim):
    lo, hi = sim.info.joint_range[2]
    assert math.degrees(hi - lo) >= 160.0


def test_a_linkage_that_cannot_close_names_the_angle(sim):
    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[sim.info.linkage.bucket_qpos] = 0.0
    saved = m.body_pos[m.body("rocker").id].copy()
    m.body_pos[m.body("rocker").id][0] -= 0.9  # the rocker pivot too far from the lever
    try:
        d.qpos[sim.info.linkage.bucket_qpos] = -2.0
        with pytest.raises(UserError, match=r"bucket: the bucket linkage cannot close at -?\d+\.\d+ deg"):
            close_loop(m, d, sim.info.linkage)
    finally:
        m.body_pos[m.body("rocker").id] = saved


def test_recording_draws_the_linkage_closed(sim):
    """The Rerun recording's kinematics (recorded angles only) close the four-bar too."""
    from excavator_mj.review.recording import _kinematics

    m = sim.model
    rng = np.random.default_rng(5)
    lo, hi = sim.info.joint_range.T
    Q = lo + rng.random((6, 3)) * (hi - lo)
    _, _, site = _kinematics(m, list(sim.info.joint_qpos), Q)
    gap = site[:, m.site("hlink_end").id] - site[:, m.site("bucket_lever").id]
    assert np.abs(gap).max() <= 1e-9


def test_warm_poses_along_a_path_equal_the_cold_ones(sim):
    """``moment_arms(q, warm=True)`` along a sweep (the pump timing's demand) closes the loop from
    the last pose: the same branch and gains as the continuation from the reference pose, also
    across a jump wider than a continuation step (then it starts cold)."""
    lo, hi = sim.info.joint_range[2]
    path = [np.array([0.3, -1.0, b]) for b in np.linspace(lo, hi, 60)] + [np.array([0.3, -1.0, lo])]
    cold = np.array([sim.moment_arms(q) for q in path])
    warm = np.array([sim.moment_arms(q, warm=True) for q in path])
    np.testing.assert_allclose(warm, cold, rtol=0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(target=st.floats(0.0, 1.0), start=st.floats(0.0, 1.0), warm=st.booleans())
def test_the_compiled_closure_closes_on_the_assembly_branch(sim, target, start, warm):
    """``close_loop`` (compiled: ``linkage.close_compiled``) from any closed pose of the range,
    warm or cold, to any bucket angle of it: the loop closed to 1e-9 m, the bucket at the target,
    and the linkage's angles those of the continuation from the reference pose (the assembly
    branch; the analytic two-circle solution checks that branch above) to 1e-9 rad."""
    m, link = sim.model, sim.info.linkage
    lo, hi = sim.info.joint_range[2]
    d = mujoco.MjData(m)
    d.qpos[link.bucket_qpos] = lo + start * (hi - lo)
    close_loop(m, d, link)  # a closed start
    d.qpos[link.bucket_qpos] = lo + target * (hi - lo)
    close_loop(m, d, link, warm=warm and abs(target - start) * (hi - lo) < math.radians(5.0))
    assert d.qpos[link.bucket_qpos] == lo + target * (hi - lo)
    mujoco.mj_kinematics(m, d)
    assert np.abs(residual(m, d, link)[[0, 2]]).sum() <= 1e-9
    ref = mujoco.MjData(m)
    ref.qpos[link.bucket_qpos] = lo + target * (hi - lo)
    close_loop(m, ref, link)
    np.testing.assert_allclose(d.qpos[list(link.qpos)], ref.qpos[list(link.qpos)], rtol=0, atol=1e-9)
