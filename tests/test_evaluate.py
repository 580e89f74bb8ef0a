"""The benchmark suite and ``excavator-mj evaluate`` (issue 19 items 2 and 5; docs/benchmark.md).

Fast by design (the whole suite is at its time budget): one tiny task (tests/data/tiny_suite.toml:
0.6 m of the paper line in 1 s, two test draws, two baselines), one evaluation per test.
Checked: ``evaluate`` gives the values ``run_task`` gives for the same scenarios (1e-9); a user's
P + FF (examples/pid_controller.py:make_pff) scores as our p+ff; the PID example runs through
``evaluate``; a controller that returns NaN fails its runs (step and time said) while the rest go
on; bad input exits 2 with one line; every suite task's train and test splits are disjoint, the
test split is reproducible from its seed; the design files record what they were tuned on; the
circular arc is the arc it says.
"""

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from excavator_mj.cli import main
from excavator_mj.studies import benchmark as bm
from excavator_mj.task.metrics import supply_energy
from excavator_mj.task.runner import run_task

ROOT = Path(__file__).resolve().parents[1]
TINY = str(ROOT / "tests" / "data" / "tiny_suite.toml")
EXAMPLE = str(ROOT / "examples" / "pid_controller.py")


def _evaluate(tmp, *args):
    status = main(["evaluate", *args, "--suite", TINY, "--out", str(tmp)])
    assert status == 0
    return pq.read_table(tmp / "runs.parquet").to_pylist()


def test_evaluate_writes_the_set_and_reproduces_run_task(tmp_path):
    out = tmp_path
    rows = _evaluate(out, "p+ff+dob")
    assert {p.name for p in out.iterdir()} >= {"runs.parquet", "summary.md", "cdf.png"}
    task = bm.load_task(TINY)
    cases = dict(bm.split_cases(task, "test"))
    # the candidate (classical DOB with the task's design, tuned.toml) and the two baselines, 2 scenarios each
    assert [(r["controller"], r["scenario"]) for r in rows] == [
        (c, s) for c in ("p+ff+dob (tuned.toml)", "P + FF: p+ff (paper.toml)", "H-inf DOB (tuned): p+ff+hinf-dob (tuned.toml)")
        for s in ("test-000", "test-001")]
    assert {r["split"] for r in rows} == {"test"} and not any(r["failed"] for r in rows)
    for r in rows:
        run = run_task(bm.scenario_of(task, cases[r["scenario"]]), kind=r["kind"], design=r["design"])
        for k in ("tip_error_max_m", "tip_error_rms_m", "tip_error_final_m", "valve_saturation_fraction",
                  "max_pressure_pa", "min_pressure_pa"):
            assert r[k] == pytest.approx(run.metrics[k], rel=1e-9, abs=1e-9), (r["controller"], k)
        assert r["supply_energy_j"] == pytest.approx(supply_energy(run.record)[0], rel=1e-9)
        assert r["supply_energy_j"] > 0
    text = (out / "summary.md").read_text()
    assert "| P + FF: p+ff (paper.toml) | baseline | 2 | 0 |" in text
    pff = [100 * r["tip_error_max_m"] for r in rows if r["kind"] == "p+ff"]
    assert f"{np.percentile(pff, 50):.2f} / {np.percentile(pff, 95):.2f} / {max(pff):.2f}" in text


def test_a_users_pff_through_evaluate_scores_as_our_pff(tmp_path):
    rows = _evaluate(tmp_path, f"{EXAMPLE}:make_pff")
    mine = [r for r in rows if r["role"] == "candidate"]
    theirs = [r for r in rows if r["kind"] == "p+ff"]
    assert [r["controller"] for r in mine] == [f"user ({EXAMPLE}:make_pff)"] * 2 and len(theirs) == 2
    for a, b in zip(mine, theirs):
        assert a["scenario"] == b["scenario"]
        for k in ("tip_error_max_m", "tip_error_rms_m", "supply_energy_j", "valve_saturation_fraction"):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), k


def test_a_vectorised_user_pff_through_evaluate_scores_as_our_pff(tmp_path):
    """A vectorised controller (``vectorized = True``: one step per control period for a shard of
    plants, tests/test_batch_session.py's VecPFF) runs on the batch engine and scores as ours."""
    spec = f"{ROOT / 'tests' / 'test_batch_session.py'}:VecPFF"
    rows = _evaluate(tmp_path, spec)
    mine = [r for r in rows if r["role"] == "candidate"]
    theirs = [r for r in rows if r["kind"] == "p+ff"]
    assert [r["controller"] for r in mine] == [f"user ({spec})"] * 2
    assert [r["scenario"] for r in mine] == [r["scenario"] for r in theirs] == ["test-000", "test-001"]
    for a, b in zip(mine, theirs):
        for k in ("tip_error_max_m", "tip_error_rms_m", "supply_energy_j"):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), k


