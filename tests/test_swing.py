"""The swing (issue 20 item 1): the upper structure on its swing joint, the swing motor as the
machine circuit's fourth (rotary) row, the parking brake (models/machine_swing.xml,
excavator_mj/plant/swing.py, kernel.swing_row; docs/machine.md "Swing").

Physics checks: the split of the base's mass, the motor's torque against the upper structure's
angular acceleration (J alpha = D (p_A - p_B) - friction), the energy balance of a free swing
(MuJoCo's mechanical energy against the work of the motor, the cylinders and the base preload),
the brake holding the upper structure on a slope (and the upper structure turning without it),
the spec sheet's swing speed and torque against the Cat 320 sheet, and the planar machine's
records untouched by the fourth row (the digest tests of test_meter_out.py / test_machine.py)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from excavator_mj.errors import UserError
from excavator_mj.plant import kernel as kn
from excavator_mj.plant.params import load_params
from excavator_mj.plant.sim import Simulator
from excavator_mj.plant.spec import swing_performance

SWING = {"plant.model": "machine_swing"}


@pytest.fixture(scope="module")
def swing_sim():
    return Simulator(load_params("machine", SWING))


def test_the_swing_model_splits_the_machines_base_without_changing_it():
    """Undercarriage + upper structure = models/machine.xml's base: the same total mass, centre of
    mass and inertia about it, at swing 0."""
    flat, sw = Simulator(load_params("machine")), Simulator(load_params("machine", SWING))
    for sim in (flat, sw):
        sim.set_state(sim.home_q)
    assert sw.info.swing and not flat.info.swing
    assert sw.model.body_subtreemass[1] == pytest.approx(flat.model.body_subtreemass[1], rel=1e-12)
    np.testing.assert_allclose(sw.data.subtree_com[1], flat.data.subtree_com[1], atol=1e-6)
    # the composite inertia about the base's own centre of mass: the two bodies together give the base's
    m, d = sw.model, sw.data
    b, u = m.body("base").id, m.body("upper").id
    c = flat.data.xipos[flat.model.body("base").id]
    total = np.zeros((3, 3))
    for body in (b, u):
        R = d.ximat[body].reshape(3, 3)
        inertia = R @ np.diag(m.body_inertia[body]) @ R.T
        r = d.xipos[body] - c
        total += inertia + m.body_mass[body] * (r @ r * np.eye(3) - np.outer(r, r))
    fm = flat.model
    R = flat.data.ximat[fm.body("base").id].reshape(3, 3)
    np.testing.assert_allclose(total, R @ np.diag(fm.body_inertia[fm.body("base").id]) @ R.T, atol=0.5)


def test_the_swing_motor_is_the_fourth_rotary_row_with_the_cat_320_torque():
    p = load_params("machine", SWING)
    cyl, _ = kn.constants(p, 5e-4, (1, -1, 1))
    assert cyl.shape == (4, kn.NCYL) and cyl[3, kn.ROT] == 1.0 and not np.any(cyl[:3, kn.ROT])
    d = p.swing.motor_displacement * p.swing.reduction_ratio / (2 * math.pi)
    assert cyl[3, kn.A1] == cyl[3, kn.A2] == pytest.approx(d, rel=1e-15)
    # the stall torque at the cross-port relief: the Cat 320 sheet's 74 kN m at 26.8 MPa
    assert d * p.swing.relief_pressure == pytest.approx(74e3, rel=0.01)


def test_the_motor_torque_accelerates_the_upper_structure_as_j_alpha(swing_sim):
    """From rest at full command: J psi'' = D (p_A - p_B) - T_friction over the first 0.3 s, J =
    M[swing, swing] at the home pose. At swing 0 the swing is decoupled from the planar attachment
    and the base's heave and pitch (the mass matrix's swing row has only its diagonal and the base
    roll's term, the upper structure's and attachment's product of inertia I_xz); the roll's
    reaction is a stiff 5.8 Hz oscillation of the tracks that averages out over the window."""
    sim = swing_sim
    sim.set_state(sim.home_q)
    M = np.zeros((sim.model.nv, sim.model.nv))
    mujoco.mj_fullM(sim.model, sim.data, M)
    k = sim.info.swing_dof
    roll = sim.info.base_dof[2]
    off = np.delete(M[k], [k, roll])
    assert np.max(np.abs(off)) < 1e-6 * M[k, k]
    assert 0.1 * M[k, k] < abs(M[k, roll]) < 0.5 * M[k, k]  # the coupling the roll adds
    rec = sim.run(1.0, swing=lambda t: 1.0 if t >= 0.2 else 0.0)
    t, w, torque = rec["t"], rec["swing_rate"], rec["swing_torque"]
    window = (t > 0.35) & (t < 0.65)  # the pressure built up (about 0.1 s), the speed still low
    alpha = np.gradient(w, t)[window]
    expected = (torque[window] - sim.params.swing.friction_torque) / M[k, k]
    assert np.mean(torque[window]) > 0.9 * 74e3  # port A at the relief: the full torque
    assert np.mean(alpha) == pytest.approx(np.mean(expected), rel=0.01)


def test_a_free_swing_balances_its_energy_within_one_percent():
    """MuJoCo's mechanical energy (kinetic + gravity + the tracks' springs) gained over an
    acceleration, 3 s of swing and the start of the stop equals the work of the swing motor, of
    the cylinder forces (their damping included) and of the base's preload, within 1 % of the
    motor's work (frictionless swing, seals and base dampers off: nothing else does work)."""
    o = {**SWING, "swing.friction_torque": 0.0, "base.pitch_damping": 1e-3, "base.heave_damping": 1e-3,
         "base.roll_damping": 1e-3,
         "boom.seal_friction": 0.0, "arm.seal_friction": 0.0, "bucket.seal_friction": 0.0}
    sim = Simulator(load_params("machine", o))
    m, d = sim.model, sim.data
    m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    _, preload = sim.start_loads(sim.home_q)
    sim.set_state(sim.home_q)
    mujoco.mj_energyPos(m, d)
    nb = len(sim.info.base_dof)  # heave, pitch, roll: the first dofs
    e0, base0 = float(d.energy[0]), d.qpos[:nb].copy()
    rec = sim.run(4.0, swing=lambda t: 1.0 if t < 3.0 else 0.0)
    mujoco.mj_energyPos(m, d)
    mujoco.mj_energyVel(m, d)
    gained = float(d.energy[0] + d.energy[1]) - e0

    def work(power):
        return float(np.sum(0.5 * (power[1:] + power[:-1])) * sim.dt)

    motor = work(rec["swing_torque"] * rec["swing_rate"])
    cylinders = work(np.sum(rec["force"] * rec["hd"], axis=1))
    base = float(preload[:nb] @ (d.qpos[:nb] - base0))
    assert motor > 1e4  # J: a real swing (the stop has begun: about 12 kJ left)
    assert abs(gained - (motor + cylinders + base)) < 0.01 * motor


