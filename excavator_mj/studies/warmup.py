"""Compile the simulation kernels into numba's on-disk cache ahead of use.

``python -m excavator_mj.studies.warmup`` runs one short run through every compiled path a user meets
(the single run's Python loop and its compiled loop, the batch engine on the paper plant and the
20 t machine, with sensors, digging, the soil tables) so that numba compiles them once and writes
its cache beside the sources; every later process loads them in about a second. What it costs
cold is printed (measured 2026-12-21: about 50-65 s of one core). A warm cache makes it a few
seconds. The test suite calls it once before its workers start (tests/conftest.py): otherwise
every worker and every subprocess that meets the cold cache compiles the same kernels at once.
"""

from __future__ import annotations

import sys
import time


def compile_kernels() -> None:
    """Run the short runs that compile every kernel path (results discarded)."""
    from ..task.runner import PYTHON_LOOP_ENV, run_task
    from ..task.scenario import load_scenario, machine_scenario
    from ..paths import scenarios_dir
    import os

    short = {"trajectory.duration": 0.05, "trajectory.hold": 0.0}
    paper = load_scenario(None, short)
    sensed = load_scenario(None, {**short, "sensors.angle_noise": 1e-4, "sensors.latency": 0.002, "sensors.seed": 1})
    machine = machine_scenario(load_scenario(None, {}), "machine", duration=0.05)
    dig = load_scenario(scenarios_dir() / "dig.toml", {"trajectory.duration": 0.1})
    # the truck-loading cycle's swing, dump and tipping margin, its eight phases cut to 20 ms each
    truck = load_scenario(scenarios_dir() / "truck_loading.toml", {"trajectory.durations": [0.02] * 8},
                          params="machine")
    for scn, kind in ((paper, "p+ff+hinf-dob"), (sensed, "p+ff+dob"), (machine, "p+ff+hinf-dob"), (dig, "p+ff"),
                      (truck, "p+ff")):
        run_task(scn, kind=kind)  # the compiled single run (the batch loop at N = 1)
    old = os.environ.get(PYTHON_LOOP_ENV)
    os.environ[PYTHON_LOOP_ENV] = "1"  # the Python loop's per-step kernels
    try:
        run_task(paper, kind="p+ff")
        run_task(machine, kind="p+ff")
        run_task(truck, kind="p+ff")  # the swing controller's kernel called from Python (SwingDrive)
    finally:
        if old is None:
            os.environ.pop(PYTHON_LOOP_ENV, None)
        else:
            os.environ[PYTHON_LOOP_ENV] = old


def main() -> int:
    t0, c0 = time.perf_counter(), time.process_time()
    compile_kernels()
    print(f"excavator_mj kernels ready: {time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
