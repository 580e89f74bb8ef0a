"""Cost of writing a Rerun recording: a 7 s open-loop run with and without ``write_rrd``.

Run: python tools/bench_recording.py [--duration 7] [--repeat 7] [--signal-rate HZ] [--png docs/img/recording.png]
     python tools/bench_recording.py --process [--duration 30] [--repeat 5] [--rrd-rate HZ ...]
Prints one JSON line.

``--process`` measures the whole process instead: ``excavator-mj simulate --doublet boom
--duration 30`` with and without ``--rrd`` (and with ``--rrd --rrd-rate HZ`` per rate given), as child
processes, repeated and interleaved; per child the CPU time (user + system, from
``resource.getrusage(RUSAGE_CHILDREN)``, every thread of the child, Rerun's encoder included)
and the wall time. Minima are the main numbers, medians are given too.

In-process mode: Each repeat times ``Simulator.run`` alone and ``run`` + ``write_rrd``
(interleaved, so load from other processes hits both alike); the minima are the main numbers
(least disturbed by other processes on a shared machine), the median ratio is given too. Wall and
CPU time (``time.process_time``, every thread: Rerun's encoder included) are both given. The
one-off ``import rerun`` is timed separately: a CLI pays it once per process, only with --rrd.

``--png FILE`` also records the same run with a tip push and renders one frame of that
recording, read back from the ``.rrd`` (side view of its 3D entities + signals), for the README.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from excavator_mj.plant.sim import Simulator  # noqa: E402


def command(t: float):
    """Boom and arm doublets, bucket step: every cylinder moves, the arm valve saturates."""
    boom = 0.6 if t < 1.5 else -0.6 if t < 3.0 else 0.0
    arm = 1.0 if 0.5 <= t < 2.0 else -0.5 if 2.0 <= t < 4.0 else 0.0
    bucket = 0.4 if t >= 4.0 else 0.0
    return (boom, arm, bucket)


def push(t: float, tip, vel):
    """A tip load for the picture: 12 kN pushing the bucket back from 4.5 s on [N]."""
    return (-12e3 if t >= 4.5 else 0.0, 0.0)


def _read(path):
    """entity path -> static components (last row), sim_time [s] and temporal columns, from the .rrd."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        e = out.setdefault(chunk.entity_path, {"static": {}, "t": None, "cols": {}})
        for i, field in enumerate(batch.schema):
            if i == 0:  # row ids
                continue
            if chunk.is_static:
                e["static"][field.name] = batch.column(i).to_pylist()[-1]
            elif field.name == "sim_time":
                e["t"] = batch.column(i).cast(pa.int64()).to_numpy() / 1e9
            else:
                e["cols"][field.name] = batch.column(i)
    return out


def _rgba(packed):
    c = int(packed)
    return ((c >> 24) & 255) / 255, ((c >> 16) & 255) / 255, ((c >> 8) & 255) / 255, (c & 255) / 255


def _stadium(p0, p1, r, n=12):
    """x-z outline of a segment p0-p1 thickened by r (a capsule seen from the side)."""
    import numpy as np

    d = np.subtract(p1, p0)
    a = math.atan2(d[1], d[0])
    cap1 = [p1 + r * np.array([math.cos(a + s), math.sin(a + s)]) for s in np.linspace(-math.pi / 2, math.pi / 2, n)]
    cap0 = [p0 + r * np.array([math.cos(a + s), math.sin(a + s)]) for s in np.linspace(math.pi / 2, 3 * math.pi / 2, n)]
    return np.array(cap1 + cap0)


