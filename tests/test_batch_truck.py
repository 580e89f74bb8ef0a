"""The truck-loading cycle on the batch engine (issue 20 items 4-5; ``plant.swing.SwingMembers``,
``batch_loop._swing_commands`` / ``_swing_records`` / ``_truck_dump``): a truck member of a batch
equals its single run (``run_task``'s Python loop with ``plant/swing.py``'s ``SwingDrive`` and
``task/truck_loading.TruckLoad``, the reference) bit for bit, record, swing fields, the dump's
volumes and metrics, with the swing's DOB design and another soil in the same batch and a line
case in the same call; the refusals of what the engine does not run."""

import numpy as np
import pytest

from excavator_mj.errors import UserError
from excavator_mj.paths import scenarios_dir
from excavator_mj.plant.batch import BatchSession, BatchSimulator
from excavator_mj.plant.params import load_params
from excavator_mj.studies.batch_runner import run_tasks
from excavator_mj.task.runner import PYTHON_LOOP_ENV, run_task
from excavator_mj.task.scenario import load_scenario

SCENARIO = scenarios_dir() / "truck_loading.toml"
TIMINGS = ("wall_time_s", "cpu_time_s", "real_time_factor_cpu")


@pytest.fixture(scope="module")
def runs():
    base = load_scenario(SCENARIO, {}, params="machine")
    dob = load_scenario(SCENARIO, {"controller.swing_design": "swing_machine_dob.toml", "soil.preset": "clay"},
                        params="machine")
    line = load_scenario(None, {"trajectory.duration": 0.5, "trajectory.hold": 0.0}, params="machine")
    cases = [(base, "p+ff+hinf-dob", "machine.toml"), (line, "p+ff", "machine.toml"), (dob, "p+ff", "machine.toml")]
    batch = run_tasks(cases, nthread=1)
    with pytest.MonkeyPatch.context() as mp:  # the reference: Simulator.run's Python loop, SwingDrive, TruckLoad
        mp.setenv(PYTHON_LOOP_ENV, "1")
        single = [run_task(scn, kind=kind, design=design) for scn, kind, design in cases]
    return batch, single


def _equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize("k", [0, 2], ids=["hinf-dob, swing_machine", "p+ff, clay, swing DOB"])
def test_a_truck_member_equals_its_single_run_bit_for_bit(runs, k):
    b, s = runs[0][k], runs[1][k]
    assert b.error is None and s.error is None
    assert set(b.record.keys()) == set(s.record.keys())
    for name in ("swing_angle", "swing_p", "swing_brake", "swing_ref", "tip_world", "truck_volumes"):
        assert name in s.record.keys()
    bad = [name for name in s.record.keys() if not _equal(b.record[name], s.record[name])]
    assert not bad
    for key, v in s.metrics.items():
        if key not in TIMINGS:
            assert b.metrics[key] == v or (v != v and b.metrics[key] != b.metrics[key]), key
    assert b.record.meta["swing"] == s.record.meta["swing"]
    # the cycle did its work: soil into the truck, the swing out and back, parked at the start, released to swing
    assert b.metrics["dumped_mass_kg"] > 300.0 and b.metrics["swing_angle_max_deg"] > 80.0
    assert b.record["swing_brake"][0] == 1.0 and 0.0 in b.record["swing_brake"]
    assert abs(b.metrics["soil_mass_balance_kg"]) <= 1e-9 * b.metrics["fill_mass_kg"]


def test_the_swing_dob_design_differs_from_the_plain_loop(runs):
    """The DOB member's swing estimate is live (its kernel path ran), the plain loop's is not."""
    plain, dob = runs[0][0].record.meta["swing"], runs[0][2].record.meta["swing"]
    assert plain["controller"] != dob["controller"]
    assert not _equal(runs[0][0].record["swing_command"], runs[0][2].record["swing_command"])


def test_a_line_case_beside_truck_cases_runs_in_its_own_batch(runs):
    b, s = runs[0][1], runs[1][1]
    assert "swing_angle" not in b.record.keys()
    for name in ("q", "tip", "p1", "command", "f_ext"):
        assert _equal(b.record[name], s.record[name]), name


def test_swing_and_planar_plants_do_not_share_a_batch():
    with pytest.raises(UserError, match="^plant.model: plants with the swing"):
        BatchSimulator([load_params("machine", {"plant.model": "machine_swing"}), load_params("machine")])


def test_what_the_engine_does_not_run_on_a_swing_is_refused():
    swing = BatchSimulator([load_params("machine", {"plant.model": "machine_swing"})])
    with pytest.raises(UserError, match="^swings: the batch engine steps our swing controller"):
        swing.run(0.01, swings=[lambda t: 0.5])
    with pytest.raises(UserError, match="^plant.model: a session"):
        BatchSession(swing, 0.001, 0.01)
    with pytest.raises(UserError, match="^swings: this batch's plants have no swing joint"):
        BatchSimulator([load_params("machine")]).run(0.01, swings=[object()])


def test_the_swing_controllers_own_step_gives_the_kernels_commands(runs):
    """``SwingController.step`` (the protocol a caller may step by hand) at the recorded samples
    gives the commands the loop's kernel gave, on the plain loop and with the swing DOB."""
    from excavator_mj.plant.sim import Simulator
    from excavator_mj.task.kinds import TASK_KINDS

    for k in (0, 2):
        r = runs[0][k]
        scn = r.record.meta["scenario"]
        sim = Simulator(load_params("machine", {"plant.model": "machine_swing"}))
        ctl = TASK_KINDS["truck_loading"].swing(scn, r.reference, sim)
        ratio = int(round(ctl.period / sim.dt))
        ctl.reset(0.0, 0.0)
        rec = r.record
        for i in range(0, rec.n_samples, ratio):  # every sample in order (the DOB's state runs on)
            u = ctl.step(rec["t"][i], rec["swing_angle"][i], rec["swing_rate"][i], *rec["swing_p"][i])
            assert u == rec["swing_command"][i], (k, i)
