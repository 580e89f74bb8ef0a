"""The sweep (excavator_mj.studies.sweep, `excavator-mj sweep`): expansion of grids and seeded
draws, bad specs refused before anything runs, resume after an interruption, chunking and a
Dask LocalCluster leave the table unchanged."""

import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from excavator_mj.cli import main
from excavator_mj.studies.sweep import draws, expand, parse_spec

FAST = '''
[set]
"trajectory.duration" = 1.0
"trajectory.hold" = 0.1
'''


def _spec(tmp_path, body, name="spec.toml"):
    p = tmp_path / name
    p.write_text(body, encoding="utf-8")
    return p


def test_grid_and_draws_expand_as_specified(tmp_path):
    p = _spec(tmp_path, '''
seed = 3
controllers = [{ kind = "p+ff" }, { kind = "p+ff+hinf-dob", design = "tuned.toml" }]
[grid]
"disturbance.frequency" = [0.1, 0.5]
"disturbance.amplitude" = [0.0, 3000.0, 6000.0]
[random]
n = 4
"plant.payload_kg" = { uniform = [0.0, 800.0] }
"plant.bulk_modulus" = { lognormal = [21.0, 0.1] }
"disturbance.seed" = { choice = [1, 2] }
''')
    spec = parse_spec(p)
    runs = expand(spec)
    assert len(runs) == 2 * 3 * 4 * 2 == spec.count()
    assert [r.index for r in runs] == list(range(len(runs)))
    d = draws(spec)
    assert len(d) == 4
    assert all(0.0 <= x["plant.payload_kg"] <= 800.0 for x in d)
    assert all(x["disturbance.seed"] in (1, 2) for x in d)
    assert {(r.values["disturbance.frequency"], r.values["disturbance.amplitude"]) for r in runs} == \
        {(f, a) for f in (0.1, 0.5) for a in (0.0, 3000.0, 6000.0)}
    assert draws(parse_spec(p)) == d  # seeded
    other = parse_spec(p, {"seed": 4})
    assert draws(other) != d
    # adding a key leaves the other keys' draws as they were
    more = parse_spec(p, {"random.plant.supply_pressure": {"uniform": [8e6, 12e6]}})
    assert [x["plant.payload_kg"] for x in draws(more)] == [x["plant.payload_kg"] for x in d]


@pytest.mark.parametrize("body, field", [
    ("bogus = 1", "bogus"),
    ('[random]\nn = 3\n"plant.payload_kg" = { gaussian = [0, 1] }', "unknown distribution"),
    ('[grid]\n"disturbance.frequency" = []', "grid.disturbance.frequency"),
    ('[random]\nn = 0\n"plant.payload_kg" = { uniform = [0, 1] }', "random.n"),
    ('[random]\nn = 2\n"plant.bulk_modulus" = { uniform = [-2e9, -1e9] }', "bulk_modulus"),
    ('[grid]\n"plant.no_such_key" = [1.0]', "no_such_key"),
    ('controllers = [{ kind = "pid" }]', "controllers[0].kind"),
    ('params = "no_such_preset"', "no_such_preset"),
])
def test_bad_specs_exit_2_with_one_line_and_write_nothing(tmp_path, body, field):
    p = _spec(tmp_path, body)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "excavator_mj", "sweep", str(p), "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path, env={**os.environ, "MPLBACKEND": "Agg"})
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr and field in lines[0], r.stderr
    assert not out.exists()


def test_params_puts_every_run_on_that_plant(tmp_path):
    from excavator_mj.task.scenario import scenario_params
    from excavator_mj.studies.sweep import scenario_of

    body = 'params = "paper_circuit"\n[grid]\n"supply.max_flow" = [0.005, 0.006]\n' + FAST
    spec = parse_spec(_spec(tmp_path, body))
    runs = expand(spec)
    plants = [scenario_params(scenario_of(spec, r)) for r in runs]
    assert [p.supply.mode for p in plants] == ["load_sensing"] * len(runs)  # the machine preset's pumps
    assert sorted({p.supply.max_flow for p in plants}) == [0.005, 0.006]  # the grid still wins
    paper = parse_spec(_spec(tmp_path, body.replace('params = "paper_circuit"\n', ""), "paper.toml"))
    assert paper.digest() != spec.digest()  # another plant is another sweep (resume compares it)
    assert scenario_params(scenario_of(paper, expand(paper)[0])).supply.mode == "ideal"


