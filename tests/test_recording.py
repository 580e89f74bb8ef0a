"""Rerun recordings: read the .rrd back (rr.chunk.RrdReader) and check it against the run record."""

import argparse
import math

import mujoco
import numpy as np
import pyarrow as pa
import pytest
from scipy.spatial.transform import Rotation

from excavator_mj import JOINTS
from excavator_mj.errors import SimulationDiverged, UserError
from excavator_mj.plant.record import Record
from excavator_mj.review.recording import add_rrd_arguments, write_from_args, write_partial_rrd, write_rrd
from excavator_mj.plant.sim import Simulator

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402


# -- reading back ------------------------------------------------------------------------------------
def _column(batch, name):
    return batch.column(batch.schema.get_field_index(name))


def read_recording(path):
    """entity path -> {"static": {component: pylist}, "t": ns array, "cols": {component: arrow column}}."""
    out = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        e = out.setdefault(chunk.entity_path, {"static": {}, "t": None, "cols": {}, "timelines": set()})
        names = [f.name for f in batch.schema][1:]  # first column: row ids
        e["timelines"].update(chunk.timeline_names)
        if chunk.is_static:
            e["static"].update({n: _column(batch, n).to_pylist() for n in names})
        else:
            assert e["t"] is None, f"{chunk.entity_path}: one temporal chunk per entity expected"
            e["t"] = _column(batch, "sim_time").cast(pa.int64()).to_numpy()
            e["cols"] = {n: _column(batch, n) for n in names if n != "sim_time"}
    return out


def scalars(entity):
    col = entity["cols"]["Scalars:scalars"]
    return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)


def vec3(entity, name):
    col = entity["cols"][name]
    return np.array(col.flatten().flatten().to_numpy(zero_copy_only=False), dtype=float).reshape(len(col), 3)


def ns(t):
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


# -- runs ----------------------------------------------------------------------------------------------
def _command(t):
    return (0.6 if t < 0.5 else -0.6, 1.2 if t < 0.3 else 0.0, -0.3)  # arm saturates at first


def _push(t, tip, vel):
    return (-4000.0 if t >= 0.4 else 0.0, 1500.0)


class RampHold:
    """A small closed loop with the optional attributes the simulator records (ref, dhat)."""

    period = 1e-3
    name = "ramp-hold"

    def reset(self, t, q, qd, p1, p2):
        self.q0 = np.array(q)
        self.ref, self.dhat = list(self.q0), [0.0, 0.0, 0.0]

    def step(self, t, q, qd, p1, p2):
        ref = self.q0 + np.array([0.1 * min(t, 0.5), -0.05 * min(t, 0.5), 0.0])
        u = np.clip(5.0 * (ref - q), -1.0, 1.0)
        self.ref, self.dhat = list(ref), list(0.2 * u)
        return u


@pytest.fixture(scope="module")
def sim():
    return Simulator()


@pytest.fixture(scope="module")
def open_run(sim, tmp_path_factory):
    record = sim.run(1.0, command=_command, f_ext=_push)
    path = tmp_path_factory.mktemp("rrd") / "open.rrd"
    write_rrd(path, [("open", record)], model=sim.model, info=sim.info, recording_id="test-open",
              scenario_text="open-loop test: valve steps, tip push", params_text="[plant]\nsupply_pressure = 1e7\n")
    return record, path, read_recording(path)


@pytest.fixture(scope="module")
def closed_run(sim, tmp_path_factory):
    record = sim.run(0.8, controller=RampHold())
    path = tmp_path_factory.mktemp("rrd") / "closed.rrd"
    write_rrd(path, [("ramp", record)], model=sim.model, recording_id="test-closed", design_text="k_p = 5")
    return record, path, read_recording(path)


