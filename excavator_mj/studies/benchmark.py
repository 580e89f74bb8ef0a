"""The benchmark suite (``suite/*.toml``, docs/benchmark.md): one task per file, each a scenario
with stated ranges of loads, payloads and plant variations, a fixed **train** split (listed in
the file: what designs may be tuned on) and a **test** split (``n`` draws from the task's own
seed, never used for tuning), and the baselines every evaluation runs beside the candidate.

A task file::

    name = "paper_line"
    scenario = "paper.toml"        # a file in scenarios/ (or a path)
    params = ""                    # plant preset or file ("" = the scenario's plant)
    engine = "batch"               # "batch" (the batch engine) | "single" (one run at a time: digging)
    design = "tuned.toml"          # the design ``evaluate KIND`` runs our kinds with on this task
    [base]                         # flat scenario keys set in every case of both splits
    [ranges]                       # key = [lo, hi]: uniform draws of the test split
    [factors]                      # joint parameter = [lo, hi]: each joint's nominal times a uniform factor
    [test]                         # seed, n
    [[train]]                      # name = "...", then flat scenario keys
    [[baselines]]                  # label, kind, design

A case is ``(name, flat overrides)``; its scenario is ``load_scenario(scenario, base | overrides,
params=params)``. The draws are made in sorted key order (ranges, then factors per joint) from
``numpy.random.default_rng(seed)``, so the test split is a function of the file alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import CONTROLLER_KINDS, JOINTS
from ..errors import UserError
from ..fileio import read_toml
from ..paths import scenarios_dir, suite_dir

SPLITS = ("train", "test")
ENGINES = ("batch", "single")
_TOP = {"name", "description", "scenario", "params", "engine", "design", "base", "ranges", "factors", "test",
        "train", "baselines", "train_seed", "notes"}


@dataclass(frozen=True)
class Baseline:
    label: str  # e.g. "P", "H-inf DOB (tuned)"
    kind: str
    design: str


@dataclass
class Task:
    name: str
    path: Path
    description: str
    scenario: Path
    params: str | None
    engine: str
    design: str
    base: dict
    ranges: dict  # flat key -> (lo, hi)
    factors: dict  # joint parameter -> (lo, hi)
    test_seed: int
    test_n: int
    train: list  # [(name, flat overrides)]
    baselines: list = field(default_factory=list)  # [Baseline]
    train_seed: int | None = None  # the seed the listed train cases were once drawn from, if any


def suite_names() -> list[str]:
    """The task names of the shipped suite (``suite/*.toml``), sorted."""
    return sorted(p.stem for p in suite_dir().glob("*.toml"))


def _pair(v, where: str) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                        and math.isfinite(x) for x in v) and v[0] <= v[1]):
        raise UserError(f"{where}: expected [lo, hi] with lo <= hi, got {v!r}")
    return float(v[0]), float(v[1])


def _int(v, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise UserError(f"{where}: expected a non-negative integer, got {v!r}")
    return v


def _flat(table: dict, where: str) -> dict:
    out = {}
    for k, v in table.items():
        if "." not in k:
            raise UserError(f"{where}.{k}: expected a flat scenario key section.name (e.g. \"plant.payload_kg\")")
        out[k] = v
    return out


def load_task(name: str | Path) -> Task:
    """A task of the suite by name (``suite/NAME.toml``) or a task file's path; ``UserError`` naming
    the suite's tasks for an unknown name, the field for a malformed file."""
    p = Path(name)
    if p.suffix != ".toml" or not p.is_file():
        if p.suffix == ".toml" or "/" in str(name):
            raise UserError(f"--suite: no task file {name}")
        p = suite_dir() / f"{name}.toml"
        if not p.is_file():
            raise UserError(f"--suite: unknown suite task '{name}' (the suite's: {', '.join(suite_names())}, or all, "
                            "or a task file's path)")
    d = read_toml(p, "suite task")
    where = str(p)
    unknown = set(d) - _TOP
    if unknown:
        raise UserError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} (known: {', '.join(sorted(_TOP))})")
    scen = Path(str(d.get("scenario", "paper.toml")))
    if not scen.is_absolute():
        # a bare name is a shipped scenario (scenarios/), a relative path is from here or beside the task file
        places = (scenarios_dir() / scen,) if len(scen.parts) == 1 else (scen, p.parent / scen)
        scen = next((c for c in places if c.is_file() and c.resolve() != p.resolve()), places[0])
    if not scen.is_file():
        raise UserError(f"{where}: scenario: no file {d.get('scenario')}")
    engine = d.get("engine", "batch")
    if engine not in ENGINES:
        raise UserError(f"{where}: engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    test = d.get("test") or {}
    if not isinstance(test, dict) or set(test) - {"seed", "n"} or "seed" not in test:
        raise UserError(f"{where}: [test]: expected seed (and n)")
    train = []
    for i, case in enumerate(d.get("train") or []):
        if not isinstance(case, dict) or not isinstance(case.get("name"), str):
            raise UserError(f"{where}: train[{i}]: expected a table with a name and flat scenario keys")
        train.append((case["name"], _flat({k: v for k, v in case.items() if k != "name"}, f"{where}: train[{i}]")))
    names = [n for n, _ in train]
    if len(set(names)) != len(names):
        raise UserError(f"{where}: train: names repeat ({', '.join(names)})")
    baselines = []
    for i, b in enumerate(d.get("baselines") or []):
        if not isinstance(b, dict) or set(b) != {"label", "kind", "design"}:
            raise UserError(f"{where}: baselines[{i}]: expected label, kind, design")
        if b["kind"] not in CONTROLLER_KINDS:
            raise UserError(f"{where}: baselines[{i}].kind: unknown kind {b['kind']!r} ({', '.join(CONTROLLER_KINDS)})")
        baselines.append(Baseline(str(b["label"]), b["kind"], str(b["design"])))
    return Task(
        name=str(d.get("name", p.stem)), path=p, description=str(d.get("description", "")), scenario=scen,
        params=(d.get("params") or None), engine=engine, design=str(d.get("design", "tuned.toml")),
        base=_flat(d.get("base") or {}, f"{where}: base"),
        ranges={k: _pair(v, f"{where}: ranges.{k}") for k, v in _flat(d.get("ranges") or {}, f"{where}: ranges").items()},
        factors={k: _pair(v, f"{where}: factors.{k}") for k, v in (d.get("factors") or {}).items()},
        test_seed=_int(test["seed"], f"{where}: test.seed"), test_n=_int(test.get("n", 50), f"{where}: test.n"),
        train=train, baselines=baselines,
        train_seed=None if d.get("train_seed") is None else _int(d["train_seed"], f"{where}: train_seed"))


def load_suite(name: str | Path) -> list[Task]:
    """``"all"``: every task of the shipped suite; else the one task :func:`load_task` finds."""
    if str(name) == "all":
        return [load_task(n) for n in suite_names()]
    return [load_task(name)]


def nominal(task: Task) -> dict:
    """The task's nominal joint parameters the factors multiply: {joint: {param: value}}."""
    from ..task.scenario import load_scenario, scenario_params

    params = scenario_params(load_scenario(task.scenario, dict(task.base), params=task.params))
    out = {}
    for j in JOINTS:
        jp = params.joint(j)
        out[j] = {}
        for k in task.factors:
            if not hasattr(jp, k):
                raise UserError(f"{task.path}: factors.{k}: not a joint parameter (docs/plant.md)")
            out[j][k] = float(getattr(jp, k))
    return out


def draw(task: Task, n: int | None = None, seed: int | None = None) -> list[tuple[str, dict]]:
    """The test split: ``n`` (the file's) cases drawn from ``seed`` (the file's), each
    ``("test-NNN", flat overrides)``."""
    n = task.test_n if n is None else n
    rng = np.random.default_rng(task.test_seed if seed is None else seed)
    nom = nominal(task) if task.factors else {}
    out = []
    for i in range(n):
        case = {k: float(rng.uniform(*task.ranges[k])) for k in sorted(task.ranges)}
        for k in sorted(task.factors):
            f = rng.uniform(*task.factors[k], size=len(JOINTS))
            case.update({f"{j}.{k}": nom[j][k] * float(f[i_j]) for i_j, j in enumerate(JOINTS)})
        out.append((f"test-{i:03d}", case))
    return out


def split_cases(task: Task, split: str) -> list[tuple[str, dict]]:
    """The cases of ``split`` (``train``: the listed ones; ``test``: :func:`draw`)."""
    if split not in SPLITS:
        raise UserError(f"--split: unknown split '{split}' (choose {', '.join(SPLITS)})")
    return list(task.train) if split == "train" else draw(task)


def scenario_of(task: Task, overrides: dict) -> dict:
    """The resolved scenario of one case."""
    from ..task.scenario import load_scenario

    return load_scenario(task.scenario, {**task.base, **overrides}, params=task.params)
