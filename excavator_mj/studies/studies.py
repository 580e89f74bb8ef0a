"""The two studies ``reproduce`` adds on the batch engine (issue 10, docs/task.md):

* **robustness**: Monte-Carlo plants and loads (payload, oil, supply, spool lags, load size and
  frequency) for each controller; p50 / p95 / max of the max tip error, beside each DOB's
  robust-stability index (eq. 20), so one sees whether the index predicts the measurement;
* **paper conditions**: the paper does not give its load; a grid of load frequency x
  amplitude for the paper-weight H-infinity DOB and P+FF, with the DOB's |1 - J(jω)| at the
  same frequencies, to say for which loads the paper's claim (≤ 5 cm) holds here.

Not held out: the draws use :data:`ROBUSTNESS_SEED`, a seed no design was tuned with, but
``tuned.toml`` was tuned on the nominal paper task and on oil and payload cases inside these
ranges (``tuned_on`` in the file), and these draws have been looked at with it. The benchmark's
paper line test split (``suite/paper_line.toml``, docs/benchmark.md) is the held-out evaluation.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from .. import JOINTS
from .batch_runner import run_tasks

#: the Monte-Carlo draws' seed; never used for tuning anything
ROBUSTNESS_SEED = 20261216
#: (kind, design) of every controller of the robustness study
ROBUSTNESS_CONTROLLERS = (("p+ff", "paper.toml"), ("p+ff+hinf-dob", "paper.toml"),
                          ("p+ff+hinf-dob", "tuned.toml"), ("p+ff+dob", "tuned.toml"))
#: ranges of the robustness draws (uniform); lags are factors on each joint's nominal lag
RANGES = {"plant.payload_kg": (0.0, 800.0), "plant.bulk_modulus": (0.7e9, 1.7e9),
          "plant.supply_pressure": (8e6, 12e6), "lag_factor": (0.5, 1.5),
          "load_peak_n": (0.0, 12e3), "disturbance.frequency": (0.1, 2.0)}
#: the paper-conditions grid: load frequency [Hz] x sine amplitude [N] (bias stays 6 kN)
PAPER_FREQUENCIES = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 1.5, 2.0)
PAPER_AMPLITUDES = (0.0, 3e3, 6e3, 9e3, 12e3, 15e3)
PAPER_CONTROLLERS = (("p+ff", "paper.toml"), ("p+ff+hinf-dob", "paper.toml"))


def _apply(scn: dict, values: dict) -> dict:
    out = copy.deepcopy(scn)
    for key, v in values.items():
        section, _, name = key.partition(".")
        out.setdefault(section, {})[name] = v
    return out


def robustness_draws(scn: dict, n: int, seed: int = ROBUSTNESS_SEED) -> list[dict]:
    """``n`` perturbed copies of the scenario (plant and load), seeded."""
    from ..task.scenario import scenario_params

    rng = np.random.default_rng(seed)
    base = scenario_params(scn)
    lags = {j: base.joint(j).spool_time_constant for j in JOINTS}
    out = []
    for _ in range(n):
        u = {k: float(rng.uniform(*r)) for k, r in RANGES.items() if k != "lag_factor"}
        f = rng.uniform(*RANGES["lag_factor"], size=3)
        peak = u.pop("load_peak_n")
        values = {**u, "disturbance.bias": peak / 2, "disturbance.amplitude": peak / 2}
        values.update({f"{j}.spool_time_constant": float(lags[j] * f[i]) for i, j in enumerate(JOINTS)})
        out.append(values)
    return out


def _stats(v) -> dict:
    v = np.asarray(v, dtype=float)
    ok = v[np.isfinite(v)]
    if ok.size == 0:
        return {"n": int(v.size), "p50": None, "p95": None, "max": None}
    return {"n": int(v.size), "p50": float(np.percentile(ok, 50)), "p95": float(np.percentile(ok, 95)),
            "max": float(ok.max())}


def robustness(scn: dict, n: int = 200, *, controllers=ROBUSTNESS_CONTROLLERS, seed: int = ROBUSTNESS_SEED,
               nthread: int = 0, chunk: int = 50, progress=None) -> dict:
    """Per controller label ``"kind (design)"``: the draws' max tip errors [m] (a diverged run
    counts as inf) and their ``{n, p50, p95, max, diverged}``."""
    values = robustness_draws(scn, n, seed)
    cases = [(_apply(scn, v), kind, design) for v in values for kind, design in controllers]
    runs = run_tasks(cases, nthread=nthread, chunk=chunk, keep_records=False, progress=progress)
    out = {"seed": seed, "n": n, "ranges": {k: list(r) for k, r in RANGES.items()}, "controllers": {}}
    for ci, (kind, design) in enumerate(controllers):
        mine = runs[ci :: len(controllers)]
        err = [math.inf if r.error else r.metrics["tip_error_max_m"] for r in mine]
        out["controllers"][f"{kind} ({design})"] = {**_stats(err), "diverged": sum(bool(r.error) for r in mine),
                                                   "tip_error_max_m": err}
    return out


def paper_conditions(scn: dict, *, frequencies=PAPER_FREQUENCIES, amplitudes=PAPER_AMPLITUDES,
                     controllers=PAPER_CONTROLLERS, nthread: int = 0, chunk: int = 48, progress=None) -> dict:
    """Max tip error [m] on the grid amplitude x frequency (rows: amplitudes) per controller,
    and |1 - J(jω)| of the paper-weight H∞ DOB per joint at the same frequencies."""
    from ..synthesis.design import load_design
    from ..synthesis.dob import dob_from_design

    cells = [(a, f) for a in amplitudes for f in frequencies]
    cases = [(_apply(scn, {"disturbance.amplitude": a, "disturbance.frequency": f}), kind, design)
             for kind, design in controllers for a, f in cells]
    runs = run_tasks(cases, nthread=nthread, chunk=chunk, keep_records=False, progress=progress)
    out = {"frequencies_hz": list(frequencies), "amplitudes_n": list(amplitudes),
           "bias_n": scn["disturbance"]["bias"], "controllers": {}}
    for ci, (kind, design) in enumerate(controllers):
        mine = runs[ci * len(cells) : (ci + 1) * len(cells)]
        grid = [[math.inf if r.error else r.metrics["tip_error_max_m"] for r in mine[k * len(frequencies) : (k + 1) * len(frequencies)]]
                for k in range(len(amplitudes))]
        out["controllers"][f"{kind} ({design})"] = grid
    design = load_design("paper.toml")
    w = 2 * np.pi * np.asarray(frequencies, dtype=float)
    out["one_minus_J"] = {j: [float(abs(1 - v)) for v in dob_from_design(design[j], "hinf", design.gamma_margin).J_at(w)]
                          for j in JOINTS}
    return out