def test_the_base_rolls_and_pitches_under_the_swung_machines_moment_as_its_springs_say():
    """Swung from 0 to about 95 deg and stopped, the machine's centre of mass moves sideways and
    back; at rest the tracks' roll and pitch springs carry the change of the weight's moment
    (the start pose's moment is the preload's): roll = -W dy_G / (k_roll - W h), pitch =
    -W dx_G / (k_pitch - W h), h the centre of mass's height over the axes (gravity's negative
    stiffness), dy_G, dx_G from the kinematics of the same pose on a rigid base. Within 1e-4."""
    b = load_params("machine", SWING).base
    # the roll spring is the pitch's Winkler foundation about the tracks' centre line: 2 tracks of
    # L 4.45 m x w 0.6 m at the Cat 320's 2.38 m gauge, k_s 1.5e7 N/m^3: k_s 2 L w ((g/2)^2 + w^2/12)
    assert b.roll_stiffness == pytest.approx(1.5e7 * 2 * 4.45 * 0.6 * (1.19 ** 2 + 0.6 ** 2 / 12), rel=0.005)
    sim = Simulator(load_params("machine", SWING))
    m, d, info = sim.model, sim.data, sim.info
    sim.set_state(sim.home_q)
    base = m.body("base").id
    weight = float(m.body_subtreemass[base]) * sim.params.plant.gravity
    g0 = d.subtree_com[base].copy()
    sim.run(8.0, swing=lambda t: 1.0 if t < 1.6 else 0.0)
    adr = [int(m.jnt_qposadr[j]) for j in info.base_id]  # heave, pitch, roll
    assert abs(d.qpos[info.swing_qpos]) > math.radians(80)  # swung
    assert np.max(np.abs(d.qvel[list(info.base_dof)])) < 1e-6  # and at rest
    rigid = mujoco.MjData(m)
    rigid.qpos[:] = d.qpos
    rigid.qpos[adr] = 0.0
    mujoco.mj_kinematics(m, rigid)
    mujoco.mj_comPos(m, rigid)
    g1 = rigid.subtree_com[base]
    h = g1[2] - rigid.xanchor[info.base_id[2]][2]
    roll = -weight * (g1[1] - g0[1]) / (b.roll_stiffness - weight * h)
    pitch = -weight * (g1[0] - g0[0]) / (b.pitch_stiffness - weight * h)
    assert abs(roll) > 1e-4 and abs(pitch) > 1e-4  # rad: both moved
    assert d.qpos[adr[2]] == pytest.approx(roll, rel=1e-4)
    assert d.qpos[adr[1]] == pytest.approx(pitch, rel=1e-4)


