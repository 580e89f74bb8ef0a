"""Digging on the batch engine (issue 20 item 4): a dig member of a batch equals its single run
(``run_task``'s Python loop, the reference) on the paper plant and on the 20 t machine, with
two soils and a line member in the same shard; the terrain and the fill conserve the soil; a
DigLoad shared by two members is refused. Short dig segments (2 s) to keep the file fast."""

from pathlib import Path

import numpy as np
import pytest

from excavator_mj.errors import UserError
from excavator_mj.plant.batch import BatchSimulator
from excavator_mj.studies.batch_runner import run_tasks
from excavator_mj.task.kinds import build_dig_load
from excavator_mj.task.runner import PYTHON_LOOP_ENV, build_reference, run_task
from excavator_mj.task.scenario import load_scenario, scenario_params

ROOT = Path(__file__).resolve().parents[1]
DIG = ROOT / "scenarios" / "dig.toml"
#: a 2 s dig segment near the surface (the dig cycle's phases, each short; no hold)
SHORT = {"trajectory.durations": [0.2, 0.4, 0.8, 0.3, 0.3], "trajectory.hold": 0.0,
         "trajectory.waypoints": [[7.35, -1.85], [7.3, -1.95], [7.15, -2.15], [6.75, -2.15], [6.6, -2.05],
                                  [6.55, -1.9]],
         "trajectory.bucket_angles_deg": [-95.0, -100.0, -100.0, -100.0, -115.0, -115.0]}
FIELDS = ("t", "q", "qd", "tip", "p1", "p2", "force", "command", "f_ext", "f_soil", "depth", "fill")


def _same(batch_run, single_run, atol=1e-9):
    assert batch_run.error is None and single_run.error is None
    for name in FIELDS:
        a, b = np.asarray(batch_run.record[name]), np.asarray(single_run.record[name])
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=0, atol=atol * max(1.0, np.abs(b).max()), err_msg=name)
    for key, v in single_run.metrics.items():
        if key in ("wall_time_s", "cpu_time_s", "real_time_factor_cpu"):
            continue  # the machine's time, not the run's
        w = batch_run.metrics[key]
        if isinstance(v, float):
            assert w == pytest.approx(v, rel=1e-9, abs=1e-9), key
        else:
            assert w == v, key


@pytest.mark.parametrize("params, design", [(None, "tuned.toml"), ("machine", "machine.toml")])
def test_a_dig_member_equals_its_single_run(params, design, monkeypatch):
    loam = load_scenario(DIG, SHORT, params=params)
    clay = load_scenario(DIG, {**SHORT, "soil.preset": "clay"}, params=params)
    line = load_scenario(None, {"trajectory.duration": 0.5, "trajectory.hold": 0.0}, params=params)
    kind = "p+ff+hinf-dob"
    batch = run_tasks([(loam, kind, design), (clay, "p+ff", design), (line, kind, design)], nthread=1)
    monkeypatch.setenv(PYTHON_LOOP_ENV, "1")  # the reference: Simulator.run's Python loop with the DigLoad's call
    _same(batch[0], run_task(loam, kind=kind, design=design))
    _same(batch[1], run_task(clay, kind="p+ff", design=design))
    # the line member beside the dig members: its batch record alone, bit for bit
    alone = run_tasks([(line, kind, design)], nthread=1)[0]
    for name in ("q", "tip", "p1", "command", "f_ext"):
        np.testing.assert_array_equal(batch[2].record[name], alone.record[name])
    # the soil is conserved: what left the terrain is in the bucket (no spill on this segment)
    for r in batch[:2]:
        assert r.dig.cut_volume > 0.05 and r.metrics["fill_volume_m3"] > 0.05
        assert abs(r.dig.terrain.moved_volume() - r.dig.fill_volume) <= 1e-9 * r.dig.cut_volume
    # each member dug its own soil (the shard holds both tables)
    assert (batch[0].dig.soil.soil.cohesion, batch[1].dig.soil.soil.cohesion) == (4830.0, 13790.0)


