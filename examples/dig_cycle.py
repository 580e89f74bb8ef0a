"""The dig cycle through soil on the batch engine (docs/soil.md): every soil preset, P + FF against
the DOBs, each plant with its own terrain, soil and fill::

    python examples/dig_cycle.py                      # the paper plant, scenarios/dig.toml (12.5 s)
    python examples/dig_cycle.py --machine            # the 20 t machine, scenarios/dig_machine.toml (5 s)
    python examples/dig_cycle.py --machine --quick    # loam and clay only (what the tests run)

Prints per soil and controller the drag phase's max tip error [cm], the fill [m^3, bank] and
[kg], the peak soil force [kN] and the supply energy [kJ]. The same from the command line::

    excavator-mj simulate --scenario scenarios/dig.toml --controller p+ff+dob --out dig/
"""

from __future__ import annotations

import argparse

from excavator_mj.paths import scenarios_dir
from excavator_mj.studies.batch_runner import run_tasks
from excavator_mj.task.scenario import load_scenario

SOILS = ("sand", "loam", "clay", "gravel")
KINDS = ("p+ff", "p+ff+dob", "p+ff+hinf-dob")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machine", action="store_true", help="the 20 t machine (its own design, dig_machine.toml)")
    ap.add_argument("--quick", action="store_true", help="loam and clay only")
    args = ap.parse_args(argv)
    scenario, params, design = (("dig_machine.toml", "machine", "machine.toml") if args.machine
                                else ("dig.toml", None, "tuned.toml"))
    soils = ("loam", "clay") if args.quick else SOILS
    cases, labels = [], []
    for soil in soils:
        scn = load_scenario(scenarios_dir() / scenario, {"soil.preset": soil}, params=params)
        for kind in KINDS:
            cases.append((scn, kind, "paper.toml" if kind == "p+ff" and not args.machine else design))
            labels.append((soil, kind))
    out = {}
    for (soil, kind), run in zip(labels, run_tasks(cases)):
        m = run.metrics
        out[(soil, kind)] = m
        print(f"{soil:7s} {kind:14s} drag tip error {100 * m['drag_tip_error_max_m']:5.2f} cm, fill "
              f"{m['fill_volume_m3']:.3f} m^3 ({m['fill_mass_kg']:.0f} kg), soil force max "
              f"{m['soil_force_max_n'] / 1e3:5.1f} kN, energy {m['supply_energy_j'] / 1e3:.0f} kJ"
              f"{', ' + run.error if run.error else ''}")
    return out


if __name__ == "__main__":
    main()
