"""Figures and report text of reproduce's two studies (``excavator_mj.studies.studies``): the
robustness CDF with each DOB's eq. 20 index beside its p95, and the paper-conditions heat map
(load frequency x amplitude) with the 5 cm contour and the DOB's |1 - J(jω)|."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import JOINTS
from ..fileio import atomic_path

CLAIM_M = 0.05  # the paper: with the DOB the error stays within about 5 cm


def _save(fig, path: Path) -> Path:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return path


def robustness_figure(study: dict, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 5))
    for lab, c in study["controllers"].items():
        v = np.sort(np.asarray([e for e in c["tip_error_max_m"] if math.isfinite(e)])) * 100
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / c["n"], where="post", label=f"{lab}: p95 {100 * c['p95']:.2f} cm")
    ax.axvline(100 * CLAIM_M, color="0.5", ls=":", label="5 cm (the paper's claim)")
    ax.set_xlabel("max tip error of a run [cm]")
    ax.set_ylabel("fraction of runs ≤ x (diverged runs never count)")
    ax.set_title(f"Robustness: {study['n']} Monte-Carlo plants and loads per controller (seed {study['seed']}; in-sample for tuned.toml)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    _save(fig, Path(path))
    plt.close(fig)
    return Path(path)


def paper_conditions_figure(study: dict, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.asarray(study["frequencies_hz"])
    a = np.asarray(study["amplitudes_n"]) / 1e3
    labs = list(study["controllers"])
    fig, axes = plt.subplots(1, len(labs) + 1, figsize=(5.2 * (len(labs) + 1), 4.8))
    vmax = max(np.nanmax(np.where(np.isfinite(g), g, np.nan)) for g in study["controllers"].values()) * 100
    for ax, lab in zip(axes, labs):
        M = np.asarray(study["controllers"][lab], dtype=float) * 100
        im = ax.pcolormesh(np.arange(len(f) + 1), np.arange(len(a) + 1), np.where(np.isfinite(M), M, np.nan),
                           cmap="viridis", vmin=0, vmax=vmax, shading="flat")
        if np.nanmin(M) < 100 * CLAIM_M < np.nanmax(M):
            ax.contour(np.arange(len(f)) + 0.5, np.arange(len(a)) + 0.5, M, levels=[100 * CLAIM_M], colors="w", linewidths=2)
        ax.set_xticks(np.arange(len(f)) + 0.5, [f"{x:g}" for x in f], fontsize=8)
        ax.set_yticks(np.arange(len(a)) + 0.5, [f"{x:g}" for x in a], fontsize=8)
        ax.set_xlabel("load frequency [Hz]")
        ax.set_ylabel(f"sine amplitude [kN] (bias {study['bias_n'] / 1e3:g} kN)")
        ax.set_title(lab, fontsize=10)
        fig.colorbar(im, ax=ax, label="max tip error [cm] (white: 5 cm)")
    ax = axes[-1]
    for j in JOINTS:
        ax.semilogx(f, 20 * np.log10(np.asarray(study["one_minus_J"][j])), "o-", label=j)
    ax.set_xlabel("load frequency [Hz]")
    ax.set_ylabel("|1 − J(j2πf)| [dB] (disturbance left by the DOB)")
    ax.set_title("paper-weight H∞ DOB")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle("The paper's conditions: for which harmonic loads does the ≤ 5 cm claim hold?")
    fig.tight_layout()
    _save(fig, Path(path))
    plt.close(fig)
    return Path(path)


def _cm(x) -> str:
    return "diverged" if x is None or not math.isfinite(x) else f"{100 * x:.2f}"


def robustness_markdown(study: dict, rs_index: dict | None = None) -> str:
    """Report section; ``rs_index``: label -> {joint: eq. 20 index} of each DOB."""
    r = study["ranges"]
    lines = [f"## Robustness study: {study['n']} Monte-Carlo plants and loads per controller", "",
             f"Seed {study['seed']}; its draws were never tuned on, but not held out: tuned.toml was tuned on the nominal "
             "task and on oil and payload variants inside these ranges (its train split, docs/benchmark.md; the benchmark's "
             "test splits are the held-out numbers). "
             f"Uniform draws: payload {r['plant.payload_kg'][0]:g}–{r['plant.payload_kg'][1]:g} kg, bulk modulus "
             f"{r['plant.bulk_modulus'][0] / 1e9:g}–{r['plant.bulk_modulus'][1] / 1e9:g} GPa, supply "
             f"{r['plant.supply_pressure'][0] / 1e6:g}–{r['plant.supply_pressure'][1] / 1e6:g} MPa, each joint's spool lag × "
             f"{r['lag_factor'][0]:g}–{r['lag_factor'][1]:g}, load peak {r['load_peak_n'][0] / 1e3:g}–{r['load_peak_n'][1] / 1e3:g} kN "
             f"(half bias, half sine) at {r['disturbance.frequency'][0]:g}–{r['disturbance.frequency'][1]:g} Hz.", "",
             "| controller | runs | diverged | p50 [cm] | p95 [cm] | max [cm] | RS index eq. 20 (boom / arm / bucket) |",
             "|---|---|---|---|---|---|---|"]
    for lab, c in study["controllers"].items():
        idx = (rs_index or {}).get(lab)
        idx_s = " / ".join(f"{idx[j]:.2f}" for j in JOINTS) if idx else "–"
        lines.append(f"| {lab} | {c['n']} | {c['diverged']} | {_cm(c['p50'])} | {_cm(c['p95'])} | {_cm(c['max'])} | {idx_s} |")
    if rs_index:
        dobs = [(lab, max(v.values()), study["controllers"][lab]["p95"]) for lab, v in rs_index.items()
                if lab in study["controllers"] and study["controllers"][lab]["p95"] is not None]
        if len(dobs) >= 2:
            by_idx = [lab for lab, _, _ in sorted(dobs, key=lambda x: x[1])]
            by_p95 = [lab for lab, _, _ in sorted(dobs, key=lambda x: x[2])]
            verdict = "ranks the DOBs as the measured p95 does" if by_idx == by_p95 else \
                "does not rank the DOBs as the measured p95 does"
            lines += ["", f"The robust-stability index (largest over the joints; smaller is more robust) {verdict}: "
                      f"by index {', '.join(by_idx)}; by p95 {', '.join(by_p95)}. The index bounds coprime-factor "
                      "perturbations of the linear model; the p95 measures tracking under load on the nonlinear plant, "
                      "so agreement is not guaranteed."]
    lines += ["", "![robustness CDF](robustness_cdf.png)", ""]
    return "\n".join(lines)


def paper_conditions_markdown(study: dict) -> str:
    f, a = study["frequencies_hz"], study["amplitudes_n"]
    lines = [f"## The paper's conditions: load frequency × amplitude (bias {study['bias_n'] / 1e3:g} kN)", "",
             "The paper does not give its load. Max tip error [cm] per cell; **bold**: within the paper's 5 cm.", ""]
    for lab, grid in study["controllers"].items():
        lines += [f"**{lab}**", "", "| amplitude [kN] \\ f [Hz] | " + " | ".join(f"{x:g}" for x in f) + " |",
                  "|---|" + "---|" * len(f)]
        for amp, row in zip(a, grid):
            cells = [(f"**{_cm(v)}**" if v is not None and math.isfinite(v) and v <= CLAIM_M else _cm(v)) for v in row]
            lines.append(f"| {amp / 1e3:g} | " + " | ".join(cells) + " |")
        ok = sum(1 for row in grid for v in row if v is not None and math.isfinite(v) and v <= CLAIM_M)
        where = []
        for k, freq in enumerate(f):
            amps = [amp for amp, row in zip(a, grid) if row[k] is not None and math.isfinite(row[k]) and row[k] <= CLAIM_M]
            if amps:
                where.append(f"{freq:g} Hz: {', '.join(f'{x / 1e3:g}' for x in amps)} kN")
        lines += ["", f"{ok} of {len(f) * len(a)} cells within 5 cm" + (f" ({'; '.join(where)})." if where else "."), ""]
    lines += ["|1 − J(j2πf)| of the paper-weight H∞ DOB (1 = no attenuation):", "",
              "| joint | " + " | ".join(f"{x:g} Hz" for x in f) + " |", "|---|" + "---|" * len(f)]
    for j in JOINTS:
        lines.append(f"| {j} | " + " | ".join(f"{v:.3f}" for v in study["one_minus_J"][j]) + " |")
    lines += ["", "![paper conditions](paper_conditions.png)", ""]
    return "\n".join(lines)