# -- content ---------------------------------------------------------------------------------------------
def test_entity_paths_and_timeline(open_run):
    record, _, data = open_run
    expected = ["/docs/summary", "/docs/scenario", "/docs/params", "/runs/open/meta", "/runs/open/world",
                "/runs/open/world/floor", "/runs/open/world/boom", "/runs/open/world/boom/boom_heel",
                "/runs/open/world/arm", "/runs/open/world/bucket", "/runs/open/world/bucket/bucket_shell",
                "/runs/open/world/tip/trace", "/runs/open/world/tip/force", "/runs/open/disturbance/f_ext"]
    for j in JOINTS:
        expected += [f"/runs/open/joints/{j}/angle", f"/runs/open/world/cylinders/{j}_cyl"]
        expected += [f"/runs/open/cylinders/{j}/{s}" for s in ("pressure", "force", "spool")]
    missing = [p for p in expected if p not in data]
    assert not missing, missing
    assert "/docs/design" not in data  # no text given, no document
    assert "/runs/open/joints/boom/error" not in data  # open loop: no reference, no error
    # one simulation-time timeline, no wall clock (log_time) or log_tick anywhere
    assert set().union(*(e["timelines"] for e in data.values())) == {"sim_time"}


def test_signals_equal_the_record(open_run):
    record, _, data = open_run
    n = record.n_samples
    for i, j in enumerate(JOINTS):
        angle = data[f"/runs/open/joints/{j}/angle"]
        np.testing.assert_array_equal(angle["t"], ns(record["t"]))
        np.testing.assert_array_equal(scalars(angle)[:, 0], record["q"][:, i])
        C = f"/runs/open/cylinders/{j}"
        pressures = np.column_stack([record["p1"][:, i], record["p2"][:, i]])
        np.testing.assert_array_equal(scalars(data[f"{C}/pressure"]), pressures)
        np.testing.assert_array_equal(scalars(data[f"{C}/force"])[:, 0], record["force"][:, i])
        spool = scalars(data[f"{C}/spool"])
        assert spool.shape == (n, 3)
        np.testing.assert_array_equal(spool[:, 0], record["command"][:, i])
        np.testing.assert_array_equal(spool[:, 1], record["spool"][:, i])
        np.testing.assert_array_equal(spool[:, 2], np.abs(record["command"][:, i]) >= 1.0)
    assert scalars(data["/runs/open/cylinders/arm/spool"])[:, 2].any()  # the 1.2 command saturates
    np.testing.assert_array_equal(scalars(data["/runs/open/disturbance/f_ext"]), record["f_ext"])
    names = data["/runs/open/cylinders/boom/pressure"]["static"]["SeriesLines:names"][0]
    assert names == ["p1 head [Pa]", "p2 rod [Pa]"]


def test_poses_are_at_the_display_rate(open_run):
    record, _, data = open_run
    frames = ns(np.arange(0, 51) / 50.0)  # 1 s at 50 Hz, both ends included
    for body in ("boom", "arm", "bucket"):
        np.testing.assert_array_equal(data[f"/runs/open/world/{body}"]["t"], frames)
    assert data["/runs/open/world/base"]["t"] is None  # welded to the world: static pose
    assert data["/runs/open/world/tip/force"]["t"].shape == frames.shape


def test_3d_scene_agrees_with_the_recorded_signals(sim, open_run):
    record, _, data = open_run
    m = sim.model
    t_frames = data["/runs/open/world/bucket"]["t"]
    idx = np.searchsorted(ns(record["t"]), t_frames)
    # the bucket pose carries the tip site onto the recorded tip
    pos = vec3(data["/runs/open/world/bucket"], "Transform3D:translation")
    quat = np.array(data["/runs/open/world/bucket"]["cols"]["Transform3D:quaternion"].flatten().flatten()
                    .to_numpy(zero_copy_only=False), dtype=float).reshape(-1, 4)
    tip_local = m.site_pos[m.site("tip").id]
    tip = pos + Rotation.from_quat(quat).apply(tip_local)  # scipy quaternions are x, y, z, w like Rerun's
    np.testing.assert_allclose(tip[:, [0, 2]], record["tip"][idx], atol=2e-5)
    # each cylinder is drawn pin to pin: its drawn length is the recorded cylinder length h
    for i, j in enumerate(JOINTS):
        strips = data[f"/runs/open/world/cylinders/{j}_cyl"]["cols"]["LineStrips3D:strips"].to_pylist()
        ends = np.array([[row[0][0], row[1][-1]] for row in strips])  # barrel start, rod end
        np.testing.assert_allclose(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1), record["h"][idx, i], atol=2e-5)
    # the tip trace strips, joined, are the tip at every recorded step
    trace = data["/runs/open/world/tip/trace"]["cols"]["LineStrips3D:strips"].to_pylist()
    joined = [trace[0][0][0]] + [p for row in trace[1:] for p in row[0][1:]]
    np.testing.assert_allclose(np.array(joined)[:, [0, 2]], record["tip"], atol=2e-5)
    # the force arrow points along f_ext, the largest drawn 2 m long
    vec = vec3(data["/runs/open/world/tip/force"], "Arrows3D:vectors")
    f = record["f_ext"][idx]
    np.testing.assert_allclose(vec[:, 0] * f[:, 1], vec[:, 2] * f[:, 0], atol=1e-6)
    assert np.max(np.linalg.norm(vec, axis=1)) == pytest.approx(2.0, rel=1e-6)