def test_the_pid_example_runs_through_evaluate_against_the_baselines(tmp_path):
    rows = _evaluate(tmp_path, f"{EXAMPLE}:make", "--split", "train")
    mine = [r for r in rows if r["role"] == "candidate"]
    assert len(mine) == 1 and mine[0]["scenario"] == "nominal" and not mine[0]["failed"]
    pff = next(r for r in rows if r["kind"] == "p+ff")
    # its integral term does something: not P + FF's number (and not a broken run)
    assert 0 < mine[0]["tip_error_max_m"] < 0.5 and mine[0]["tip_error_max_m"] != pytest.approx(pff["tip_error_max_m"])


def test_a_controller_that_returns_nan_fails_its_runs_and_the_rest_go_on(tmp_path, capsys):
    f = tmp_path / "bad.py"
    f.write_text("import math\nclass C:\n    period = 1e-3\n    def reset(self, *a): pass\n"
                 "    def step(self, t, *a):\n        return (0.0, math.nan if t >= 0.2 else 0.0, 0.0)\n"
                 "def make(reference):\n    return C()\n")
    rows = _evaluate(tmp_path / "out", f"{f}:make", "--split", "train")
    mine = [r for r in rows if r["role"] == "candidate"]
    assert len(mine) == 1 and mine[0]["failed"] and "step 201 (t = 0.2000 s)" in mine[0]["error"]
    assert all(not r["failed"] and r["tip_error_max_m"] < 0.2 for r in rows if r["role"] == "baseline")
    assert "1 failed" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["nosuchmodule_xyz:make"], "module nosuchmodule_xyz does not import (ModuleNotFoundError"),
    (["excavator_mj:no_such_factory"], "module excavator_mj has no no_such_factory"),
    (["p+ff+nonsense"], "not one of our kinds"),
    (["{ex}:PIDFeedForward", "--design", "tuned.toml"], "--design: only for one of our kinds"),
    (["{nostep}:make"], "has no step() method"),
    (["{badreset}:make", "--split", "train"], "reset raised KeyError: 'q0'"),
    (["p+ff", "--suite", "no_such_task"], "unknown suite task 'no_such_task'"),
    (["p+ff", "--split", "validation"], "--split: unknown split 'validation'"),
    (["p+ff", "--threads", "-2"], "--threads: must be >= 0"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, needle):
    nostep = tmp_path / "nostep.py"
    nostep.write_text("class C:\n    period = 1e-3\n    def reset(self, *a): pass\ndef make(reference):\n    return C()\n")
    badreset = tmp_path / "badreset.py"  # its reset raises (before the run's loop: no run to fail)
    badreset.write_text("class C:\n    period = 1e-3\n    def reset(self, *a): raise KeyError('q0')\n"
                        "    def step(self, *a): return (0.0, 0.0, 0.0)\ndef make(reference):\n    return C()\n")
    vec = ROOT / "tests" / "test_batch_session.py"
    argv = [a.format(ex=EXAMPLE, nostep=nostep, badreset=badreset, vec=vec) for a in argv]
    if "--suite" not in argv:
        argv += ["--suite", TINY]
    status = main(["evaluate", *argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "out").exists()


# --- the suite: splits and records ---------------------------------------------------------------

TASKS = bm.suite_names()


def test_the_suite_has_its_tasks():
    assert set(TASKS) >= {"paper_line", "level_line", "arc", "machine_pumps", "dig"}
    assert bm.load_task("dig").engine == "batch" and bm.load_task("machine_pumps").params == "machine"
    assert bm.load_task("arc").base["trajectory.sagitta"] != 0


@pytest.mark.parametrize("name", TASKS)
def test_train_and_test_are_disjoint_and_test_is_reproducible(name):
    task = bm.load_task(name)
    train, test = bm.split_cases(task, "train"), bm.split_cases(task, "test")
    assert train and len(test) == task.test_n > 0
    # no shared scenario: compared resolved (an override dict's keys differ between the splits, a
    # test draw that lands on a train case's values would not)
    resolved_train = [bm.scenario_of(task, case) for _, case in train]  # (each case a valid scenario)
    resolved_test = [bm.scenario_of(task, case) for _, case in test]
    assert not any(a == b for a in resolved_train for b in resolved_test)
    assert not {n for n, _ in train} & {n for n, _ in test}
    assert bm.split_cases(task, "test") == test  # reproducible from the file's seed
    assert bm.draw(task, seed=task.test_seed + 1) != test
    for _, case in test:  # inside the stated ranges
        for k, (lo, hi) in task.ranges.items():
            assert lo <= case[k] <= hi


def test_test_seeds_differ_from_every_other_seed():
    from excavator_mj.studies.machine_splits import HELD_OUT_SEED
    from excavator_mj.studies.studies import ROBUSTNESS_SEED

    tasks = [bm.load_task(n) for n in TASKS]
    seeds = [t.test_seed for t in tasks]
    assert len(set(seeds)) == len(seeds)
    others = {ROBUSTNESS_SEED, HELD_OUT_SEED} | {t.train_seed for t in tasks if t.train_seed is not None}
    others |= {int(c.get("disturbance.seed", 0)) for t in tasks for _, c in t.train}
    assert not set(seeds) & others


def test_the_machine_task_trains_on_the_machine_designs_training_cases():
    from excavator_mj.studies.machine_splits import TRAINING

    task = bm.load_task("machine_pumps")
    listed = {n: (c["trajectory.duration"], c["disturbance.bias"], c["disturbance.amplitude"],
                  c["disturbance.frequency"], c["plant.payload_kg"]) for n, c in task.train}
    assert listed == TRAINING


def test_the_design_files_record_what_they_were_tuned_on():
    from excavator_mj.synthesis.design import load_design

    tuned = load_design("tuned.toml").tuned_on
    assert "paper_line:nominal" in tuned  # tuned on the paper task itself: its numbers there are in-sample
    for name in ("paper.toml", "identified_paper.toml", "tuned.toml", "paper_circuit.toml"):
        d = load_design(name)
        assert "tuned_on" in (ROOT / "control" / name).read_text()
        for entry in d.tuned_on:  # a "TASK:CASE" names a train case of that suite task
            task, sep, case = entry.partition(":")
            if sep and task in TASKS:
                assert case in {n for n, _ in bm.load_task(task).train}, entry
    # control/machine.toml lists its training cases in its comment (machine_splits.TRAINING)
    from excavator_mj.studies.machine_splits import TRAINING

    text = (ROOT / "control" / "machine.toml").read_text()
    assert all(name in text for name in TRAINING)


# --- the circular arc ---------------------------------------------------------------------------

def test_the_arc_passes_its_points_with_consistent_rates():
    from excavator_mj.plant.params import default_params
    from excavator_mj.plant.model import load_model
    from excavator_mj.task.kinematics import Kinematics
    from excavator_mj.task.trajectory import circular_arc, straight_line

    params = default_params()
    kin = Kinematics.from_params(params, load_model(params)[1].joint_range)
    start, end, sag = np.array([8.0, -1.0]), np.array([5.0, -1.0]), -0.8
    ref = circular_arc(kin, start, end, sag, 2.0, math.radians(-90), period=1e-3, hold=0.1)
    assert np.allclose(ref.tip[0], start, atol=1e-12) and np.allclose(ref.tip[-1], end, atol=1e-12)
    mid = ref.tip[int(round(1.0 / 1e-3))]  # the quintic's midpoint in time is the arc's midpoint
    assert np.allclose(mid, [6.5, -1.0 + 0.8], atol=1e-9)  # -0.8 to the right of start -> end (x falling): up
    radius = (1.5**2 + 0.8**2) / 1.6
    centre = np.array([6.5, -1.0 + 0.8 - radius])
    assert np.allclose(np.linalg.norm(ref.tip - centre, axis=1), radius, atol=1e-9)
    x, z, _ = kin.fk(ref.theta)  # the joint path is the tip path
    assert np.allclose(np.stack([x, z], axis=1), ref.tip, atol=1e-9)
    for rate, of in ((ref.theta_d, ref.theta), (ref.theta_dd, ref.theta_d)):  # rates are the derivatives
        assert np.allclose(np.gradient(of, 1e-3, axis=0)[1:-1], rate[1:-1], atol=2e-3 * np.abs(rate).max())
    line = straight_line(kin, start, end, 2.0, math.radians(-90))
    assert np.array_equal(circular_arc(kin, start, end, 0.0, 2.0, math.radians(-90)).theta, line.theta)