SMALL = '''
seed = 5
chunk = 2
controllers = [{ kind = "p+ff" }, { kind = "p+ff+hinf-dob", design = "tuned.toml" }]
[grid]
"disturbance.frequency" = [0.2, 1.5]
[random]
n = 2
"plant.payload_kg" = { uniform = [0.0, 600.0] }
''' + FAST


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    p = _spec(tmp, SMALL)
    out = tmp / "out"
    assert main(["sweep", str(p), "--out", str(out), "--worst", "1", "--threads", "1"]) == 0
    return p, out, pq.read_table(out / "runs.parquet")


def test_table_has_a_row_per_run_and_its_columns(small):
    _, out, table = small
    assert table.num_rows == 8
    cols = set(table.column_names)
    assert {"run", "disturbance.frequency", "plant.payload_kg", "controller", "design", "seed", "status",
            "tip_error_max_m"} <= cols
    assert table.column("run").to_pylist() == list(range(8))
    assert set(table.column("status").to_pylist()) == {"ok"}
    for name in ("summary.md", "cdf_tip_error.png", "box_tip_error.png", "worst.rrd", "heatmap_p+ff_paper.toml.png"):
        assert (out / name).is_file(), name


def test_resume_recomputes_nothing_and_gives_the_same_table(small):
    p, out, table = small
    chunks = sorted((out / ".chunks").glob("chunk_*.parquet"))
    assert len(chunks) == 4
    stamps = {c: c.stat().st_mtime_ns for c in chunks}
    chunks[2].unlink()  # as if the run had been killed during chunk 2
    (out / "runs.parquet").unlink()
    assert main(["sweep", str(p), "--out", str(out), "--worst", "0"]) == 0
    for c in chunks:
        if c != chunks[2]:
            assert c.stat().st_mtime_ns == stamps[c], c  # not recomputed
    assert pq.read_table(out / "runs.parquet").equals(table)


def test_another_chunking_gives_the_same_table(small, tmp_path):
    p, _, table = small
    out = tmp_path / "o"
    assert main(["sweep", str(p), "--out", str(out), "--set", "chunk=8", "--worst", "0", "--no-figures"]) == 0
    assert pq.read_table(out / "runs.parquet").equals(table)


def test_a_different_spec_in_the_same_folder_needs_force(small, capsys):
    p, out, _ = small
    assert main(["sweep", str(p), "--out", str(out), "--set", "seed=6", "--worst", "0"]) == 2
    assert "--force" in capsys.readouterr().err


def test_localcluster_equals_the_local_run(small, tmp_path):
    distributed = pytest.importorskip("distributed")  # installed with the test extra
    p, _, table = small
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        assert main(["sweep", str(p), "--out", str(out), "--scheduler", cluster.scheduler_address,
                     "--worst", "0", "--no-figures"]) == 0
    got = pq.read_table(out / "runs.parquet")
    assert got.equals(table)
    assert np.all(np.isfinite(got.column("tip_error_max_m").to_numpy()))


def test_sweep_axes_carry_units():
    from excavator_mj.review.sweep_figures import axis_label

    assert axis_label("plant.payload_kg") == "plant.payload_kg [kg]"
    assert axis_label("disturbance.frequency") == "disturbance.frequency [Hz]"
    assert axis_label("boom.spool_time_constant") == "boom.spool_time_constant [s]"
    assert axis_label("trajectory.bucket_angle_deg") == "trajectory.bucket_angle_deg [deg]"


