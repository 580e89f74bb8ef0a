"""Many task runs at once on the batch engine (``excavator_mj.plant.batch``): the same runs as
``run_task`` one by one, with the reference, the load and the controller of each case built
once per distinct (trajectory, plant geometry, design) and shared.

A case is ``(scenario, kind, design)``; results are ``TaskRun``s in the order of the cases,
each with the task metrics of ``excavator_mj.task.runner.metrics``.
"""

from __future__ import annotations

import json
import time
from typing import Sequence

from .. import JOINTS
from ..plant.batch import BatchSimulator
from ..synthesis.controllers import make_controller
from ..synthesis.design import load_design
from .runner import METRIC_FIELDS, TaskRun, build_load, build_reference, metrics
from .scenario import default_design, scenario_params


def run_tasks(cases: Sequence[tuple[dict, str | None, str | None]], *, nthread: int = 0, chunk: int = 32,
              keep_records: bool = True, progress=None) -> list[TaskRun]:
    """Run every ``(scenario, kind, design)`` case (kind/design None: the scenario's) on the
    batch engine, ``chunk`` simulations at a time (memory: about 350 bytes per step and
    simulation). ``progress(done, total)`` is called after each chunk. With ``keep_records``
    false the records are dropped once measured (a sweep keeps only the metrics)."""
    cases = [(scn, kind or scn["controller"]["kind"],
              design or scn["controller"].get("design") or default_design(kind or scn["controller"]["kind"]))
             for scn, kind, design in cases]
    designs, refs, ctls = {}, {}, {}
    out: list[TaskRun] = []
    for start in range(0, len(cases), max(1, int(chunk))):
        part = cases[start : start + chunk]
        params = [scenario_params(scn) for scn, _, _ in part]
        batch = BatchSimulator(params, nthread=nthread)
        items = []
        for k, (scn, kind, design) in enumerate(part):
            if design not in designs:
                designs[design] = load_design(design)
            des = designs[design]
            sim = batch.sims[k]
            # the reference depends on the kinematics only (link lengths, joint ranges), not on
            # payload or hydraulics: one per trajectory and geometry, and so one controller
            rkey = json.dumps([scn["trajectory"], des.period, [params[k].joint(j).length for j in JOINTS],
                               sim.info.joint_range.tolist()], sort_keys=True, default=str)
            if rkey not in refs:
                refs[rkey] = build_reference(scn, sim, des.period)
            ref = refs[rkey]
            ckey = (kind, design, rkey)
            if ckey not in ctls:  # the batch reads its matrices only: one object serves every run
                ctls[ckey] = make_controller(kind, des, reference=ref, period=des.period)
            items.append((ref, ctls[ckey], build_load(scn, ref, sim.dt)))
        t0 = time.perf_counter()
        metas = [{"scenario": {k: v for k, v in scn.items() if not k.startswith("_")}, "label": f"{kind} ({design})",
                  "design": design, "reference": it[0].description} for (scn, kind, design), it in zip(part, items)]
        results = batch.run([it[0].duration for it in items], q0=[it[0].theta[0] for it in items],
                            controllers=[it[1] for it in items], loads=[it[2] for it in items], meta=metas,
                            fields=None if keep_records else METRIC_FIELDS)
        wall = (time.perf_counter() - t0) / len(part)
        for (scn, kind, design), it, res, meta in zip(part, items, results, metas):
            m = metrics(res.record, it[0], kind=kind, design=design, wall_time=wall, scenario=meta["scenario"])
            if res.error:
                m["error"] = res.error
            out.append(TaskRun(meta["label"], kind, design, res.record if keep_records else None, it[0], m, res.error))
        if progress is not None:
            progress(len(out), len(cases))
    return out