def _tilted(sim, degrees):
    """The machine on a side slope: gravity tilted about x by ``degrees`` (toward -y)."""
    g = sim.params.plant.gravity
    a = math.radians(degrees)
    sim.model.opt.gravity[:] = (0.0, -g * math.sin(a), -g * math.cos(a))


def test_the_parking_brake_holds_the_upper_structure_on_a_slope():
    """On a 10 deg side slope the upper structure (its centre of mass 1 m off the swing axis, 22 t
    with the attachment at home) feels a gravity torque about the swing axis; the engaged brake
    holds it (under 2e-4 rad in 3 s: the frictionloss constraint's creep, 0.92e-4 rad on the base
    without roll, 1.04e-4 with it), without the brake the sealed motor's leakage lets it turn."""
    held = Simulator(load_params("machine", SWING))
    free = Simulator(load_params("machine", {**SWING, "swing.brake_torque": 1e-6, "swing.friction_torque": 0.0}))
    drift = []
    for sim in (held, free):
        _tilted(sim, 10.0)
        rec = sim.run(3.0)
        assert np.all(rec["swing_brake"] == 1.0)
        drift.append(abs(rec["swing_angle"][-1]))
    assert drift[0] < 2e-4
    assert drift[1] > 1e-2


def test_the_swing_record_fields_and_their_units(swing_sim):
    from excavator_mj.plant.swing import SWING_FIELDS

    rec = swing_sim.run(0.2, swing=lambda t: 0.5 if t >= 0.1 else 0.0)
    n = len(rec["t"])
    for name, (cols, unit, _) in SWING_FIELDS.items():
        assert rec[name].shape == ((n,) if cols == 1 else (n, cols)), name
        assert unit
    np.testing.assert_allclose(rec["tip_world"][:, [0, 2]], rec["tip"], atol=0, rtol=0)
    assert rec["swing_brake"][0] == 1.0 and rec["swing_brake"][-1] == 0.0  # released by the command
    sw = swing_sim.params.swing
    d = sw.motor_displacement * sw.reduction_ratio / (2 * math.pi)
    np.testing.assert_allclose(rec["swing_torque"], d * (rec["swing_p"][:, 0] - rec["swing_p"][:, 1]), rtol=1e-12,
                               atol=1e-6)


def test_the_spec_sheet_swing_is_in_the_class():
    """Steady swing speed and peak torque from the dynamics against the Cat 320 sheet
    (11.3 rpm, 74 kN m; the class: Cat 320D3 11.0 rpm / 62 kN m to Hyundai R210 12.5 rpm)."""
    out = swing_performance(load_params("machine"))
    assert 10.5 <= out["swing_speed_rpm"] <= 12.5
    assert out["swing_speed_rpm"] == pytest.approx(11.3, rel=0.05)
    assert out["swing_torque_nm"] == pytest.approx(74e3, rel=0.02)
    assert swing_performance(load_params("paper")) == {"swing_speed_rpm": None, "swing_torque_nm": None}


def test_a_swing_command_on_a_plant_without_swing_is_refused():
    with pytest.raises(UserError, match="^swing: this plant has no swing joint"):
        Simulator(load_params("machine")).run(0.1, swing=lambda t: 1.0)


def test_the_swing_motor_needs_the_machines_pumps():
    with pytest.raises(UserError, match="^plant.model: 'machine_swing' drives its swing motor from the machine's pumps"):
        load_params("machine", {**SWING, "supply.mode": "ideal"})


def test_the_batch_engine_keeps_swing_and_planar_plants_apart():
    from excavator_mj.plant.batch import BatchSimulator

    with pytest.raises(UserError, match="^plant.model: plants with the swing .* cannot share a batch"):
        BatchSimulator([load_params("machine", SWING), load_params("machine")])


# -- the swing's identification and its controller's DOB (identification/swing.py, synthesis/swing.py)
@pytest.fixture(scope="module")
def swing_id():
    from excavator_mj.identification.swing import identify_swing

    return identify_swing(load_params("machine"))


