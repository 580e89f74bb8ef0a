"""``excavator-mj simulate``: run the plant open-loop from the ``home`` keyframe.

Examples::

    excavator-mj simulate --doublet boom --duration 5 --record boom.npz
    excavator-mj simulate --command valves.csv --set plant.payload_kg=500
"""

from __future__ import annotations

import math
import sys

import numpy as np

from . import JOINTS
from .commands import CommandTable, Doublet
from .errors import SimulationDiverged, UserError
from .overrides import parse_sets
from .params import load_params
from .sim import Simulator


def add_arguments(p) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--doublet", choices=JOINTS, help="built-in double-step valve command on one joint")
    src.add_argument("--command", metavar="FILE.csv", help="valve commands: columns t,boom,arm,bucket in [-1,1], held between rows")
    p.add_argument("--amplitude", type=float, default=0.5, help="doublet amplitude, normalised (default 0.5)")
    p.add_argument("--width", type=float, default=1.0, help="doublet pulse width [s] (default 1.0)")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="simulated time [s] (default 5)")
    p.add_argument("--params", metavar="FILE.toml", help="parameter file ([plant], [boom], [arm], [bucket] tables)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter, e.g. plant.payload_kg=500")
    p.add_argument("--record", metavar="FILE.npz", help="write the run record (docs/record.md)")


def _summary(rec) -> str:
    q0, q1 = np.degrees(rec["q"][0]), np.degrees(rec["q"][-1])
    t0, t1 = rec["tip"][0], rec["tip"][-1]
    lines = [
        f"simulated {rec['t'][-1]:.3f} s in {rec.n_samples} steps",
        f"tip: ({t0[0]:.3f}, {t0[1]:.3f}) m -> ({t1[0]:.3f}, {t1[1]:.3f}) m, moved {math.hypot(*(t1 - t0)) * 1000:.1f} mm",
    ]
    for i, name in enumerate(JOINTS):
        lines.append(
            f"{name:6s}: {q0[i]:8.2f} -> {q1[i]:8.2f} deg; p1 max {rec['p1'][:, i].max() / 1e6:6.2f} MPa, "
            f"p2 max {rec['p2'][:, i].max() / 1e6:6.2f} MPa"
        )
    return "\n".join(lines)


def run(args) -> int:
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration: must be a positive number of seconds, got {args.duration}")
    params = load_params(args.params, parse_sets(args.set))
    if args.command:
        command = CommandTable.from_csv(args.command)
    else:
        command = Doublet(args.doublet or "boom", args.amplitude, args.width)
    sim = Simulator(params)
    try:
        rec = sim.run(args.duration, command=command, meta={"command": args.command or f"doublet {args.doublet or 'boom'}"})
    except SimulationDiverged as exc:
        if args.record and exc.record is not None:
            exc.record.save(args.record)
        sys.stderr.write(f"excavator-mj simulate: {exc} (partial record kept)\n")
        return 1
    print(_summary(rec))
    if args.record:
        rec.save(args.record)
        print(f"record: {args.record}")
    return 0