def test_capsules_span_the_mujoco_capsule(sim, open_run):
    _, _, data = open_run
    m = sim.model
    for name in ("boom_heel", "boom_nose", "arm_link"):
        g = m.geom(name).id
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])
        cap = data[f"/runs/open/world/{body}/{name}"]["static"]
        start = np.array(cap["Capsules3D:translations"][0][0])
        axis = Rotation.from_quat(cap["Capsules3D:quaternions"][0][0]).apply([0.0, 0.0, 1.0])
        end = start + axis * cap["Capsules3D:lengths"][0][0]
        R = Rotation.from_quat(m.geom_quat[g][[1, 2, 3, 0]]).as_matrix()
        half = m.geom_size[g][1] * R[:, 2]
        np.testing.assert_allclose([start, end], [m.geom_pos[g] - half, m.geom_pos[g] + half], atol=1e-6)
        assert cap["Capsules3D:radii"][0][0] == pytest.approx(m.geom_size[g][0], rel=1e-6)


def test_closed_loop_reference_error_and_dob(sim, closed_run):
    record, _, data = closed_run
    P = "/runs/ramp"
    for i, j in enumerate(JOINTS):
        angle = scalars(data[f"{P}/joints/{j}/angle"])
        np.testing.assert_array_equal(angle, np.column_stack([record["ref"][:, i], record["q"][:, i]]))
        error = record["ref"][:, i] - record["q"][:, i]
        np.testing.assert_array_equal(scalars(data[f"{P}/joints/{j}/error"])[:, 0], error)
    np.testing.assert_array_equal(scalars(data[f"{P}/disturbance/dhat"]), record["dhat"])
    # tip reference by forward kinematics of ref, checked with the simulator's own pose setter
    err = scalars(data[f"{P}/tip/error"])
    for k in (0, record.n_samples // 2, record.n_samples - 1):
        sim.set_state(record["ref"][k])
        ref_tip = sim.data.site_xpos[sim.info.tip_site][[0, 2]]
        np.testing.assert_allclose(err[k, :2], ref_tip - record["tip"][k], atol=1e-9)
        assert err[k, 2] == pytest.approx(math.hypot(*err[k, :2]), abs=1e-12)
    assert np.abs(err[-1, 2]) > 1e-4  # the loop lags the ramp: the tip error is real, not zero
    path = data[f"{P}/world/tip/reference"]["static"]["LineStrips3D:strips"][0]
    assert len(path) == 1 and len(path[0]) == record.n_samples
    assert "/docs/design" in data and data["/docs/design"]["static"]["TextDocument:text"] == [["k_p = 5"]]


# -- layout -------------------------------------------------------------------------------------------
def _blueprint(path):
    (store,) = RrdReader(path).blueprints()
    views, queries = {}, {}
    for chunk in RrdReader(path).stream(store=store):
        batch = chunk.to_record_batch()
        cols = {f.name: batch.column(i).to_pylist()[-1] for i, f in enumerate(batch.schema)
                if f.name.startswith(("ViewBlueprint:", "ViewContents:"))}
        if "ViewBlueprint:class_identifier" in cols:
            views[chunk.entity_path] = (cols["ViewBlueprint:class_identifier"][0],
                                        (cols.get("ViewBlueprint:display_name") or [None])[0],
                                        cols["ViewBlueprint:space_origin"][0])
        if "ViewContents:query" in cols:
            queries[chunk.entity_path.removesuffix("/ViewContents")] = cols["ViewContents:query"]
    return store, views, queries


def test_blueprint_is_in_the_file(closed_run):
    _, path, _ = closed_run
    store, views, queries = _blueprint(path)
    assert store.application_id == "excavator_mj"
    kinds = {v[0] for v in views.values()}
    assert {"3D", "TimeSeries", "TextDocument"} <= kinds
    by_name = {v[1]: k for k, v in views.items()}
    assert views[by_name["ramp: 3D"]][2] == "/runs/ramp/world"
    assert queries[by_name["boom error [rad]"]] == ["/runs/ramp/joints/boom/error"]
    assert "tip error [m]" in by_name and "DOB estimates dhat [1]" in by_name


def test_several_runs_share_one_recording(sim, tmp_path):
    a = sim.run(0.3, command=lambda t: (0.5, 0.0, 0.0))
    b = sim.run(0.3, command=lambda t: (-0.5, 0.0, 0.0))
    path = tmp_path / "two.rrd"
    write_rrd(path, [("H-inf DOB", a), ("PID", b)], model=sim.model)
    (rec,) = RrdReader(path).recordings()
    data = read_recording(path)
    np.testing.assert_array_equal(scalars(data["/runs/H-inf_DOB/joints/boom/angle"])[:, 0], a["q"][:, 0])
    np.testing.assert_array_equal(scalars(data["/runs/PID/joints/boom/angle"])[:, 0], b["q"][:, 0])
    assert data["/runs/PID/joints/boom/angle"]["static"]["SeriesLines:names"][0] == ["PID actual [rad]"]
    _, views, queries = _blueprint(path)
    by_name = {v[1]: k for k, v in views.items()}
    assert queries[by_name["boom angle [rad]"]] == ["/runs/H-inf_DOB/joints/boom/angle", "/runs/PID/joints/boom/angle"]
    assert {"H-inf DOB: 3D", "PID: 3D"} <= set(by_name)
    with pytest.raises(UserError, match="twice"):
        write_rrd(tmp_path / "dup.rrd", [("PID", a), ("PID!", b)], model=sim.model)


# -- determinism and failures ------------------------------------------------------------------------------
def _stream(path, store=None):
    reader = RrdReader(path)
    return [(c.entity_path, c.id, c.to_record_batch()) for c in reader.stream(store=store)]


def _without_ids(batch):
    keep = [i for i, f in enumerate(batch.schema) if "RowId" not in f.name and f.name != "log_time"]
    return {batch.schema.field(i).name: batch.column(i).to_pylist() for i in keep}


def test_same_run_same_recording(sim, open_run, tmp_path):
    record, first, _ = open_run
    again = tmp_path / "again.rrd"
    write_rrd(again, [("open", record)], model=sim.model, info=sim.info, recording_id="test-open",
              scenario_text="open-loop test: valve steps, tip push", params_text="[plant]\nsupply_pressure = 1e7\n")
    s1, s2 = _stream(first), _stream(again)
    assert [(e, i) for e, i, _ in s1] == [(e, i) for e, i, _ in s2]  # same chunks, same chunk ids, same order
    assert all(b1.equals(b2) for (_, _, b1), (_, _, b2) in zip(s1, s2))  # row ids and data too
    (bp1,), (bp2,) = RrdReader(first).blueprints(), RrdReader(again).blueprints()
    layout = lambda path, bp: sorted((e, str(_without_ids(b))) for e, _, b in _stream(path, bp))  # noqa: E731
    assert layout(first, bp1) == layout(again, bp2)  # same views under the same ids
    other = tmp_path / "other.rrd"
    write_rrd(other, [("open", record)], model=sim.model)
    ids = {RrdReader(p).recordings()[0].recording_id for p in (first, other)}
    assert len(ids) == 2  # without a fixed id each write is a new recording
    assert _stream(other)[0][1] != s1[0][1]  # ... with its own chunk ids


def test_failed_run_leaves_a_readable_recording(sim, tmp_path):
    def breaks(t, tip, vel):
        if t >= 1.0:
            raise ValueError("load cell fault")
        return (0.0, -2000.0)

    with pytest.raises(SimulationDiverged) as info:
        sim.run(2.0, command=_command, f_ext=breaks)
    partial = info.value.record
    path = write_partial_rrd(tmp_path / "failed.rrd", info.value, label="faulty", model=sim.model)
    data = read_recording(path)
    angle = data["/runs/faulty/joints/boom/angle"]
    assert len(angle["t"]) == partial.n_samples > 1000
    assert angle["t"][-1] == ns(partial["t"][-1]) and partial["t"][-1] < 1.0
    np.testing.assert_array_equal(scalars(angle)[:, 0], partial["q"][:, 0])
    summary = data["/docs/summary"]["static"]["TextDocument:text"][0][0]
    assert "load cell fault" in summary
    assert list(tmp_path.iterdir()) == [path]  # renamed into place, no temporary left


def test_a_failed_write_keeps_the_old_file(sim, tmp_path):
    path = tmp_path / "keep.rrd"
    path.write_bytes(b"old")
    good = sim.run(0.1)
    bad = Record({k: v[:-1] if k == "p1" else v for k, v in good.items()}, good.meta)
    with pytest.raises(UserError, match=r"runs\.bad\.p1: expected an array of shape"):
        write_rrd(path, [("bad", bad)], model=sim.model)
    assert path.read_bytes() == b"old" and list(tmp_path.iterdir()) == [path]


def test_cli_arguments_and_headless_spawn(sim, tmp_path, monkeypatch, capsys):
    parser = argparse.ArgumentParser()
    add_rrd_arguments(parser)
    run = [("run", sim.run(0.1))]
    assert write_from_args(parser.parse_args([]), run, model=sim.model) is None
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    args = parser.parse_args(["--rrd", str(tmp_path / "cli.rrd"), "--spawn"])
    assert write_from_args(args, run, model=sim.model) == tmp_path / "cli.rrd"
    assert "no display" in capsys.readouterr().err
    assert write_rrd(None, run, model=sim.model, spawn=True) is None  # nothing to write, no viewer
    assert "/runs/run/joints/boom/angle" in read_recording(tmp_path / "cli.rrd")


# -- every geom type -------------------------------------------------------------------------------------
PRIMITIVES = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/></asset>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 0.1"/>
    <body name="link">
      <joint name="boom" axis="0 -1 0"/>
      <geom name="ball" type="sphere" size="0.2" pos="1 0 0"/>
      <geom name="can" type="cylinder" size="0.1 0.3"/>
      <geom name="egg" type="ellipsoid" size="0.1 0.2 0.3"/>
      <geom name="brick" type="box" size="0.1 0.2 0.3"/>
      <geom name="rod" type="capsule" fromto="0 0 0 1 0 0" size="0.05"/>
      <geom name="tetra" type="mesh" mesh="tet" pos="0 0 1"/>
      <body name="l2"><joint name="arm" axis="0 -1 0"/><geom size="0.1"/>
        <body name="l3"><joint name="bucket" axis="0 -1 0"/><geom size="0.1"/><site name="tip" pos="1 0 0"/></body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_every_primitive_geom_type_is_drawn(tmp_path):
    m = mujoco.MjModel.from_xml_string(PRIMITIVES)
    n = 5
    t = np.arange(n) * 0.02
    q = np.column_stack([np.linspace(0, 0.5, n), np.zeros(n), np.zeros(n)])
    z3, z2 = np.zeros((n, 3)), np.zeros((n, 2))
    rec = Record(dict(t=t, q=q, tip=z2, p1=z3, p2=z3, force=z3, spool=z3, command=z3, f_ext=z2))
    write_rrd(tmp_path / "prim.rrd", [("prim", rec)], model=m)
    data = read_recording(tmp_path / "prim.rrd")
    W = "/runs/prim/world"
    assert data[f"{W}/link/ball"]["static"]["Ellipsoids3D:half_sizes"][0] == [pytest.approx([0.2] * 3)]
    assert data[f"{W}/link/egg"]["static"]["Ellipsoids3D:half_sizes"][0] == [pytest.approx([0.1, 0.2, 0.3])]
    assert data[f"{W}/link/can"]["static"]["Cylinders3D:lengths"][0] == [pytest.approx(0.6)]
    assert data[f"{W}/link/brick"]["static"]["Boxes3D:half_sizes"][0] == [pytest.approx([0.1, 0.2, 0.3])]
    assert data[f"{W}/link/rod"]["static"]["Capsules3D:lengths"][0] == [pytest.approx(1.0)]
    assert len(data[f"{W}/link/tetra"]["static"]["Mesh3D:vertex_positions"][0]) == 4
    assert "Boxes3D:half_sizes" in data[f"{W}/ground"]["static"]  # the plane, as a thin slab
    assert f"{W}/l2/geom7" in data  # an unnamed geom is named by its index
    # the link pose follows q (rotation about -y by the boom angle)
    quat = np.array(data[f"{W}/link"]["cols"]["Transform3D:quaternion"].flatten().flatten()
                    .to_numpy(zero_copy_only=False), dtype=float).reshape(-1, 4)
    angle = Rotation.from_quat(quat).as_rotvec() @ np.array([0.0, -1.0, 0.0])
    np.testing.assert_allclose(angle, q[:, 0], atol=1e-6)


def test_an_edited_model_is_redrawn_in_the_same_process(tmp_path):
    """The static scene is reused between writes of one model, but never for a model whose geometry changed."""
    m = mujoco.MjModel.from_xml_string(PRIMITIVES)
    n = 3
    z3, z2 = np.zeros((n, 3)), np.zeros((n, 2))
    rec = Record(dict(t=np.arange(n) * 0.02, q=z3, tip=z2, p1=z3, p2=z3, force=z3, spool=z3, command=z3, f_ext=z2))
    brick = m.geom("brick").id
    sizes = []
    for half in (None, [0.4, 0.5, 0.6], None):
        if half is not None:
            m.geom_size[brick] = half
            m.geom_rgba[brick] = [0.0, 1.0, 0.0, 1.0]
        write_rrd(tmp_path / "edit.rrd", [("prim", rec)], model=m, recording_id="edit")
        s = read_recording(tmp_path / "edit.rrd")["/runs/prim/world/link/brick"]["static"]
        sizes.append((s["Boxes3D:half_sizes"][0][0], s["Boxes3D:colors"][0][0]))
    assert sizes[0][0] != pytest.approx(sizes[1][0])
    assert sizes[1] == sizes[2]
    assert sizes[1][0] == pytest.approx([0.4, 0.5, 0.6])
    assert sizes[1][1] == 0x00FF00FF  # packed RGBA


# -- down-sampled signals (signal_rate_hz, --rrd-rate) ------------------------------------------------------
def _synthetic(n=1001, dt=1e-3):
    """A record with known signals (no physics): ramps, a constant, a spike and a dip, a sine."""
    t = np.arange(n) * dt
    z3, z2 = np.zeros((n, 3)), np.zeros((n, 2))
    q = np.column_stack([t, np.zeros(n), np.sin(2 * np.pi * 7.0 * t)])
    p1 = np.zeros((n, 3))
    if n > 538:
        p1[537, 0], p1[538, 0] = 2.5e7, -3.0e5  # one-step spike and dip inside a bin: both must survive
    p2 = np.column_stack([np.cos(2 * np.pi * 3.0 * t), -t, np.full(n, 1e6)])
    force = np.column_stack([t, -t, np.zeros(n)])
    command = np.column_stack([np.where(t > 0.4237, 1.0, 0.0), np.zeros(n), np.zeros(n)])
    return Record(dict(t=t, q=q, tip=z2 + [5.0, -1.0], p1=p1, p2=p2, force=force, spool=z3, command=command,
                       f_ext=np.column_stack([1e3 * np.sin(2 * np.pi * 11.0 * t), np.zeros(n)])))


@pytest.fixture(scope="module")
def downsampled(tmp_path_factory):
    m = mujoco.MjModel.from_xml_string(PRIMITIVES)
    rec = _synthetic()
    path = tmp_path_factory.mktemp("rrd") / "down.rrd"
    write_rrd(path, [("syn", rec)], model=m, recording_id="down", signal_rate_hz=100)  # bins of 10 steps
    return rec, read_recording(path)


def test_downsampled_sample_counts(downsampled):
    rec, data = downsampled
    P = "/runs/syn"
    # 1001 steps in bins of 10: 100 whole bins and one of 1 step. A ramp keeps each bin's first and
    # last step (its min and max), plus the last step: 2 * 100 + 1 samples, at their own times.
    force = data[f"{P}/cylinders/boom/force"]
    rows = np.sort(np.concatenate([np.arange(0, 1000, 10), np.arange(9, 1000, 10), [1000]]))
    assert len(force["t"]) == 201
    np.testing.assert_array_equal(force["t"], ns(rec["t"][rows]))
    np.testing.assert_array_equal(scalars(force)[:, 0], rec["force"][rows, 0])
    # a constant keeps one sample per bin (its first step) and the last: 101
    assert len(data[f"{P}/cylinders/bucket/force"]["t"]) == 101
    # the series' names and colours are unchanged; the 3D entities keep their display rate
    assert data[f"{P}/cylinders/boom/force"]["static"]["SeriesLines:names"][0] == ["force [N]"]
    assert len(data[f"{P}/world/link"]["t"]) == 51  # 1 s at 50 Hz, both ends
    trace = data[f"{P}/world/tip/trace"]["cols"]["LineStrips3D:strips"].to_pylist()
    assert 1 + sum(len(row[0]) - 1 for row in trace[1:]) == rec.n_samples  # the tip trace is not down-sampled


def test_downsampled_signals_keep_every_bin_extreme(downsampled):
    rec, data = downsampled
    P = "/runs/syn"
    t_all = ns(rec["t"])
    signals = {f"{P}/joints/{j}/angle": rec["q"][:, [i]] for i, j in enumerate(JOINTS)}
    for i, j in enumerate(JOINTS):
        signals[f"{P}/cylinders/{j}/pressure"] = np.column_stack([rec["p1"][:, i], rec["p2"][:, i]])
        signals[f"{P}/cylinders/{j}/force"] = rec["force"][:, [i]]
    signals[f"{P}/disturbance/f_ext"] = rec["f_ext"]
    for entity, full in signals.items():
        e = data[entity]
        rows = np.searchsorted(t_all, e["t"])
        np.testing.assert_array_equal(t_all[rows], e["t"])  # every kept sample is a recorded step ...
        np.testing.assert_array_equal(scalars(e), full[rows])  # ... with its recorded values
        assert len(rows) < len(t_all) / 2
        for b in range(0, len(t_all), 10):  # every bin's min and max of every component is kept
            mine = full[rows[(rows >= b) & (rows < b + 10)]]
            np.testing.assert_array_equal(mine.min(axis=0), full[b:b + 10].min(axis=0), err_msg=entity)
            np.testing.assert_array_equal(mine.max(axis=0), full[b:b + 10].max(axis=0), err_msg=entity)
    p = scalars(data[f"{P}/cylinders/boom/pressure"])[:, 0]
    assert p.max() == 2.5e7 and p.min() == -3.0e5  # the one-step spike and dip are there
    spool = scalars(data[f"{P}/cylinders/boom/spool"])
    assert spool[:, 2].min() == 0.0 and spool[:, 2].max() == 1.0  # the saturation flag's step is kept


def test_downsampled_nan_gap_stays_a_gap(tmp_path):
    m = mujoco.MjModel.from_xml_string(PRIMITIVES)
    rec = _synthetic()
    rec["force"][503:506, 1] = np.nan  # a gap inside one bin of one component
    write_rrd(tmp_path / "gap.rrd", [("syn", rec)], model=m, signal_rate_hz=100)
    values = scalars(read_recording(tmp_path / "gap.rrd")["/runs/syn/cylinders/arm/force"])
    assert np.isnan(values[:, 0]).sum() == 1  # the bin's first non-finite step
    assert np.nanmin(values[:, 0]) == np.nanmin(rec["force"][:, 1])


def test_signal_rate_bad_values_and_rates(tmp_path):
    m = mujoco.MjModel.from_xml_string(PRIMITIVES)
    rec = _synthetic(n=20)
    for bad in (0, -1.0, math.nan, math.inf, True, "100"):
        with pytest.raises(UserError, match="^signal_rate_hz: must be a positive"):
            write_rrd(tmp_path / "bad.rrd", [("syn", rec)], model=m, signal_rate_hz=bad)
    with pytest.raises(UserError, match=r"^signal_rate_hz: 1001 Hz is above the rate of run 'syn' \(1000 Hz"):
        write_rrd(tmp_path / "bad.rrd", [("syn", rec)], model=m, signal_rate_hz=1001)
    assert not list(tmp_path.iterdir())  # checked before anything is written
    write_rrd(tmp_path / "ok.rrd", [("syn", rec)], model=m, signal_rate_hz=1000)  # the physics rate: every step
    assert len(read_recording(tmp_path / "ok.rrd")["/runs/syn/cylinders/boom/force"]["t"]) == 20


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--doublet", "boom", "--rrd", "x.rrd", "--rrd-rate", "0"], "argument --rrd-rate: must be a positive"),
    (["simulate", "--doublet", "boom", "--rrd", "x.rrd", "--rrd-rate=-5"], "argument --rrd-rate: must be a positive"),
    (["simulate", "--doublet", "boom", "--rrd", "x.rrd", "--rrd-rate", "nan"], "argument --rrd-rate: must be a positive"),
    (["simulate", "--doublet", "boom", "--rrd", "x.rrd", "--rrd-rate", "inf"], "argument --rrd-rate: must be a positive"),
    (["simulate", "--doublet", "boom", "--rrd", "x.rrd", "--rrd-rate", "fast"], "argument --rrd-rate: must be a number"),
    (["reproduce", "--rrd-rate", "-1"], "argument --rrd-rate: must be a positive"),
    (["simulate", "--doublet", "boom", "--rrd", "x.rrd", "--rrd-rate", "2001"], "--rrd-rate: 2001 Hz is above the physics rate (2000 Hz"),
    (["simulate", "--doublet", "boom", "--set", "plant.timestep=0.001", "--rrd", "x.rrd", "--rrd-rate", "1500"],
     "--rrd-rate: 1500 Hz is above the physics rate (1000 Hz"),
])
def test_bad_rrd_rate_exits_2_with_one_line(argv, message, tmp_path, monkeypatch, capsys):
    from excavator_mj.cli import main

    monkeypatch.chdir(tmp_path)
    try:
        rc = main(argv)
    except SystemExit as exc:  # the parser's own check
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and message in err, err
    assert "Traceback" not in err and not list(tmp_path.iterdir())  # nothing ran, nothing written


def test_check_rrd_rate_before_the_run():
    from excavator_mj.review.recording import check_rrd_rate

    check_rrd_rate(None, 0.5e-3)
    check_rrd_rate(2000.0, 0.5e-3)  # exactly the physics rate: every step
    with pytest.raises(UserError, match=r"^--rrd-rate: 2100 Hz is above the physics rate \(2000 Hz"):
        check_rrd_rate(2100.0, 0.5e-3)
    with pytest.raises(UserError, match=r"^--rrd-rate: must be a positive"):
        check_rrd_rate(-3.0, 0.5e-3)
    parser = argparse.ArgumentParser()
    add_rrd_arguments(parser, rate=True)
    assert parser.parse_args(["--rrd-rate", "250"]).rrd_rate == 250.0
    assert parser.parse_args([]).rrd_rate is None