def test_the_swing_identification_fits_both_poses(swing_id):
    """Double steps at the poses of max and min swing inertia: ARX and 2nd-order fits >= 85 % on
    the validation runs (the joints' target, issue 18 item 8), the poses' inertias the extremes
    of the model's 71-168e3 kg m^2, and the velocity gain the measured full-opening speed."""
    r = swing_id
    big, small = r.poses["max_inertia"], r.poses["min_inertia"]
    assert big.pose.inertia > 1.5e5 > 7e4 > small.pose.inertia
    for p in (big, small):
        assert p.fit >= 85.0 and p.fit_reduced >= 85.0
    assert r.nominal_fit >= 85.0
    # psi' = K u: the opening's speed, against the spec run's 10.98 rpm at full opening (1.150 rad/s)
    assert r.nominal.integrator_gain == pytest.approx(1.150, rel=0.06)
    # the heavier pose responds slower (its fast pole: the acceleration the motor's torque gives)
    assert big.reduced.fast_pole < small.reduced.fast_pole


def test_the_written_swing_model_reads_back(swing_id, tmp_path):
    from excavator_mj.identification.swing import load_swing_model, write_swing_toml

    path = tmp_path / "identified_swing.toml"
    write_swing_toml(path, swing_id)
    tf = load_swing_model(str(path))
    n = swing_id.nominal
    np.testing.assert_allclose(np.asarray(tf.den[0][0], float), [1.0, n.a1, n.a0], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(tf.num[0][0], float), [n.b0], rtol=1e-15)


def test_the_swing_dob_is_the_classical_dob_of_the_shipped_model():
    """The swing controller's DOB: at rest it estimates nothing; fed the nominal model's own
    response to an opening plus an input disturbance d, its estimate converges to d."""
    import control

    from excavator_mj.identification.swing import load_swing_model
    from excavator_mj.synthesis.swing import SwingController, load_swing_design

    design = load_swing_design("swing_machine_dob.toml")
    assert design.dob_bandwidth_rad_s > 0
    t = np.arange(0, 20.0, design.period)
    ctl = SwingController(design, t, np.zeros_like(t), np.zeros_like(t))
    ctl.reset(0.0, 0.0)
    assert ctl.step(0.0, 0.0, 0.0, 0.0, 0.0) == 0.0 and ctl.dhat == 0.0
    # the nominal plant psi = P (u + d) with d = 0.05 from t = 0, the controller in the loop
    P = control.c2d(control.ss(load_swing_model(design.plants)), design.period)
    x = np.zeros(P.A.shape[0])
    ctl.reset(0.0, 0.0)
    for k, tk in enumerate(t[:8000]):
        psi = float((P.C @ x)[0])
        u = ctl.step(tk, psi, 0.0, 0.0, 0.0)
        x = P.A @ x + P.B[:, 0] * (u + 0.05)
    assert ctl.dhat == pytest.approx(0.05, rel=0.02)


def test_a_swing_run_is_in_its_rerun_recording(swing_sim, tmp_path):
    """The recording of a swing run carries the swing's signals (angle, port pressures, torque,
    valve and brake), equal to the record's."""
    pytest.importorskip("rerun")
    from test_recording import read_recording, scalars

    from excavator_mj.review.recording import write_rrd

    rec = swing_sim.run(0.6, swing=lambda t: 0.8 if t >= 0.1 else 0.0)
    path = tmp_path / "swing.rrd"
    write_rrd(path, [("swing", rec)])
    data = read_recording(path)
    S = "/runs/swing/swing"
    np.testing.assert_array_equal(scalars(data[f"{S}/angle"])[:, 0], rec["swing_angle"])
    np.testing.assert_array_equal(scalars(data[f"{S}/pressure"]), rec["swing_p"])
    np.testing.assert_array_equal(scalars(data[f"{S}/torque"])[:, 0], rec["swing_torque"])
    valve = scalars(data[f"{S}/valve"])
    np.testing.assert_array_equal(valve[:, 0], rec["swing_command"])
    np.testing.assert_array_equal(valve[:, 2], rec["swing_brake"])
    # the 3D scene turns the upper structure by the recorded swing angle (a rotation about z)
    upper = data["/runs/swing/world/upper"]
    quat = np.array(upper["cols"]["Transform3D:quaternion"].flatten().to_numpy(zero_copy_only=False).tolist(),
                    dtype=float).reshape(-1, 4)  # x, y, z, w
    yaw = 2.0 * np.arctan2(quat[:, 2], quat[:, 3])
    np.testing.assert_allclose(yaw, np.interp(upper["t"] / 1e9, rec["t"], rec["swing_angle"]), atol=1e-6)
    assert yaw.max() > 0.02  # rad: it turned


def test_the_swing_record_layout_is_the_kernels():
    """``plant.swing.LAYOUT`` (the record's swing fields) is as wide as the table the compiled
    kernels write (``batch_loop.SWING_WIDTH``); their order is held by tests/test_batch_truck.py."""
    from excavator_mj.plant import batch_loop as bl
    from excavator_mj.plant.swing import LAYOUT

    assert sum(n for _, n in LAYOUT) == bl.SWING_WIDTH
