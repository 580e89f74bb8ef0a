"""Figures and the report section of the digging study (``studies.dig_study``; docs/soil.md).

``dig_figures(study, out_dir)`` writes

* ``fig_dig_tip_path.png``: per soil, the terrain before (shaded) and after the best DOB's and
  P + FF's cycles, and every run's tip path over it (the reference dashed);
* ``fig_dig_soil_force.png``: per soil, the soil force on the tip, x and z, over time;
* ``fig_dig_tip_error.png``: per soil, |tip - reference| (>= 0) over time, the drag phase shaded.

``study`` is ``run_dig_study``'s result, or ``{"runs": {soil: [TaskRun, ...]}}`` (a single
run: ``runs_study({soil: [run]})``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import _LEGEND, _plt, _reference_style, _save

FIGURES = ("fig_dig_tip_path.png", "fig_dig_soil_force.png", "fig_dig_tip_error.png")
_COLOURS = {"p": "tab:red", "p+ff": "tab:orange", "p+ff+dob": "tab:green", "p+ff+hinf-dob": "tab:blue"}


def runs_study(runs_by_soil: dict) -> dict:
    return {"runs": dict(runs_by_soil)}


def _soil_of(runs) -> str:
    scn = (runs[0].record.meta.get("scenario") or {}) if runs else {}
    return str((scn.get("soil") or {}).get("preset", "soil"))


def _best(runs):
    dobs = [r for r in runs if "dob" in r.kind and not r.error]
    return min(dobs, key=lambda r: r.metrics["drag_tip_error_max_m"]) if dobs else None


def _styles(runs) -> list[dict]:
    best = _best(runs)
    out = []
    for k, r in enumerate(runs):
        strong = r is best or r.kind in ("p", "p+ff") or len(runs) == 1
        out.append(dict(color=_COLOURS.get(r.kind, f"C{k % 10}"), lw=1.7 if strong else 1.0,
                        alpha=1.0 if strong else 0.6, zorder=4 if strong else 2,
                        label=r.label + (" (best DOB)" if r is best and len(runs) > 1 else "")))
    return out


def dig_figures(study: dict, out_dir) -> list[Path]:
    plt = _plt()
    out = Path(out_dir)
    soils = list(study["runs"])
    written = []
    n = len(soils)

    fig, axes = plt.subplots(n, 1, figsize=(10, 4.2 * n), squeeze=False, layout="constrained")  # no title under a label
    for ax, soil in zip(axes[:, 0], soils):
        runs = study["runs"][soil]
        ref = runs[0].reference
        terrain = runs[0].dig.terrain
        x = terrain.x
        lo = min(float(terrain.h_initial.min()), float(ref.tip[:, 1].min())) - 0.3
        best = _best(runs)
        shown = best or runs[0]
        after = shown.dig.terrain.h
        ax.fill_between(x, lo, np.minimum(after, terrain.h_initial), color="burlywood", alpha=0.6, lw=0,
                        label=f"ground after ({shown.label})")
        ax.fill_between(x, after, terrain.h_initial, where=after < terrain.h_initial, color="wheat", hatch="///",
                        edgecolor="sienna", lw=0.5, zorder=1,
                        label=f"soil cut into the bucket ({shown.dig.fill_volume:.2f} m³)")
        ax.plot(x, terrain.h_initial, color="saddlebrown", lw=1.0, ls="--", zorder=3, label="surface before")
        # the surfaces after lie where the tip passed: drawn over the tip paths to stay visible
        ax.plot(x, after, color="black", lw=1.4, ls="-", alpha=0.8, zorder=5, label=f"surface after: {shown.label}")
        for r in runs:
            if r is not shown and (r.kind == "p+ff"):
                ax.plot(x, r.dig.terrain.h, color="magenta", lw=1.4, ls=":", zorder=5,
                        label=f"surface after: {r.label}")
        for r, st in zip(runs, _styles(runs)):
            ax.plot(r.record["tip"][:, 0], r.record["tip"][:, 1], **st)
        ax.plot(ref.tip[:, 0], ref.tip[:, 1], **_reference_style(label="reference"))
        x0, x1 = float(ref.tip[:, 0].min()) - 0.5, float(ref.tip[:, 0].max()) + 0.5
        ax.set_xlim(x0, x1)
        ax.set_ylim(lo, max(float(terrain.h_initial.max()), float(ref.tip[:, 1].max())) + 0.3)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m] (forward from the boom foot pin)")
        ax.set_ylabel("z [m] (up)")
        ax.set_title(f"dig cycle in {soil}: bucket tip path over the terrain (the tip moves toward the machine, -x)")
        ax.legend(**_LEGEND)
        ax.grid(True, alpha=0.3)
    path = out / FIGURES[0]
    _save(fig, path)
    written.append(path)

    fig, axes = plt.subplots(n, 2, figsize=(12, 3.4 * n), squeeze=False, sharex=True)
    for (ax_x, ax_z), soil in zip(axes, soils):
        runs = study["runs"][soil]
        for r, st in zip(runs, _styles(runs)):
            f = r.record["f_soil"]
            ax_x.plot(r.record["t"], f[:, 0] / 1e3, **st)
            ax_z.plot(r.record["t"], f[:, 1] / 1e3, **{**st, "label": None})
        _shade(ax_x, runs[0].reference)
        _shade(ax_z, runs[0].reference)
        ax_x.set_ylabel(f"{soil}: soil force x [kN]\n(+: forward, away from the machine)", fontsize=8)
        ax_z.set_ylabel(f"{soil}: soil force z [kN]\n(+: up)", fontsize=8)
        ax_z.legend(*ax_x.get_legend_handles_labels(), **_LEGEND)
        for ax in (ax_x, ax_z):
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s] (drag phase shaded)")
    fig.suptitle("soil force on the bucket tip (the fundamental earthmoving equation, docs/soil.md)")
    path = out / FIGURES[1]
    _save(fig, path)
    written.append(path)

    fig, axes = plt.subplots(n, 1, figsize=(10, 3.4 * n), squeeze=False, sharex=True)
    for ax, soil in zip(axes[:, 0], soils):
        runs = study["runs"][soil]
        for r, st in zip(runs, _styles(runs)):
            t = r.record["t"]
            err = np.linalg.norm(r.record["tip"] - r.reference.tip_at(t), axis=1)
            ax.plot(t, err * 100, **{**st, "label": f"{st['label']} (drag max "
                                                    f"{r.metrics['drag_tip_error_max_m'] * 100:.2f} cm)"})
        _shade(ax, runs[0].reference)
        ax.axhline(2.0, color="r", lw=1, ls=":", alpha=0.8, label="target in the drag: 2 cm")
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel(f"{soil}: tip error\n|tip − reference| [cm] (≥ 0)", fontsize=8)
        ax.legend(**_LEGEND)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s] (drag phase shaded)")
    fig.suptitle("tip error on the dig cycle")
    path = out / FIGURES[2]
    _save(fig, path)
    written.append(path)
    return written


def _shade(ax, reference) -> None:
    phases = getattr(reference, "phases", None) or {}
    if "drag" in phases:
        ax.axvspan(*phases["drag"], color="0.85", alpha=0.5, zorder=0)


def dig_markdown(study: dict) -> str:
    """The report's digging section: per soil and controller the drag and cycle tip errors, the
    fill, the soil force, the supply energy, the peak pressure and the real-time factor."""
    lines = ["## Digging (issue 12: the dig cycle through soil, scenarios/dig.toml)", "",
             "Every controller on the dig cycle (approach, penetrate, drag at a constant bucket angle, curl, lift; "
             "docs/soil.md), the soil force from the fundamental earthmoving equation on a terrain the bucket cuts, "
             "the fill's mass on the bucket as it fills. Tip error = |tip − reference| (≥ 0); the drag error is its "
             "maximum over the drag phase. The runs are members of one batch (the batch engine digs: each its own "
             "terrain, fill and bucket mass, the numbers of its single run); real-time factor: simulated time over "
             "the run's share of the batch's wall time.", ""]
    m = study.get("metrics") or {}
    for soil, runs in study["runs"].items():
        lines += [f"### {soil}", "",
                  "| controller | drag tip error max [cm] | cycle max [cm] | fill [m³] | fill [kg] | soil force mean / max [kN] "
                  "| supply energy [kJ] | peak pressure [MPa] | real-time factor (CPU) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in runs:
            x = r.metrics
            if r.error:
                lines.append(f"| {r.label} | failed: {r.error} | | | | | | | |")
                continue
            lines.append(f"| {r.label} | {x['drag_tip_error_max_m'] * 100:.2f} | {x['tip_error_max_m'] * 100:.2f} | "
                         f"{x['fill_volume_m3']:.3f} | {x['fill_mass_kg']:.0f} | {x['soil_force_mean_n'] / 1e3:.1f} / "
                         f"{x['soil_force_max_n'] / 1e3:.1f} | {x['supply_energy_j'] / 1e3:.0f} | "
                         f"{x['max_pressure_pa'] / 1e6:.2f} | {x.get('real_time_factor_cpu', float('nan')):.0f}× |")
        s = (m.get("per_soil") or {}).get(soil, {})
        if "best_dob_over_p_ff" in s:
            lines += ["", f"Best DOB ({s['best_dob']}): {s['best_dob_drag_tip_error_max_m'] * 100:.2f} cm in the drag, "
                          f"{s['best_dob_over_p_ff']:.2f} × P + FF's {s['p_ff_drag_tip_error_max_m'] * 100:.2f} cm "
                          f"(target ≤ 2 cm and < ½: {'met' if s['target_met'] else 'NOT met'})."]
        lines.append("")
    lines += ["![tip path over the terrain](fig_dig_tip_path.png)", "", "![soil force](fig_dig_soil_force.png)", "",
              "![tip error on the dig cycle](fig_dig_tip_error.png)", ""]
    return "\n".join(lines)


SOIL_STUDY_FIGURE = "fig_soil_study.png"
#: (metric, axis label, scale) of the soil study's panels
_SOIL_PANELS = (("drag_tip_error_max_m", "drag-phase tip error max [cm]", 100.0),
                ("fill_volume_m3", "fill [m³, bank]", 1.0),
                ("supply_energy_j", "supply energy of the cycle [kJ]", 1e-3))


def soil_study_figure(study: dict, out_dir) -> Path:
    """``fig_soil_study.png``: per controller the empirical CDF over the study's draws of the
    drag-phase tip error, the fill and the supply energy (``studies.dig_study.run_soil_study``)."""
    plt = _plt()
    m = study["metrics"]
    kinds = m["kinds"]
    fig, axes = plt.subplots(1, len(_SOIL_PANELS), figsize=(13, 4.0), constrained_layout=True)
    for ax, (key, label, scale) in zip(axes, _SOIL_PANELS):
        for j, kind in enumerate(kinds):
            v = np.sort([r[j].metrics[key] * scale for r in study["runs"] if not r[j].error])
            if not v.size:
                continue
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=_COLOURS.get(kind), label=kind)
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of draws")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"Soil study on the 20 t machine: {m['n_per_kind']} dig cycles per controller "
                 f"({m['scenario']}, {m['design']}), seeded soils and terrains")
    out = Path(out_dir) / SOIL_STUDY_FIGURE
    _save(fig, out)
    return out


def soil_study_markdown(study: dict) -> str:
    """The report's soil-study section: the draws' ranges and p50 / p95 / max per controller."""
    m = study["metrics"]
    r = m["soil_ranges"]
    t = m["terrain_ranges"]
    lines = ["## Soil study (issue 20 item 5: the dig cycle over drawn soils on the 20 t machine)", "",
             f"{m['n_per_kind']} dig cycles per controller on `--params machine` ({m['scenario']}, the machine's own "
             f"design {m['design']}), each a seeded draw (seed {m['seed']}) of the soil — cohesion "
             f"{r['cohesion'][0] / 1e3:g}–{r['cohesion'][1] / 1e3:g} kPa, friction angle {r['friction_angle_deg'][0]:g}–"
             f"{r['friction_angle_deg'][1]:g}°, density {r['density'][0]:g}–{r['density'][1]:g} kg/m³ (the presets' "
             f"envelope; δ = {m['tool_friction_ratio']:g} φ, c_a = {m['adhesion_ratio'][0]:g}–{m['adhesion_ratio'][1]:g} c)"
             f" — and of the terrain (surface {t['height'][0]:g} to {t['height'][1]:g} m, slope {t['slope_deg'][0]:g} to "
             f"{t['slope_deg'][1]:g}°); the same draws for every controller, all on the batch engine "
             f"({m['wall_time_s']:.1f} s wall, {m['cpu_time_s']:.1f} s CPU). p50 / p95 / max over the draws:", "",
             "| controller | drag tip error [cm] | fill [m³] | fill [kg] | supply energy [kJ] | soil force max [kN] "
             "| valve saturation [%] |", "|---|---|---|---|---|---|---|"]

    def f(x, scale, fmt):
        return " / ".join(format(x[k] * scale, fmt) if x[k] is not None else "–" for k in ("p50", "p95", "max"))

    for kind, per in m["per_kind"].items():
        lines.append(f"| {kind} | {f(per['drag_tip_error_max_m'], 100, '.2f')} | {f(per['fill_volume_m3'], 1, '.3f')} | "
                     f"{f(per['fill_mass_kg'], 1, '.0f')} | {f(per['supply_energy_j'], 1e-3, '.0f')} | "
                     f"{f(per['soil_force_max_n'], 1e-3, '.1f')} | {f(per['valve_saturation_fraction'], 100, '.1f')} |")
    if m["failed"]:
        lines += ["", f"{len(m['failed'])} runs stopped early (first: draw {m['failed'][0]['draw']}, "
                      f"{m['failed'][0]['kind']}: {m['failed'][0]['error']})."]
    lines += ["", f"![soil study]({SOIL_STUDY_FIGURE})", ""]
    return "\n".join(lines)


__all__ = ["FIGURES", "SOIL_STUDY_FIGURE", "dig_figures", "dig_markdown", "runs_study", "soil_study_figure",
           "soil_study_markdown"]