def test_the_soil_study_as_a_sweep_carries_the_dig_metrics_of_its_runs(tmp_path):
    """Issue 20 item 5: examples/sweep_soil_study.toml (the soil study's draws as a sweep), cut to
    one draw and one controller: its row carries the dig metrics, equal to ``run_tasks``' for the
    same scenario, and the soil-metal friction follows the drawn friction angle (delta = 0.6 phi)."""
    from pathlib import Path

    from excavator_mj.plant.soil import soil_from_config
    from excavator_mj.studies.batch_runner import run_tasks
    from excavator_mj.studies.sweep import DIG_METRICS, METRICS, columns, scenario_of

    text = (Path(__file__).resolve().parents[1] / "examples" / "sweep_soil_study.toml").read_text(encoding="utf-8")
    p = _spec(tmp_path, text.replace("n = 200", "n = 1"))
    spec = parse_spec(p, {"controllers": [{"kind": "p+ff+hinf-dob", "design": "machine.toml"}]})
    assert spec.dig and set(DIG_METRICS) <= set(columns(spec)) and spec.count() == 1
    run = expand(spec)[0]
    scn = scenario_of(spec, run)
    soil, _ = soil_from_config(scn["soil"])
    assert soil.tool_friction_angle == pytest.approx(0.6 * soil.friction_angle, rel=1e-12)
    assert soil.adhesion == pytest.approx(run.values["soil.adhesion_ratio"] * soil.cohesion, rel=1e-12)
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--set", 'controllers=[{kind="p+ff+hinf-dob", design="machine.toml"}]',
                 "--worst", "0", "--no-figures"]) == 0
    row = pq.read_table(out / "runs.parquet").to_pylist()[0]
    summary = (out / "summary.md").read_text(encoding="utf-8")
    assert "## The dig cycle" in summary and f"{100 * row['drag_tip_error_max_m']:.2f} / " in summary
    direct = run_tasks([(scn, "p+ff+hinf-dob", "machine.toml")], keep_records=False)[0].metrics
    for m in METRICS + DIG_METRICS:
        assert row[m] == pytest.approx(direct[m], rel=1e-12, abs=1e-12), m
    line = parse_spec(_spec(tmp_path, SMALL, "line.toml"))
    assert not line.dig and not set(DIG_METRICS) & set(columns(line))


def test_a_sweep_cannot_vary_the_task_kind(tmp_path, capsys):
    p = _spec(tmp_path, '[grid]\n"trajectory.kind" = ["line", "dig"]\n' + FAST)
    assert main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trajectory.kind" in err[0] and not (tmp_path / "o").exists()


def test_the_truck_study_as_a_sweep_carries_the_truck_metrics(tmp_path):
    """examples/sweep_truck_study.toml cut to one draw and one controller: its row carries the dig
    and the truck metrics, equal to ``run_task``'s for the same scenario (the sweep's on the batch
    engine with its swing, ``run_task``'s on the Python loop)."""
    from pathlib import Path

    from excavator_mj.studies.sweep import DIG_METRICS, TRUCK_METRICS, columns, scenario_of
    from excavator_mj.task.runner import run_task

    text = (Path(__file__).resolve().parents[1] / "examples" / "sweep_truck_study.toml").read_text(encoding="utf-8")
    p = _spec(tmp_path, text.replace("n = 20", "n = 1"), "truck.toml")
    spec = parse_spec(p, {"controllers": [{"kind": "p+ff+hinf-dob", "design": "machine.toml"}]})
    assert spec.dig and spec.truck and set(DIG_METRICS + TRUCK_METRICS) <= set(columns(spec))
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--set", 'controllers=[{kind="p+ff+hinf-dob", design="machine.toml"}]',
                 "--worst", "0", "--no-figures"]) == 0
    row = pq.read_table(out / "runs.parquet").to_pylist()[0]
    direct = run_task(scenario_of(spec, expand(spec)[0]), kind="p+ff+hinf-dob", design="machine.toml").metrics
    for m in DIG_METRICS + TRUCK_METRICS + ("tip_error_max_m",):
        assert row[m] == pytest.approx(direct[m], rel=1e-12, abs=1e-12), m
    assert row["dumped_mass_kg"] > 300.0 and row["status"] == "ok"