def test_a_dig_load_shared_by_two_members_is_refused():
    scn = load_scenario(DIG, SHORT)
    params = scenario_params(scn)
    batch = BatchSimulator([params, params], nthread=1)
    from excavator_mj.synthesis.controllers import make_controller
    from excavator_mj.synthesis.design import load_design

    des = load_design("tuned.toml")
    ref = build_reference(scn, batch.sims[0], des.period)
    load = build_dig_load(scn, ref, batch.sims[0])
    ctls = [make_controller("p+ff", des, reference=ref, period=des.period) for _ in range(2)]
    with pytest.raises(UserError, match="its own DigLoad"):
        batch.run([ref.duration] * 2, q0=[ref.theta[0]] * 2, controllers=ctls, loads=[load, load])


def test_the_compiled_fee_table_search_matches_the_numpy_search():
    """The table's compiled search (soil._tabulate_kernel) finds the numpy reference's failure
    angle: P within 1e-7 of its largest value, no node left without a wedge differently (a wrong
    bracket or a parabola step in the wrong direction would show here)."""
    import math

    from excavator_mj.plant import soil as S

    alpha = np.radians(np.linspace(10.0, 110.0, 21))
    depth = np.linspace(0.0, 2.0, 9)
    slope = np.radians(np.linspace(-20.0, 20.0, 5))
    beta, h = S._beta_grid(361)
    for name in ("sand", "clay", "gravel"):
        sp = S.preset(name)
        B = np.empty((21, 9, 5))
        N = np.empty((4, 21, 9, 5))
        S._tabulate_kernel(alpha, depth, slope, beta, h, sp.unit_weight, sp.cohesion, sp.surcharge, sp.adhesion,
                           sp.friction_angle, sp.tool_friction_angle, B, N)
        B0, N0 = S._tabulate_numpy(alpha, depth, slope, sp)
        assert np.array_equal(np.isnan(B), np.isnan(B0)), name
        d = np.maximum(depth, 1e-9)[None, :, None]

        def p(n):
            return sp.unit_weight * d * n[0] + sp.cohesion * n[1] + sp.surcharge * n[2] + sp.adhesion * n[3]

        ok = np.isfinite(p(N0))
        assert ok.sum() > 500
        assert np.max(np.abs(p(N) - p(N0))[ok]) <= 1e-7 * np.abs(p(N0)[ok]).max(), name
        assert np.nanmax(np.abs(B - B0)) < 1e-5 and math.isfinite(float(np.nanmax(B)))


def test_the_soil_study_is_seeded_within_its_ranges_and_summarises_each_controller():
    from excavator_mj.studies import dig_study as ds

    draws = ds.soil_study_draws(40, seed=3)
    assert draws == ds.soil_study_draws(40, seed=3) and draws != ds.soil_study_draws(40, seed=4)
    for key, (lo, hi) in ds.SOIL_RANGES.items():
        v = np.array([d[f"soil.{key}"] for d in draws])
        assert lo <= v.min() and v.max() <= hi and v.max() - v.min() > 0.5 * (hi - lo), key
    for key, (lo, hi) in ds.TERRAIN_RANGES.items():
        v = np.array([d[f"terrain.{key}"] for d in draws])
        assert lo <= v.min() and v.max() <= hi, key
    assert all(d["soil.tool_friction_angle_deg"] == pytest.approx(0.6 * d["soil.friction_angle_deg"]) for d in draws)
    with pytest.raises(UserError, match="n must be a positive integer"):
        ds.soil_study_draws(0)
    # two draws x two controllers on the machine, its cycle made short: the numbers per controller
    scn = load_scenario(ROOT / "scenarios" / "dig_machine.toml", {"trajectory.durations": [0.2, 0.4, 0.6, 0.3, 0.2]},
                        params="machine")
    study = ds.run_soil_study(2, kinds=("p+ff", "p+ff+hinf-dob"), scn=scn, seed=3)
    m = study["metrics"]
    assert m["failed"] == [] and len(study["runs"]) == 2
    for kind in ("p+ff", "p+ff+hinf-dob"):
        e = m["per_kind"][kind]["drag_tip_error_max_m"]
        assert e["n"] == 2 and 0 < e["p50"] <= e["p95"] <= e["max"]
        assert m["per_kind"][kind]["fill_volume_m3"]["p50"] > 0.05
    # each run dug its own draw's soil
    assert study["runs"][0][0].dig.soil.soil.cohesion == pytest.approx(draws[0]["soil.cohesion"])
