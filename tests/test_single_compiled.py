"""A single task run on the compiled loop (issue 21 item 2): ``run_task`` with our controller and a
load tabulated in time, or our dig cycle's or truck-loading cycle's soil and swing, goes to the
batch engine with one member; its record equals ``Simulator.run``'s Python loop bit for bit on the
paper task, the 20 t machine, with noisy, delayed sensors, on both dig cycles and the truck-loading
cycle, and so do its metrics; a diverging run keeps its partial record the same way."""

import numpy as np
import pytest

from excavator_mj.task import runner
from excavator_mj.task.runner import PYTHON_LOOP_ENV, compiled_loop, run_task
from excavator_mj.task.scenario import load_scenario, machine_scenario

CASES = {
    "paper H-inf": (lambda: load_scenario(None, {"trajectory.duration": 2.0}), "p+ff+hinf-dob", "tuned.toml"),
    "20 t machine classical": (lambda: machine_scenario(load_scenario(None, {}), "machine", duration=3.0),
                               "p+ff+dob", "machine.toml"),
    "paper, noisy delayed sensors": (lambda: load_scenario(None, {"trajectory.duration": 2.0, "sensors.angle_noise": 2e-4,
                                                                  "sensors.latency": 0.004, "sensors.seed": 7}),
                                     "p+ff+dob", "paper.toml"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_compiled_single_run_equals_the_python_loop(name, monkeypatch):
    make, kind, design = CASES[name]
    compiled = run_task(make(), kind=kind, design=design)
    monkeypatch.setenv(PYTHON_LOOP_ENV, "1")
    python = run_task(make(), kind=kind, design=design)
    assert compiled.error is None and python.error is None
    assert set(compiled.record) == set(python.record)
    for field in python.record:
        assert np.array_equal(compiled.record[field], python.record[field], equal_nan=True), field
    for key in ("tip_error_max_m", "tip_error_rms_m", "joint_error_max_rad", "valve_saturation_fraction", "warnings"):
        assert compiled.metrics[key] == python.metrics[key], key
    assert {k: v for k, v in compiled.record.meta.items()} == python.record.meta


SOIL_CASES = {
    "20 t machine dig cycle, H-inf": ("dig_machine.toml", {}, "p+ff+hinf-dob"),
    "paper dig cycle in clay, classical": ("dig.toml", {"soil.preset": "clay", "trajectory.hold": 0.0}, "p+ff+dob"),
    "truck-loading cycle, P + FF": ("truck_loading.toml", {}, "p+ff"),
}


@pytest.mark.parametrize("name", list(SOIL_CASES))
def test_a_dig_or_truck_single_run_on_the_compiled_loop_equals_the_python_loop(name, monkeypatch):
    """Our soil (``DigLoad``, ``TruckLoad``) and swing controller inside the compiled loop:
    every record field (the soil's, the swing's, the dump's) and every metric as the Python
    loop's, the tipping margin on the bucket as the run left it."""
    from excavator_mj.paths import scenarios_dir

    file, over, kind = SOIL_CASES[name]
    params = None if file == "dig.toml" else "machine"
    make = lambda: load_scenario(scenarios_dir() / file, over, params=params)  # noqa: E731
    compiled = run_task(make(), kind=kind)
    monkeypatch.setenv(PYTHON_LOOP_ENV, "1")
    python = run_task(make(), kind=kind)
    assert compiled.error is None and python.error is None
    assert set(compiled.record) == set(python.record)
    for field in python.record:
        assert np.array_equal(compiled.record[field], python.record[field], equal_nan=True), field
    for key, v in python.metrics.items():
        if key not in ("wall_time_s", "cpu_time_s", "real_time_factor_cpu"):
            assert compiled.metrics[key] == v or (v != v and compiled.metrics[key] != compiled.metrics[key]), key
    assert compiled.dig.cut_volume == python.dig.cut_volume > 0
    assert np.array_equal(compiled.dig.terrain.h, python.dig.terrain.h)


class _Crush:
    """A load tabulated in time that crushes the plant after 0.3 s (1 GN at the tip)."""

    def tabulate(self, times):
        f = np.zeros((len(times), 2))
        f[np.asarray(times) > 0.3] = (1e9, -1e9)
        return f

    def __call__(self, t, tip=None, vel=None):
        return tuple(self.tabulate(np.array([t]))[0])


def test_a_diverging_run_stops_the_same_way_on_both_loops(monkeypatch):
    """The same error text and the same partial record."""
    scn = lambda: load_scenario(None, {"trajectory.duration": 1.0})  # noqa: E731
    crush = lambda sim, load: _Crush()  # noqa: E731
    compiled = run_task(scn(), kind="p+ff", design="paper.toml", wrap_load=crush)
    monkeypatch.setenv(PYTHON_LOOP_ENV, "1")
    python = run_task(scn(), kind="p+ff", design="paper.toml", wrap_load=crush)
    assert python.error is not None and compiled.error == python.error, (compiled.error, python.error)
    assert 0.3 <= python.record["t"][-1] < 1.0
    for field in python.record:
        assert np.array_equal(compiled.record[field], python.record[field], equal_nan=True), field


def test_the_python_loop_stays_for_callables_and_state_dependent_loads():
    scn = load_scenario(None, {"trajectory.duration": 1.0})
    assert not compiled_loop(object(), None)
    assert not compiled_loop(runner.UserController(type("C", (), {"period": 1e-3, "reset": lambda *a: None,
                                                                    "step": lambda *a: (0, 0, 0)})(), "c"), None)
    assert not compiled_loop(None, lambda t, x, v: (0.0, 0.0))
    assert scn["trajectory"]["duration"] == 1.0