def render_preview(rrd: Path, png: Path, t_frame: float) -> None:
    """One frame of a recording, from the .rrd: x-z side view of its 3D entities beside its signals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Polygon
    from scipy.spatial import ConvexHull
    from scipy.spatial.transform import Rotation

    data = _read(rrd)
    run = sorted({p.split("/")[2] for p in data if p.startswith("/runs/")})[0]
    W = f"/runs/{run}/world"

    def row(e, name, k=None):
        col = e["cols"][name]
        k = int(np.searchsorted(e["t"], t_frame, side="right") - 1) if k is None else k
        return col[k].as_py()

    def pose(body_path):
        e = data.get(body_path)
        if body_path == W or e is None:
            return Rotation.identity(), np.zeros(3)
        if e["t"] is None:
            s = e["static"]
            return Rotation.from_quat(s["Transform3D:quaternion"][0]), np.array(s["Transform3D:translation"][0])
        return Rotation.from_quat(row(e, "Transform3D:quaternion")[0]), np.array(row(e, "Transform3D:translation")[0])

    fig = plt.figure(figsize=(14, 6.4), dpi=110)
    ax = fig.add_axes([0.04, 0.09, 0.50, 0.84])
    xz = lambda p: np.asarray(p)[..., [0, 2]]  # noqa: E731
    for path in sorted(data, key=lambda p: (p.count("/"), p)):
        s = data[path]["static"]
        if not path.startswith(W + "/") or not ("Boxes3D:half_sizes" in s or "Capsules3D:lengths" in s):
            continue
        R, x = pose(path.rsplit("/", 1)[0])
        if "Boxes3D:half_sizes" in s:
            h = np.array(s["Boxes3D:half_sizes"][0])
            corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * h
            local = Rotation.from_quat(s["Boxes3D:quaternions"][0]).apply(corners) + s["Boxes3D:centers"][0]
            pts = xz(R.apply(local) + x)
            outline = pts[ConvexHull(pts).vertices]
            color = _rgba(s["Boxes3D:colors"][0])
        else:
            start = np.array(s["Capsules3D:translations"][0])
            end = start + Rotation.from_quat(s["Capsules3D:quaternions"][0]).apply([0, 0, s["Capsules3D:lengths"][0]])
            p0, p1 = xz(R.apply([start, end]) + x)
            outline = _stadium(p0, p1, s["Capsules3D:radii"][0])
            color = _rgba(s["Capsules3D:colors"][0])
        ax.add_patch(Polygon(outline, closed=True, facecolor=color, edgecolor="k", linewidth=0.4, zorder=2))
    for path in sorted(p for p in data if p.startswith(f"{W}/cylinders/")):
        e = data[path]
        radii, colors = e["static"]["LineStrips3D:radii"], e["static"]["LineStrips3D:colors"]
        for strip, r, c in zip(row(e, "LineStrips3D:strips"), radii, colors):
            p0, p1 = xz(strip)
            ax.add_patch(Polygon(_stadium(p0, p1, r), closed=True, facecolor=_rgba(c), edgecolor="k",
                                 linewidth=0.4, zorder=3))
        label = row(e, "LineStrips3D:labels")[0]
        mid = xz(row(e, "LineStrips3D:strips")[0][1])
        ax.annotate(label, mid, xytext=(6, -10), textcoords="offset points", fontsize=8, zorder=5)
    trace = data[f"{W}/tip/trace"]
    k = int(np.searchsorted(trace["t"], t_frame, side="right") - 1)
    pts = np.array([p for i in range(k + 1) for p in trace["cols"]["LineStrips3D:strips"][i].as_py()[0]])
    ax.plot(*xz(pts).T, color="tab:orange", linewidth=1.6, zorder=4, label="tip trace (to this frame)")
    force = data[f"{W}/tip/force"]
    o, v = xz(row(force, "Arrows3D:origins")[0]), xz(row(force, "Arrows3D:vectors")[0])
    if np.hypot(*v) > 0:
        ax.annotate("", o + v, o, arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2.5), zorder=6)
        ax.annotate(row(force, "Arrows3D:labels")[0], o + v, xytext=(-10, 8), textcoords="offset points",
                    color="tab:red", fontsize=9, ha="right")
    ax.set_xlim(-3.2, 10.5)
    ax.set_ylim(-2.4, 6.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"{W} at sim_time = {t_frame:.2f} s (x-z side view of the recorded 3D entities)", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)

    P = f"/runs/{run}"
    panels = [
        ("joint angles [deg]", [(f"{P}/joints/{j}/angle", -1, j, 180 / math.pi) for j in ("boom", "arm", "bucket")]),
        ("boom cylinder pressures [MPa]", [(f"{P}/cylinders/boom/pressure", 0, "p1 head", 1e-6),
                                           (f"{P}/cylinders/boom/pressure", 1, "p2 rod", 1e-6)]),
        ("arm valve [1]", [(f"{P}/cylinders/arm/spool", 0, "command", 1), (f"{P}/cylinders/arm/spool", 1, "spool", 1),
                           (f"{P}/cylinders/arm/spool", 2, "saturated", 1)]),
        ("tip force [kN]", [(f"{P}/disturbance/f_ext", 0, "f_ext x", 1e-3),
                            (f"{P}/disturbance/f_ext", 1, "f_ext z", 1e-3)]),
    ]
    for n, (title, series) in enumerate(panels):
        a = fig.add_axes([0.60, 0.09 + (3 - n) * 0.215, 0.38, 0.17])
        for path, col, name, scale in series:
            e = data[path]
            c = e["cols"]["Scalars:scalars"]
            values = np.asarray(c.flatten().to_numpy(zero_copy_only=False)).reshape(len(c), -1)[:, col] * scale
            a.plot(e["t"], values, linewidth=1.0, label=name)
        a.axvline(t_frame, color="k", linewidth=0.8, linestyle="--")
        a.set_ylabel(title, fontsize=8)
        a.tick_params(labelsize=7)
        a.legend(fontsize=7, loc="upper right", ncol=3)
        if n == len(panels) - 1:
            a.set_xlabel("sim_time [s]")
        else:
            a.set_xticklabels([])
    fig.savefig(png)
    plt.close(fig)


def _child(cmd: list[str]) -> tuple[float, float]:
    """(CPU s, wall s) of one child process run to completion (its output discarded)."""
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), wall


def process_bench(duration: float, repeat: int, rates=()) -> dict:
    """Whole-process cost: ``simulate --doublet boom`` without / with ``--rrd`` (interleaved)."""
    import os

    exe = [sys.executable, "-m", "excavator_mj"]
    base = [*exe, "simulate", "--doublet", "boom", "--duration", f"{duration:g}"]
    with tempfile.TemporaryDirectory() as tmp:
        rrd = str(Path(tmp) / "bench.rrd")
        variants = {"plain": base, "rrd": [*base, "--rrd", rrd]}
        for rate in rates:
            variants[f"rrd_rate_{rate:g}"] = [*base, "--rrd", rrd, "--rrd-rate", f"{rate:g}"]
        sizes = {}
        for name, cmd in variants.items():  # warm-up: page cache, .pyc files
            _child(cmd)
            if name != "plain":
                sizes[name] = os.path.getsize(rrd)
        cpu = {k: [] for k in variants}
        wall = {k: [] for k in variants}
        for _ in range(repeat):
            for name, cmd in variants.items():
                c, w = _child(cmd)
                cpu[name].append(c)
                wall[name].append(w)
    out = {"mode": "process", "command": " ".join(base[3:]), "duration_s": duration, "repeats": repeat}
    for name in variants:
        out[f"{name}_cpu_s"] = round(min(cpu[name]), 3)
        out[f"{name}_wall_s"] = round(min(wall[name]), 3)
        out[f"{name}_cpu_median_s"] = round(statistics.median(cpu[name]), 3)
    for name in variants:
        if name == "plain":
            continue
        out[f"{name}_ratio_cpu"] = round(min(cpu[name]) / min(cpu["plain"]), 3)
        out[f"{name}_ratio_wall"] = round(min(wall[name]) / min(wall["plain"]), 3)
        out[f"{name}_ratio_cpu_median"] = round(statistics.median(cpu[name]) / statistics.median(cpu["plain"]), 3)
        out[f"{name}_bytes"] = sizes[name]
    out["ratio_target"] = 1.2
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default 7; 30 with --process)")
    p.add_argument("--repeat", type=int, default=None, help="timed repeats of each variant (default 7; 5 with --process)")
    p.add_argument("--png", type=Path, default=None, help="also render a frame of a recorded run to this PNG")
    p.add_argument("--process", action="store_true",
                   help="time whole `excavator-mj simulate --doublet boom` processes with and without --rrd")
    p.add_argument("--rrd-rate", type=float, action="append", default=[], metavar="HZ",
                   help="with --process: also time --rrd --rrd-rate HZ (repeatable)")
    p.add_argument("--signal-rate", type=float, default=None, metavar="HZ",
                   help="in-process mode: write_rrd(..., signal_rate_hz=HZ) (default: every step)")
    args = p.parse_args(argv)
    if args.process:
        print(json.dumps(process_bench(args.duration or 30.0, args.repeat or 5, args.rrd_rate)))
        return 0
    args.duration = 7.0 if args.duration is None else args.duration
    args.repeat = 7 if args.repeat is None else args.repeat

    t0 = time.perf_counter()
    import rerun  # noqa: F401

    from excavator_mj.review.recording import write_rrd

    import_s = time.perf_counter() - t0
    sim = Simulator()
    rate = {} if args.signal_rate is None else {"signal_rate_hz": args.signal_rate}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        rec = sim.run(args.duration, command=command)  # warm-up (caches, first-call costs)
        write_rrd(path, [("open-loop", rec)], model=sim.model, info=sim.info, recording_id="bench", **rate)
        plain, recorded, writes, cpu_plain, cpu_recorded, cpu_writes = [], [], [], [], [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            sim.run(args.duration, command=command)
            plain.append(time.perf_counter() - t0)
            cpu_plain.append(time.process_time() - c0)
            t0, c0 = time.perf_counter(), time.process_time()
            rec = sim.run(args.duration, command=command)
            t1, c1 = time.perf_counter(), time.process_time()
            write_rrd(path, [("open-loop", rec)], model=sim.model, info=sim.info, recording_id="bench", **rate)
            t2, c2 = time.perf_counter(), time.process_time()
            recorded.append(t2 - t0)
            writes.append(t2 - t1)
            cpu_recorded.append(c2 - c0)
            cpu_writes.append(c2 - c1)
        size = path.stat().st_size
        if args.png is not None:
            pic = sim.run(args.duration, command=command, f_ext=push)
            write_rrd(path, [("open-loop", pic)], model=sim.model, info=sim.info, recording_id="picture",
                      scenario_text="bench_recording.py: boom/arm doublets, bucket step, 12 kN tip push from 4.5 s")
            args.png.parent.mkdir(parents=True, exist_ok=True)
            render_preview(path, args.png, t_frame=min(5.5, args.duration))
    print(json.dumps({
        "duration_s": args.duration,
        "samples": rec.n_samples,
        "dt_s": sim.dt,
        "repeats": args.repeat,
        "run_s": round(min(plain), 4),
        "run_and_write_s": round(min(recorded), 4),
        "write_s": round(min(writes), 4),
        "ratio": round(min(recorded) / min(plain), 3),
        "ratio_median": round(statistics.median(recorded) / statistics.median(plain), 3),
        "run_cpu_s": round(min(cpu_plain), 4),
        "run_and_write_cpu_s": round(min(cpu_recorded), 4),
        "write_cpu_s": round(min(cpu_writes), 4),
        "ratio_cpu": round(min(cpu_recorded) / min(cpu_plain), 3),
        "ratio_target": 1.2,
        "rrd_bytes": size,
        "signal_rate_hz": args.signal_rate,
        "rerun_import_s": round(import_s, 3),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
