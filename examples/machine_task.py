"""The 20 t machine (preset ``machine``, docs/machine.md): its spec sheet computed from the
model, then the paper's straight-line path on it under the harmonic load with its own design
(``control/machine.toml``) beside the paper plant's tuned design, on the batch engine::

    python examples/machine_task.py            # the paper's 7 s path, 6 kN + 6 kN at 0.5 Hz
    python examples/machine_task.py --quick    # a 2 s piece of it, two controllers (what the tests run)

Prints the max tip error [cm] of each controller (measured in the world: the base's rocking is in
it) and the smallest tipping margin. The same from the command line::

    excavator-mj spec --params machine
    excavator-mj simulate --params machine --controller p+ff+hinf-dob --set controller.design=machine.toml
"""

from __future__ import annotations

import argparse

from excavator_mj.plant.params import load_params
from excavator_mj.plant.sim import Simulator
from excavator_mj.plant.spec import spec_sheet
from excavator_mj.studies.batch_runner import run_tasks
from excavator_mj.task.scenario import load_scenario, machine_scenario

#: (controller kind, design file): the machine's own design, and the paper plant's for contrast
CONTROLLERS = (("p+ff", "machine.toml"), ("p+ff+dob", "machine.toml"), ("p+ff+hinf-dob", "machine.toml"),
               ("p+ff+hinf-dob", "tuned.toml"))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 2 s piece of the path, two controllers (the tests)")
    args = ap.parse_args(argv)
    sheet = spec_sheet(Simulator(load_params("machine")))
    print(f"20 t machine: reach at ground {sheet['max_reach_ground_m']:.2f} m, digging depth "
          f"{sheet['max_digging_depth_m']:.2f} m, bucket / arm digging force {sheet['bucket_digging_force_n'] / 1e3:.1f} / "
          f"{sheet['arm_digging_force_n'] / 1e3:.1f} kN, pumps {sheet['max_flow_m3_s'] * 6e4:.0f} L/min, "
          f"engine {sheet['engine_power_w'] / 1e3:.0f} kW")
    flat = {"trajectory.duration": 2.0, "trajectory.end": [7.0, -0.8], "trajectory.hold": 0.2} if args.quick else {}
    scn = machine_scenario(load_scenario(None, flat), "machine")
    controllers = CONTROLLERS[::2] if args.quick else CONTROLLERS  # quick: P + FF and the machine's H-inf DOB
    runs = run_tasks([(scn, kind, design) for kind, design in controllers])
    out = {}
    for run in runs:
        m = run.metrics
        out[run.label] = (m["tip_error_max_m"], m.get("tipping_margin"), run.error)
        print(f"{run.label:32s} max tip error {100 * m['tip_error_max_m']:6.2f} cm, tipping margin "
              f"{m.get('tipping_margin', float('nan')):.2f}{', ' + run.error if run.error else ''}")
    return out


if __name__ == "__main__":
    main()
