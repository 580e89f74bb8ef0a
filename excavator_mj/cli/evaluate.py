"""``excavator-mj evaluate KIND|module:factory [--suite NAME] [--split train|test] [--out DIR]``:
score a controller on a benchmark task's split (``suite/*.toml``, docs/benchmark.md), always
beside the task's baselines (P, P + FF, classical DOB, paper-weight and tuned H-inf DOB).

Our kinds run on the batch engine (``studies.batch_runner.run_tasks``), a user's controller
(``module:factory`` or ``path/to/file.py:factory``; ``factory(reference)`` returns an object with
``period``, ``reset``, ``step``) on the single-run loop, a vectorised one (``vectorized = True``,
``factory(references)``, docs/interfaces.md) on the batch engine (refused on a dig case); a task
with ``engine = "single"`` runs everything on the single-run loop. Writes into ``--out`` as one set: ``runs.parquet``
(one row per controller and scenario), ``summary.md`` (p50 / p95 / max per controller) and
``cdf.png`` (the max tip error's CDF per controller). A run whose controller returns the wrong
shape or NaN is ``failed`` (its ``error`` says the step and time); the others go on.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import sys
import time
from pathlib import Path

from .. import CONTROLLER_KINDS
from ..errors import UserError

#: what an evaluation writes into --out (an earlier set's files are replaced together)
OUTPUTS = ["runs.parquet", "summary.md", "cdf.png"]
#: the columns of runs.parquet, in order
COLUMNS = ["controller", "role", "kind", "design", "task", "scenario", "split", "case", "tip_error_max_m",
           "tip_error_rms_m", "tip_error_final_m", "supply_energy_j", "valve_saturation_fraction", "max_pressure_pa",
           "min_pressure_pa", "sim_time_s", "failed", "error", "warnings"]
#: cases per run_tasks call: records are kept until measured (the supply energy reads q1/q2 or
#: the pump's flow), about 6.5 MB per 8 s run, so a call holds at most this many
GROUP = 16


def add_arguments(p) -> None:
    p.add_argument("controller", metavar="KIND|module:factory",
                   help=f"one of our kinds ({', '.join(CONTROLLER_KINDS)}) or a user's factory: module:name or "
                        "path/to/file.py:name; factory(reference) returns an object with period, reset, step")
    p.add_argument("--suite", default="paper_line", metavar="NAME",
                   help="a task of suite/ (its file name without .toml), 'all', or a task file's path "
                        "(default paper_line)")
    p.add_argument("--split", default="test", help="train | test (default test: never used for tuning)")
    p.add_argument("--out", default="evaluate", metavar="DIR", help="output folder (default evaluate/)")
    p.add_argument("--design", metavar="FILE",
                   help="design file for a KIND (default: the task's design, e.g. tuned.toml on the paper plant)")
    p.add_argument("--limit", type=int, metavar="N", help="only the split's first N scenarios (a quick look)")
    p.add_argument("--threads", type=int, default=0, metavar="N", help="batch threads (default: every core)")


# --- the controller under test ----------------------------------------------------------------

def load_factory(spec: str):
    """``module:name`` or ``file.py:name`` -> the object; ``UserError`` (one line) when it does not
    import or has no such name."""
    mod_name, sep, attr = spec.rpartition(":")
    if not sep or not mod_name or not attr:
        raise UserError(f"controller '{spec}': not one of our kinds ({', '.join(CONTROLLER_KINDS)}) and not "
                        "module:factory")
    if mod_name.endswith(".py"):
        path = Path(mod_name)
        if not path.is_file():
            raise UserError(f"controller '{spec}': no file {path}")
        name = f"excavator_mj_user_{abs(hash(str(path.resolve())))}"
        try:
            mspec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(mspec)
            sys.modules[name] = module
            mspec.loader.exec_module(module)
        except Exception as exc:  # noqa: BLE001 - the user's file: one line, not a traceback
            sys.modules.pop(name, None)
            raise UserError(f"controller '{spec}': {path} does not import ({type(exc).__name__}: {exc})") from None
    else:
        if "" not in sys.path and str(Path.cwd()) not in sys.path:
            sys.path.insert(0, str(Path.cwd()))  # as `python -m` does: modules beside the user import
        try:
            module = importlib.import_module(mod_name)
        except Exception as exc:  # noqa: BLE001 - ModuleNotFoundError, a SyntaxError in it, its own errors
            raise UserError(f"controller '{spec}': module {mod_name} does not import ({type(exc).__name__}: {exc})") \
                from None
    try:
        obj = getattr(module, attr)
    except AttributeError:
        raise UserError(f"controller '{spec}': module {mod_name} has no {attr}") from None
    if not callable(obj) and not callable(getattr(obj, "step", None)):
        raise UserError(f"controller '{spec}': {attr} is neither a factory(reference) nor a controller object")
    return obj


# --- runs -------------------------------------------------------------------------------------

def _energy(run) -> float:
    from ..task.metrics import supply_energy

    if "supply_energy_j" in run.metrics:  # a dig run measures it itself
        return float(run.metrics["supply_energy_j"])
    if run.record is None or run.record.n_samples < 2:
        return math.nan
    return supply_energy(run.record)[0]


def _row(run, label, role, task, split, name, case) -> dict:
    m = run.metrics
    num = lambda k: float(m.get(k, math.nan)) if m.get(k) is not None else math.nan  # noqa: E731
    failed = bool(run.error) or not math.isfinite(num("tip_error_max_m"))
    return {"controller": label, "role": role, "kind": run.kind, "design": run.design, "task": task.name,
            "scenario": name, "split": split, "case": json.dumps(case, sort_keys=True),
            "tip_error_max_m": num("tip_error_max_m"), "tip_error_rms_m": num("tip_error_rms_m"),
            "tip_error_final_m": num("tip_error_final_m"), "supply_energy_j": _energy(run),
            "valve_saturation_fraction": num("valve_saturation_fraction"), "max_pressure_pa": num("max_pressure_pa"),
            "min_pressure_pa": num("min_pressure_pa"), "sim_time_s": num("sim_time_s"), "failed": failed,
            "error": run.error or ("" if not failed else "no valid measurement"),
            "warnings": "; ".join(m.get("warnings") or [])}


def controllers_of(task, candidate, design: str | None) -> list[tuple[str, str, object, str]]:
    """(label, role, kind or factory, design or name) of the candidate and the task's baselines;
    a candidate that is a baseline runs once (role ``candidate, baseline``)."""
    out = []
    if isinstance(candidate, str):
        d = design or task.design
        out.append((f"{candidate} ({d})", "candidate", candidate, d))
    else:
        obj, spec = candidate
        out.append((f"user ({spec})", "candidate", obj, spec))
    for b in task.baselines:
        label = f"{b.label}: {b.kind} ({b.design})"
        if isinstance(candidate, str) and (b.kind, b.design) == (out[0][2], out[0][3]):
            out[0] = (label, "candidate, baseline", b.kind, b.design)
            continue
        out.append((label, "baseline", b.kind, b.design))
    return out


def evaluate(tasks, candidate, split: str, *, design: str | None = None, limit: int | None = None, nthread: int = 0,
             say=print) -> list[dict]:
    """Every controller of :func:`controllers_of` on every case of ``split`` of each task: the rows
    of runs.parquet, controller by controller in order, the cases in split order."""
    from ..studies.batch_runner import run_tasks
    from ..studies.benchmark import scenario_of, split_cases
    from ..task.runner import run_task

    vectorized = not isinstance(candidate, str) and getattr(candidate[0], "vectorized", False)
    for task in tasks:  # before any run
        if vectorized and task.engine != "batch":
            raise UserError(f"controller '{candidate[1]}': vectorised (vectorized = True), but task {task.name} runs on "
                            "the single-run loop (engine = \"single\"); give a per-scenario factory")
    rows = []
    for task in tasks:
        cases = split_cases(task, split)[:limit] if limit is not None else split_cases(task, split)
        if not cases:
            raise UserError(f"{task.path}: the {split} split is empty")
        scns = [scenario_of(task, case) for _, case in cases]  # every scenario checked before any run
        ctls = controllers_of(task, candidate, design)
        if not isinstance(candidate, str) and not vectorized:  # the protocol checked before the long work (names the method)
            from ..task.kinds import task_kind
            from ..task.runner import USER_REFERENCE_PERIOD, user_controller
            from ..task.scenario import scenario_params
            from ..plant.sim import Simulator

            sim = Simulator(scenario_params(scns[0]))
            user_controller(candidate[0], task_kind(scns[0]).reference(scns[0], sim, USER_REFERENCE_PERIOD),
                            candidate[1])
        from ..synthesis.design import load_design

        for _, _, k, d in ctls:
            if isinstance(k, str):
                load_design(d)  # a missing or broken design file: one line now
        say(f"{task.name}: {split} split, {len(cases)} scenarios x {len(ctls)} controllers "
            f"({'batch engine' if task.engine == 'batch' else 'single-run loop'} for ours)")
        for label, role, kind, d in ctls:
            t0, c0 = time.perf_counter(), time.process_time()
            for lo in range(0, len(scns), GROUP):
                part = scns[lo:lo + GROUP]
                if isinstance(kind, str) and task.engine == "batch":
                    got = run_tasks([(s, kind, d) for s in part], nthread=nthread)
                elif isinstance(kind, str):
                    got = [run_task(s, kind=kind, design=d) for s in part]
                else:  # a user's: vectorised on the batch engine, else case by case on the single-run loop
                    got = run_tasks(part, nthread=nthread, controller=kind, label=d)
                for r, (name, case) in zip(got, cases[lo:lo + GROUP]):
                    rows.append(_row(r, label, role, task, split, name, case))
                    r.record = None  # measured: free it
            mine = [r for r in rows if r["controller"] == label and r["task"] == task.name]
            ok = [r["tip_error_max_m"] for r in mine if not r["failed"]]
            failed = sum(r["failed"] for r in mine)
            worst = f", max tip error p50 {100 * _pct(ok, 50):.2f} cm, max {100 * max(ok):.2f} cm" if ok else ""
            say(f"  {label:52s} {len(mine)} runs{worst}" + (f", {failed} failed" if failed else "")
                + f" ({time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU)")
    return rows


def _pct(v, q):
    import numpy as np

    return float(np.percentile(np.asarray(v, dtype=float), q)) if len(v) else math.nan


# --- outputs ----------------------------------------------------------------------------------

#: summary.md's columns: (runs.parquet column, heading, scale, unit)
SUMMARY = (("tip_error_max_m", "max tip error", 100.0, "cm"), ("tip_error_rms_m", "RMS tip error", 100.0, "cm"),
           ("supply_energy_j", "supply energy", 1e-3, "kJ"), ("valve_saturation_fraction", "valve saturation", 100.0, "%"))


def summary_markdown(rows: list[dict], split: str, tasks) -> str:
    lines = ["# Evaluation", ""]
    for task in tasks:
        mine = [r for r in rows if r["task"] == task.name]
        labels = list(dict.fromkeys(r["controller"] for r in mine))
        n = len({r["scenario"] for r in mine})
        lines += [f"## {task.name}, {split} split ({n} scenarios)", "", task.description, "",
                  "p50 / p95 / max over the split's scenarios of each run's number; failed runs are counted, not "
                  "ranked (their numbers are left out of the percentiles).", "",
                  "| controller | role | runs | failed | " + " | ".join(f"{h} [{u}]" for _, h, _, u in SUMMARY) + " |",
                  "|---|---|---|---|" + "---|" * len(SUMMARY)]
        for lab in labels:
            rs = [r for r in mine if r["controller"] == lab]
            ok = [r for r in rs if not r["failed"]]
            cells = []
            for col, _, scale, _ in SUMMARY:
                v = [r[col] * scale for r in ok if math.isfinite(r[col])]
                cells.append(" / ".join(f"{x:.2f}" for x in (_pct(v, 50), _pct(v, 95), max(v))) if v else "-")
            lines.append(f"| {lab} | {rs[0]['role']} | {len(rs)} | {len(rs) - len(ok)} | " + " | ".join(cells) + " |")
        errs = [r for r in mine if r["failed"]]
        if errs:
            lines += ["", "Failed runs (first 10):", ""]
            lines += [f"- {r['controller']}, {r['scenario']}: {r['error']}" for r in errs[:10]]
        lines.append("")
    return "\n".join(lines)


def write_cdf(rows: list[dict], tasks, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..fileio import atomic_path

    fig, axes = plt.subplots(1, len(tasks), figsize=(8 * len(tasks), 5), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        mine = [r for r in rows if r["task"] == task.name]
        for lab in dict.fromkeys(r["controller"] for r in mine):
            rs = [r for r in mine if r["controller"] == lab]
            # a failed run counts as an infinite error: its controller's curve stays below 1
            v = np.sort([100 * r["tip_error_max_m"] if not r["failed"] else np.inf for r in rs])
            fin = v[np.isfinite(v)]
            if fin.size:
                ax.step(fin, np.arange(1, fin.size + 1) / v.size, where="post",
                        label=f"{lab} (n = {v.size}{f', {v.size - fin.size} failed' if fin.size < v.size else ''})")
        ax.set_xscale("log")
        ax.set_xlabel("max tip error of a run [cm]")
        ax.set_ylabel("fraction of scenarios <= x")
        ax.set_title(f"{task.name}: {mine[0]['split'] if mine else ''} split")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def write_outputs(rows: list[dict], split: str, tasks, out) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..fileio import OutputDir, write_text

    table = pa.Table.from_pylist([{k: r[k] for k in COLUMNS} for r in rows])
    with OutputDir(out, owned=OUTPUTS) as od:
        pq.write_table(table, od.path / "runs.parquet")
        write_text(od.path / "summary.md", summary_markdown(rows, split, tasks))
        write_cdf(rows, tasks, od.path / "cdf.png")
        od.commit()


def run(args) -> int:
    from ..fileio import check_output_dir
    from ..studies.benchmark import SPLITS, load_suite

    if args.split not in SPLITS:
        raise UserError(f"--split: unknown split '{args.split}' (choose {', '.join(SPLITS)})")
    if args.limit is not None and args.limit < 1:
        raise UserError(f"--limit: must be >= 1, got {args.limit}")
    if args.threads < 0:
        raise UserError(f"--threads: must be >= 0 (0: every core), got {args.threads}")
    tasks = load_suite(args.suite)
    check_output_dir(args.out, OUTPUTS)
    if args.controller in CONTROLLER_KINDS:
        candidate = args.controller
    else:
        if args.design:
            raise UserError("--design: only for one of our kinds (a user's controller brings its own)")
        candidate = (load_factory(args.controller), args.controller)
    c0, t0 = time.process_time(), time.perf_counter()
    rows = evaluate(tasks, candidate, args.split, design=args.design, limit=args.limit, nthread=args.threads)
    write_outputs(rows, args.split, tasks, args.out)
    print(f"wrote {args.out}/runs.parquet ({len(rows)} runs), summary.md, cdf.png "
          f"({time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU)")
    return 0
