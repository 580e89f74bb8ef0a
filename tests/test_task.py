"""The closed-loop task end to end: every controller kind on the paper's scenario, the CLI,
overrides reaching the plant, bad input, and `reproduce` reaching the targets of issue 5."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from excavator_mj.paths import control_dir

from excavator_mj.plant.model import PAYLOAD_BODY
from excavator_mj.task.scenario import CONTROLLER_KINDS, load_scenario, scenario_params
from excavator_mj.plant.sim import Simulator
from excavator_mj.task.runner import run_task

ROOT = Path(__file__).resolve().parents[1]
REQUIRED = ["tip_error_max_m", "tip_error_rms_m", "joint_error_max_rad", "valve_saturation_fraction",
            "max_pressure_pa", "sim_time_s", "wall_time_s", "controller", "scenario"]


@pytest.fixture(scope="module")
def paper_runs():
    scn = load_scenario()
    return {kind: run_task(scn, kind=kind) for kind in CONTROLLER_KINDS}


def test_every_controller_kind_runs_with_complete_metrics(paper_runs):
    for kind, r in paper_runs.items():
        assert r.error is None, r.error
        for key in REQUIRED:
            assert key in r.metrics, (kind, key)
        assert set(r.metrics["joint_error_max_rad"]) == {"boom", "arm", "bucket"}
        assert r.metrics["sim_time_s"] == pytest.approx(8.0)
        assert np.all(np.isfinite(r.record["q"]))


def test_the_dob_beats_p_on_max_tip_error(paper_runs):
    p = paper_runs["p"].metrics["tip_error_max_m"]
    assert paper_runs["p+ff+dob"].metrics["tip_error_max_m"] < p
    assert paper_runs["p+ff+hinf-dob"].metrics["tip_error_max_m"] < p


def test_payload_raises_the_static_head_pressure_by_what_statics_predicts():
    """Boom: an extra payload m at the bucket adds m g x (x: its horizontal distance from the
    boom foot pin) to the boom torque; the cylinder takes it through its moment arm and the
    initial pressure split puts dF / (A1 + A2 (A2/A1)^2) into the head chamber."""
    scn0 = load_scenario()
    scn1 = load_scenario(None, {"plant.payload_kg": 500.0})
    q0 = run_task(scn0, kind="p").reference.theta[0]
    recs = [Simulator(scenario_params(s)).run(0.01, q0=q0) for s in (scn0, scn1)]
    sim1 = Simulator(scenario_params(scn1))
    sim1.set_state(q0)
    x_payload = sim1.data.xipos[sim1.model.body(PAYLOAD_BODY).id][0]
    r = sim1.moment_arms(q0)[0]
    j = scenario_params(scn1).boom
    dF = 500.0 * 9.81 * x_payload / r
    predicted = dF / (j.head_area + j.rod_area * (j.rod_area / j.head_area) ** 2)
    measured = recs[1]["p1"][0, 0] - recs[0]["p1"][0, 0]
    assert measured == pytest.approx(predicted, rel=1e-6)
    assert measured > 0.5e6  # a real change, ~ MPa


def test_bulk_modulus_and_supply_pressure_reach_the_plant():
    scn = load_scenario(None, {"plant.bulk_modulus": 1.2e9, "plant.supply_pressure": 14e6,
                               "plant.relief_pressure": 18e6})
    sim = Simulator(scenario_params(scn))
    assert sim.hydraulics.bulk == 1.2e9 and sim.hydraulics.ps == 14e6
    # the rod-side holding pressure follows the supply: p2 = (A2/A1)^2 (P_s - p1)
    rec = sim.run(0.01)
    j = sim.params.boom
    assert rec["p2"][0, 0] == pytest.approx((j.rod_area / j.head_area) ** 2 * (14e6 - rec["p1"][0, 0]))


def _cli(*args, cwd=ROOT):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "excavator_mj.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env)


def test_simulate_closed_loop_writes_metrics_json(tmp_path):
    out = tmp_path / "m.json"
    r = _cli("simulate", "--controller", "p+ff", "--set", "trajectory.duration=3.0", "--set", "trajectory.hold=0.2",
             "--json", str(out))
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    for key in REQUIRED:
        assert key in m
    assert m["scenario"]["trajectory"]["duration"] == 3.0


@pytest.mark.parametrize("sets,needle", [
    (["trajectory.bogus=1"], "trajectory.bogus"),
    (["trajectory.duration=\"long\""], "trajectory.duration"),
    (["trajectory.start=[7.5]"], "trajectory.start"),
    (["controller.kind=pid"], "controller.kind"),
    (["trajectory.start=[12.0,-1.0]"], "out of reach"),
    (["plant.bulk_modulus=-5"], "plant.bulk_modulus"),
    (["nosuch.key=1"], "nosuch"),
])
def test_bad_scenario_input_exits_2_with_one_line_and_writes_nothing(tmp_path, sets, needle, capsys):
    """In-process (``cli.main``, the same code as the command; one case also as a real process
    below): a subprocess per case spent ~7 s importing and loading the kernels."""
    from excavator_mj.cli import main

    args = ["simulate", "--scenario", str(ROOT / "scenarios" / "paper.toml")]
    for s in sets:
        args += ["--set", s]
    out = tmp_path / "out"
    status = main([*args, "--json", str(tmp_path / "m.json"), "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert list(tmp_path.iterdir()) == []


def test_bad_scenario_input_as_a_process_exits_2_with_one_line(tmp_path):
    r = _cli("simulate", "--scenario", str(ROOT / "scenarios" / "paper.toml"), "--set", "trajectory.bogus=1", "--json", str(tmp_path / "m.json"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "trajectory.bogus" in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []


def test_unknown_controller_kind_on_the_command_line():
    r = _cli("simulate", "--controller", "lqr")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_reproduce_writes_everything_and_reaches_the_targets(tmp_path):
    """Run outside the repository (the shipped identification), into a folder holding an earlier
    run's figure and a file of the user's: the folder is written as a set."""
    out = tmp_path / "out"
    (out / "identification").mkdir(parents=True)
    (out / "identification" / "boom_fig4_experiment.png").write_bytes(b"an earlier run's figure")
    (out / "notes.txt").write_text("the user's own")
    # the studies: tests/test_studies.py; the soil study with 2 draws per controller (its numbers: tests/test_batch_dig.py)
    r = _cli("reproduce", "--out", str(out), "--no-studies", "--soil-n", "2", "--truck-n", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    assert "reusing" in r.stdout and "the shipped one" in r.stdout
    written = {"fig12_boom.png", "fig12_arm.png", "fig12_bucket.png", "fig13_tip_path.png",
               "fig14_tip_error.png", "report.md", "metrics.json", "reproduce.rrd",
               "fig_dig_tip_path.png", "fig_dig_soil_force.png", "fig_dig_tip_error.png", "fig_soil_study.png",
               "fig_truck_cycle.png"}
    for name in written:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert {p.name for p in out.iterdir() if p.is_file()} == written | {"notes.txt"}  # no mix of old and new
    assert list((out / "identification").iterdir()) == [] and (out / "notes.txt").read_text() == "the user's own"
    assert not (tmp_path / "control").exists() and not list(out.glob(".*")) and not (tmp_path / "out.partial").exists()
    m = json.loads((out / "metrics.json").read_text())
    # the shipped identification (the installed package's copy when the command is installed)
    reused = Path(m["identification"].removeprefix("reused "))
    assert m["identification"].startswith("reused ") and reused.name == "identified.toml"
    assert reused.read_bytes() == (control_dir() / "identified.toml").read_bytes()
    assert all(x["scenario"]["controller"] == {"kind": x["controller"], "design": x["design"]} for x in m["runs"])
    # the paper's attachment on the machine circuit: the 7 s path is beyond its pumps, and the report says by how much
    pt = m["paper_circuit"]["pump_timing"]
    assert not pt["fits"] and pt["peak_demand_m3_s"] > pt["pump_max_flow_m3_s"] and pt["pump_timed_duration_s"] > 7.0
    assert {x["plant"] for x in m["runs"]} == {"paper"}
    assert {x["plant"] for x in m["paper_circuit"]["runs"]} == {"paper_circuit", "paper"}
    assert (out / "paper_circuit_pump_timed" / "fig14_tip_error.png").is_file()
    assert "beyond the pumps" in (out / "report.md").read_text()
    own = {x["label"] for x in m["paper_circuit"]["runs"] if x["design"] == "paper_circuit.toml"}
    assert own == {"p+ff (paper_circuit.toml)", "p+ff+dob (paper_circuit.toml)", "p+ff+hinf-dob (paper_circuit.toml)"}
    # the digging section: every controller kind in loam and clay, its figures
    assert set(m["digging"]["per_soil"]) == {"loam", "clay"}
    # the truck-loading cycle on the machine with its swing: each controller dumps its fill into the truck
    trucks = m["truck_loading"]
    assert [x["controller"] for x in trucks] == ["p+ff", "p+ff+dob", "p+ff+hinf-dob"]
    assert all(x["dumped_mass_kg"] > 0.95 * x["fill_mass_kg"] > 500 and x["plant"] == "machine" for x in trucks)
    assert "## The truck-loading cycle on the 20 t machine" in (out / "report.md").read_text()
    # its study over the soil study's first draw (--truck-n 1), on the batch engine with the swing
    ts = m["truck_study"]
    assert ts["n_per_kind"] == 1 and not ts["failed"] and set(ts["kinds"]) == {"p+ff", "p+ff+dob", "p+ff+hinf-dob"}
    assert all(ts["per_kind"][k]["dumped_mass_kg"]["n"] == 1 for k in ts["kinds"])
    assert "over the soil study's draws (`--truck-n 1`)" in (out / "report.md").read_text()
    for name in ("fig_dig_tip_path.png", "fig_dig_soil_force.png", "fig_dig_tip_error.png"):
        assert (out / name).is_file(), name
    assert all(x["warnings"] == [] for x in m["runs"])
    rows = [line for line in (out / "report.md").read_text().splitlines() if line.startswith("| p")][:9]
    claims = {line.split(" | ")[0][2:]: line.rstrip(" |").split(" | ")[-1] for line in rows}
    assert claims["p (paper.toml)"] == "P visibly worse than the DOB: met"
    assert claims["p+ff (paper.toml)"].startswith("no claim")
    assert claims["p+ff+dob (tuned.toml)"] == "DOB within ~5 cm: met"
    runs = {(x["controller"], x["design"]): x for x in m["runs"]}
    assert {k for k, _ in runs} == set(CONTROLLER_KINDS)
    e = {k: v["tip_error_max_m"] for k, v in runs.items()}
    p, pff = e[("p", "paper.toml")], e[("p+ff", "paper.toml")]
    assert pff >= 0.05, "the default load must matter for P + FF"
    assert p > pff, "P alone must be worse than P + FF"
    best_dob = min(v for (k, _), v in e.items() if "dob" in k)
    assert best_dob <= 0.02 and best_dob <= pff / 3
    assert m["best"] in {x["label"] for x in m["runs"]}


def test_warning_shares_never_read_zero():
    """A share that exists but rounds to 0.0 % is printed "< 0.1 %" (issue 17: "relief valve open
    0.0 % of the run")."""
    from excavator_mj.task.metrics import share

    assert share(0.0004) == "< 0.1 %" and share(0.0) == "0.0 %" and share(0.0123) == "1.2 %"
