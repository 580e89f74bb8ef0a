"""Digging in ``BatchSession`` (``batch_loop.run_segment`` with dig members, the loop behind the
Gymnasium envs): a session's dig episode equals the batch dig run and ``run_task`` of the same
scenario bit for bit, through our DOB in the residual mode with a zero residual and through
our controller's recorded valve commands sent period by period; a dig member restarted while
another digs on runs its episode again (a fresh terrain, the bucket emptied in its own model).
The paper plant on a 2 s piece of scenarios/dig.toml."""

from pathlib import Path

import numpy as np
import pytest

from excavator_mj.errors import UserError
from excavator_mj.plant.batch import BatchSession, BatchSimulator
from excavator_mj.synthesis.controllers import make_controller
from excavator_mj.synthesis.design import load_design
from excavator_mj.task.kinds import add_dig_fields, build_dig_load
from excavator_mj.task.runner import build_reference, run_task
from excavator_mj.task.scenario import load_scenario, scenario_params

ROOT = Path(__file__).resolve().parents[1]
#: a 2 s dig segment near the surface (tests/test_batch_dig.py's)
SHORT = {"trajectory.durations": [0.2, 0.4, 0.8, 0.3, 0.3], "trajectory.hold": 0.0,
         "trajectory.waypoints": [[7.35, -1.85], [7.3, -1.95], [7.15, -2.15], [6.75, -2.15], [6.6, -2.05],
                                  [6.55, -1.9]],
         "trajectory.bucket_angles_deg": [-95.0, -100.0, -100.0, -100.0, -115.0, -115.0]}
FIELDS = ("q", "qd", "tip", "p1", "p2", "force", "command", "f_ext", "f_soil", "depth", "fill")
KIND = "p+ff+hinf-dob"


@pytest.fixture(scope="module")
def setup():
    scn = load_scenario(ROOT / "scenarios" / "dig.toml", SHORT)
    des = load_design("tuned.toml")
    batch = BatchSimulator([scenario_params(scn)] * 2, nthread=1)
    ref = build_reference(scn, batch.sims[0], des.period)
    one = run_task(scn, kind=KIND, design="tuned.toml")
    return scn, des, batch, ref, one


def _ctls(des, ref, n=2):
    return [make_controller(KIND, des, reference=ref, period=des.period) for _ in range(n)]


def _record(ses, k, load):
    rec = ses.record(k, copy=True)
    add_dig_fields(rec, load)
    return rec


def _same(a, b, fields=FIELDS):
    for f in fields:
        x, y = np.asarray(a[f]), np.asarray(b[f])
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), f


def test_a_session_dig_with_zero_residual_is_the_batch_dig_and_run_task_bit_for_bit(setup):
    scn, des, batch, ref, one = setup
    sim = batch.sims[0]
    loads = [build_dig_load(scn, ref, sim) for _ in range(2)]
    ours = batch.run(ref.duration, q0=[ref.theta[0]] * 2, controllers=_ctls(des, ref), loads=loads)
    mine = [build_dig_load(scn, ref, sim) for _ in range(2)]
    ses = BatchSession(batch, 0.02, ref.duration, q0=[ref.theta[0]] * 2, loads=mine, controllers=_ctls(des, ref))
    ses.start()
    while ses.running.any():
        ses.advance(np.zeros((2, 3)))
    for k in range(2):
        rec = _record(ses, k, mine[k])
        add_dig_fields(ours[k].record, loads[k])
        _same(ours[k].record, rec)
        _same(one.record, rec)
        assert ses.error(k) is None and rec.n_samples == one.record.n_samples
        assert mine[k].dig.fill_volume == loads[k].dig.fill_volume > 0.05
        assert np.array_equal(mine[k].dig.terrain.h, loads[k].dig.terrain.h)
        assert mine[k].metrics() == loads[k].metrics()
    # the soil is conserved: what left the terrain is in the bucket
    d = mine[0].dig
    assert abs(d.terrain.moved_volume() - d.fill_volume) <= 1e-9 * d.cut_volume
    # the session's members dug in their own models: the plant's stays the empty bucket
    assert not ses.models[0] is sim.model and sim.model.body_mass[sim.info.bucket_body] < \
        ses.models[0].body_mass[sim.info.bucket_body]


def test_our_controllers_commands_sent_period_by_period_dig_as_run_task_and_a_restart_digs_again(setup):
    scn, des, batch, ref, one = setup
    sim = batch.sims[0]
    u = one.record["command"]  # our DOB's valve commands, one per 1 ms control period (2 steps)
    loads = [build_dig_load(scn, ref, sim) for _ in range(2)]
    ses = BatchSession(batch, des.period, ref.duration, q0=[ref.theta[0]] * 2, loads=loads)
    ses.start()
    i, half = 0, len(u) // 4
    while ses.running[0]:
        if i == half:  # member 1 starts over with a fresh load; member 0 digs on
            loads.append(build_dig_load(scn, ref, sim))
            ses.restart([1], loads=[loads[2]])
        j = ses.local[1]
        ses.advance(np.stack([u[min(ses.local[0], len(u) - 1)], u[min(j, len(u) - 1)]]))
        i += 1
    while ses.running[1]:
        ses.advance(np.stack([np.zeros(3), u[min(ses.local[1], len(u) - 1)]]))
    for k, load in ((0, loads[0]), (1, loads[2])):
        rec = _record(ses, k, load)
        _same(one.record, rec, ("q", "qd", "tip", "p1", "p2", "force", "command", "f_ext", "f_soil", "fill"))
        assert load.dig.fill_volume == one.dig.fill_volume
    with pytest.raises(UserError, match="its own DigLoad"):
        ses.restart([0, 1], loads=[loads[0], loads[0]])


def test_a_vectorised_user_pff_digs_through_run_tasks_as_our_pff(setup):
    """run_tasks with a vectorised controller on dig cases (the session digs): a user's P + FF
    (tests/test_batch_session.py's VecPFF) in loam and clay equals our p+ff's batch dig run to
    1e-9, soil force, depth and fill included, and gets the dig metrics."""
    from test_batch_session import VecPFF

    from excavator_mj.studies.batch_runner import run_tasks

    scn = setup[0]
    scns = [load_scenario(ROOT / "scenarios" / "dig.toml", {**SHORT, "soil.preset": s}) for s in ("loam", "clay")]
    ours = run_tasks([(s, "p+ff", "paper.toml") for s in scns], nthread=1)
    mine = run_tasks(scns, controller=VecPFF, nthread=1)
    for a, b in zip(ours, mine):
        assert b.error is None and b.dig is not None
        for f in FIELDS:  # to 1e-9 of each field's scale (measured: 4e-12 at most; the FF's float order differs)
            x, y = np.asarray(b.record[f], float), np.asarray(a.record[f], float)
            assert x.shape == y.shape and np.nanmax(np.abs(x - y)) <= 1e-9 * max(np.nanmax(np.abs(y)), 1e-12), f
        assert b.metrics["fill_volume_m3"] == pytest.approx(a.metrics["fill_volume_m3"], rel=1e-9)
        assert b.metrics["drag_tip_error_max_m"] == pytest.approx(a.metrics["drag_tip_error_max_m"], rel=1e-9)
    assert scn["trajectory"]["kind"] == "dig"
