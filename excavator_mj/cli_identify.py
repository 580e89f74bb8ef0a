"""``excavator-mj identify``: double-step experiments, ARX, 2nd-order models (paper section 3.2).

Examples::

    excavator-mj identify                               # all joints -> control/identified.toml
    excavator-mj identify --joint arm --json arm.json --plots out/id
    excavator-mj identify --noise 1e-4 --seed 3 --set boom.spool_time_constant=0.05

Writes the nominal models (``--out``, TOML: per joint ``num``, ``den``, ``order``,
``fit_percent``, ``pose``), a JSON summary beside the paper's models (``--json``) and the
paper's Figs. 4, 5b and 6 per joint as PNG (``--plots``). Method: docs/identification.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import JOINTS
from .errors import UserError
from .fileio import atomic_path


def add_arguments(p) -> None:
    p.add_argument("--joint", default="all", choices=[*JOINTS, "all"], help="joint to identify (default all)")
    p.add_argument("--out", default="control/identified.toml", metavar="FILE.toml",
                   help="nominal models (default control/identified.toml; other joints' tables are kept)")
    p.add_argument("--json", metavar="FILE", help="summary: per joint max_inertia, min_inertia, nominal, paper")
    p.add_argument("--plots", metavar="DIR", help="write Figs. 4, 5b, 6 per joint as PNG into DIR")
    p.add_argument("--noise", type=float, default=0.0, metavar="RAD", help="white noise on the sampled angle [rad] (default 0)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--no-reversed", action="store_true", help="skip the reversed-order diagnostic run")
    p.add_argument("--params", metavar="FILE.toml", help="plant parameter file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="plant parameter override, e.g. boom.orifice_width=0.013")
    from .recording import add_rrd_arguments

    add_rrd_arguments(p)


def run(args) -> int:
    from .identify import Settings, run_identification
    from .overrides import parse_sets
    from .params import load_params

    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise UserError(f"--noise: must be >= 0 rad, got {args.noise}")
    params = load_params(args.params, parse_sets(args.set))
    joints = JOINTS if args.joint == "all" else (args.joint,)
    settings = Settings(noise_std=args.noise, seed=args.seed, reversed_check=not args.no_reversed)
    summary = run_identification(params, joints, settings, out_toml=args.out, json_path=args.json, plots_dir=args.plots,
                                 rrd_path=args.rrd)
    print(format_summary(summary))
    print(f"models -> {args.out}" + (f", summary -> {args.json}" if args.json else "")
          + (f", figures -> {args.plots}/" if args.plots else "") + (f", recording -> {args.rrd}" if args.rrd else ""))
    return 0


def format_summary(summary: dict) -> str:
    head = f"{'joint':7s} {'model':12s} {'ARX':>4s} {'fit %':>7s} {'b0/a1 [rad/s]':>14s} {'fast pole':>10s} {'slow pole':>10s}"
    lines = [head]
    for j, entries in summary.items():
        for name in ("max_inertia", "min_inertia", "nominal", "paper"):
            e = entries[name]
            fit = "   -   " if e["fit_percent"] is None else f"{e['fit_percent']:7.1f}"
            flag = "" if e["slow_pole_identifiable"] in (True, None) else " (unidentifiable)"
            lines.append(f"{j:7s} {name:12s} {e['arx_order']:4d} {fit} {e['integrator_gain']:14.4f} "
                         f"{e['fast_pole']:10.2f} {e['slow_pole']:10.4f}{flag}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- figures


def _save(fig, path: Path) -> None:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")


def write_plots(results, directory) -> list[Path]:
    """Per joint: ``<joint>_fig4_experiment.png`` (input/output of the estimation doublets),
    ``<joint>_fig5b_validation.png`` (plant vs ARX and 2nd-order simulation) and
    ``<joint>_fig6_bode.png`` (ARX with the hold undone, 2nd-order models, paper model)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .identify import POSES, paper_model, simulate_continuous
    from .reduction import zoh_free_response

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    style = {"max_inertia": "-", "min_inertia": ":"}
    for j, r in results.items():
        # Fig. 4: experiment input and output (solid: max inertia, dotted: min inertia)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for name in POSES:
            e = r.poses[name].est
            a1.step(e.t, e.u, style[name], where="post", label=name.replace("_", " "))
            a2.plot(e.t, np.degrees(e.y), style[name], label=name.replace("_", " "))
        a1.set_ylabel("valve command [-]")
        a2.set_ylabel(f"{j} angle [deg]")
        a2.set_xlabel("time [s]")
        a1.set_title(f"{j}: identification experiment (double step), cf. paper Fig. 4")
        a1.legend()
        for a in (a1, a2):
            a.grid(True)
        fig.tight_layout()
        _save(fig, out / f"{j}_fig4_experiment.png")
        plt.close(fig)
        written.append(out / f"{j}_fig4_experiment.png")

        # Fig. 5b: validation, plant vs ARX simulation (and the 2nd-order model)
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=False)
        for a, name in zip(axes, POSES):
            pr = r.poses[name]
            v = pr.val
            a.plot(v.t, np.degrees(v.dy), "k-", label="plant (simulator)")
            a.plot(v.t, np.degrees(pr.yhat), "C0--", label=f"ARX {r.order} (fit {pr.fit:.1f} %)")
            y2 = simulate_continuous(pr.reduced.tf, v.u, v.dt)
            a.plot(v.t, np.degrees(y2), "C3:", label=f"2nd order (fit {pr.fit2:.1f} %)")
            a.set_ylabel("angle change [deg]")
            a.set_title(f"{j}, {name.replace('_', ' ')}: validation doublet, cf. paper Fig. 5b", fontsize=10)
            a.grid(True)
            a.legend(fontsize=8)
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        _save(fig, out / f"{j}_fig5b_validation.png")
        plt.close(fig)
        written.append(out / f"{j}_fig5b_validation.png")

        # Fig. 6: Bode
        fig, (am, ap) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        dt = r.poses[POSES[0]].arx.dt
        w = np.logspace(-2, math.log10(0.95 * math.pi / dt), 400)
        for name in POSES:
            pr = r.poses[name]
            H = zoh_free_response(pr.arx.freqresp(w), w, dt)
            am.semilogx(w, 20 * np.log10(np.abs(H)), style[name], color="C0", label=f"ARX {r.order}, {name.replace('_', ' ')}")
            ap.semilogx(w, np.degrees(np.unwrap(np.angle(H))), style[name], color="C0")
        for label, model, ls, col in (("2nd order, nominal", r.nominal, "-", "C3"),
                                      ("paper eqs. 9-11", paper_model(j), "--", "k")):
            G = model.b0 / ((1j * w) ** 2 + model.a1 * 1j * w + model.a0)
            am.semilogx(w, 20 * np.log10(np.abs(G)), ls, color=col, label=label)
            ap.semilogx(w, np.degrees(np.unwrap(np.angle(G))), ls, color=col)
        lo, hi = r.nominal.band
        for a in (am, ap):
            a.axvspan(lo, hi, color="0.92", zorder=0)
            a.grid(True, which="both")
        am.set_ylabel("magnitude [dB]")
        ap.set_ylabel("phase [deg]")
        ap.set_xlabel("frequency [rad/s]")
        am.set_title(f"{j}: Bode, ARX (hold undone) vs 2nd-order model, shaded: fit band; cf. paper Fig. 6", fontsize=10)
        am.legend(fontsize=8)
        fig.tight_layout()
        _save(fig, out / f"{j}_fig6_bode.png")
        plt.close(fig)
        written.append(out / f"{j}_fig6_bode.png")
    return written
