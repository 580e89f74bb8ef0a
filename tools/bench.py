"""Benchmark, side by side in one run: MuJoCo's own limit against the closed loop, single and batch.

Measured on the paper task (scenarios/paper.toml: straight line, P+FF+H-inf DOB with the
tuned design, 6 kN + 6 kN at 0.5 Hz), over its first ``--duration`` seconds:

* ``bare_limit_per_s`` (the baseline, issue 21 item 1): the C-level limit of this model and
  motion, a compiled (numba) loop calling MuJoCo's ``mj_step1`` / ``mj_step2`` on one ``MjData``
  with no plant work at all, only the task's recorded cylinder forces and tip load written to
  ``ctrl`` / ``xfrc_applied`` before each step (the loop of ``plant/batch_loop.py`` without its
  kernels); ``bare_rollout_per_s`` the same motion through ``mujoco.rollout`` (C++, the inputs
  as ``mjSTATE_CTRL | mjSTATE_XFRC_APPLIED`` controls, its state written out every step), a
  cross-check of the limit;
* ``bare_limit_N_per_s`` (N the largest batch size): the same limit loop over N ``MjData`` in
  ``--threads`` contiguous shards, one thread each (the batch engine's layout), CPU time of all
  threads: MuJoCo's own stepping at the batch's size and threads (``limit_n_over_limit``: its
  rate over the one-thread limit; ``batch_same_n_limit_ratio``: the batch closed loop over it);
* ``bare_mj_step``: ``mj_step`` from a Python loop replaying the same motion;
* ``bare_batch_step``: ``mujoco.batch.Batch.step`` of N = 256 copies replaying it (one run: the
  former reference, kept for ``batch_ratio``);
* ``single_closed_loop``: ``Simulator.run`` with controller, hydraulics, load and record;
* ``batch_closed_loop_N``: ``BatchSimulator.run`` of N identical closed loops, N = 1, 16, 256,
  with the full record (49 columns); best of ``--repeat`` like the others (N = 256: of at
  most 2), and ``..._first_run_per_s`` for the first run of each size, whose record memory is
  fresh;
* the machines, P + FF of the paper design on the paper path: single closed loops
  (``machine_single_closed_loop_per_s``: the paper's attachment on the machine circuit, preset
  ``paper_circuit``; ``machine20t_...``: the 20 t machine, preset ``machine``, + bucket linkage
  and rocking base, same circuit; the keys keep the presets' names of when they were made) and
  batches of ``--machine-n`` (``machine_batch_per_s``, ``machine20t_batch_per_s``) beside the
  paper plant's batch under the same controller (``paper_pff_batch_per_s``).

MuJoCo's built-in profiler is off in every part (``model.mujoco_profiler_off``: the package turns
it off when it loads its model, before the bare runs). Rates are plant-steps per second of CPU
time (the machine is shared; wall time beside it, ``..._wall_per_s``). CPU time counts every
thread of the process, so a rate per CPU-second is a rate per core, comparable between one
thread and several; the single-run parts are measured before any MuJoCo batch (whose worker
threads would be counted) exists. ``load_before`` / ``load_after``: the 1-minute load average.

Where a plant-step's time goes, under P + FF (``paper_``, ``machine_``, ``machine20t_`` +
``mujoco_us_per_step`` / ``hydraulics_us_per_step``): the run's recorded actuator forces and tip
load replayed through the limit's loop on the plant's own model (MuJoCo alone: the 20 t machine's
linkage constraint and base), and ``kernel.hydraulics_step`` alone on its recorded commands and
cylinder lengths (the circuit: pumps, pilot stage, soft oil, leakage); CPU time, best of 5. The
rest of a batch plant-step (``..._batch_us_per_step`` less the two) is the controller, seal
friction, record row and the loop's gather and scatter.

Ratios to the limit (``..._limit_ratio`` = rate / ``bare_limit_per_s``):
``single_closed_loop_limit_ratio`` (``Simulator.run``'s Python loop: a user's callable controller or
load), ``single_compiled_limit_ratio`` (the single run as ``run_task`` and ``simulate`` take it for our
controllers and tabulated loads: the compiled loop with one member, ``batch_closed_loop_1_per_s``),
``batch_limit_ratio`` (N = 256), ``machine_limit_ratio``
and ``machine20t_limit_ratio`` (the machines' batches). Cost ratios of a plant-step in the
batch under P + FF: ``machine_over_paper_batch_cost``, ``machine20t_over_paper_batch_cost``.
Kept from before: ``single_closed_loop_ratio`` (single run / bare Python ``mj_step``),
``batch_ratio`` (batch at the largest N / bare ``Batch.step``), ``machine20t_over_machine_cost``,
``machine20t_over_paper_cost`` (single runs). ``batch_dig_ratio`` (``_wall``): the batch engine
digging (``batch_dig_N_per_s``: N = ``--dig-n`` plants of scenarios/dig.toml's whole 12.5 s cycle in
loam, tuned H-inf DOB, each its own terrain, fill and bucket mass) over the paper task's batch at that
N (issue 20 item 4's target: >= 0.5). ``dig_single_real_time_factor_cpu``: the same cycle as one run
as ``run_task`` runs it (the compiled loop with one dig member; 30x on the Python loop before), simulated over CPU seconds (target >= 20). ``vector_env_ratio`` (``_wall``): the Gymnasium
vector env's plant-step rate at the largest N (``vector_env_N_per_s``: ``excavator_mj/Track-v0``,
20 ms actions, the same seconds; needs the ``[rl]`` extra, else absent) over the batch closed
loop's at that N. ``bench_cpu_s`` / ``bench_wall_s``: the whole
benchmark's own time, import and compilation included.
Run: python tools/bench.py [--duration 2] [--repeat 3] [--threads 0] [--machine-n 16]
"""

import argparse
import gc
import json
import os
import time
from pathlib import Path

_T0 = (time.process_time(), time.perf_counter())

# as the CLI: one BLAS thread (an idle OpenBLAS worker would spin and be counted as CPU time)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import mujoco  # noqa: E402
import mujoco.batch  # noqa: E402
import mujoco.rollout  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402

from excavator_mj.plant import batch_loop as bl  # noqa: E402
from excavator_mj.plant import kernel as kn  # noqa: E402
from excavator_mj.plant.batch import BatchSimulator  # noqa: E402
from excavator_mj.plant.sim import Simulator  # noqa: E402
from excavator_mj.synthesis.controllers import make_controller  # noqa: E402
from excavator_mj.synthesis.design import load_design  # noqa: E402
from excavator_mj.task import runner  # noqa: E402
from excavator_mj.task.kinds import build_dig_load  # noqa: E402
from excavator_mj.task.scenario import load_scenario, machine_scenario, scenario_params  # noqa: E402


@numba.njit(cache=True, nogil=True)
def bare_steps(mptr, dptr, ctrl_ad, xfrc_ad, forces, fext):
    """The limit: every simulation's ``mj_step1`` / ``mj_step2`` with the recorded inputs
    written to its ``ctrl[:3]`` and its bucket's ``xfrc_applied`` (force x, z) before each step
    (the compiled batch loop's order, none of its plant work)."""
    for i in range(forces.shape[0]):
        for s in range(mptr.shape[0]):
            c = bl._f64(ctrl_ad[s])
            for k in range(3):
                c[k] = forces[i, k]
            x = bl._f64(xfrc_ad[s])
            x[0] = fext[i, 0]
            x[2] = fext[i, 1]
            bl._mj_step1(mptr[s], dptr[s])
            bl._mj_step2(mptr[s], dptr[s])
    return 0


@numba.njit(cache=True, nogil=True)
def hydraulics_replay(cmds, lengths, state, cyl, simc, status, out, cmd, h):
    """The hydraulics kernel alone (``kernel.hydraulics_step``) on a run's recorded valve commands
    and cylinder lengths, one plant: the same calls and the same states as in that run."""
    for i in range(cmds.shape[0]):
        for k in range(3):
            cmd[0, k] = cmds[i, k]
            h[0, k] = lengths[i, k]
        kn.hydraulics_step(cmd, h, state, cyl, simc, status, out)
    return status[0]


def split_costs(sim, rec, q0, repeat=5):
    """(MuJoCo, hydraulics) CPU microseconds per plant-step of one run ``rec`` on ``sim``: its
    recorded actuator forces and tip load replayed through ``bare_steps`` on the plant's own model
    (MuJoCo's part, none of the plant work; the seal friction's Stribeck part is not in the
    replayed forces, so the motion is the run's to about that), and ``hydraulics_replay`` on its
    recorded commands and lengths; best of ``repeat``."""
    m, info, hyd = sim.model, sim.info, sim.hydraulics
    forces = np.ascontiguousarray(rec["force"] + sim.params.plant.viscous_friction * rec["hd"])
    fext = np.ascontiguousarray(rec["f_ext"])
    cmds, lengths = np.ascontiguousarray(rec["command"]), np.ascontiguousarray(rec["h"])
    best_mj = best_hyd = float("inf")
    for _ in range(repeat):
        sim.set_state(q0)
        d = mujoco.MjData(m)
        d.qpos[:] = sim.data.qpos
        mujoco.mj_forward(m, d)
        mptr, dptr = np.array([m._address], dtype=np.int64), np.array([d._address], dtype=np.int64)
        ctrl_ad = np.array([d.ctrl.ctypes.data], dtype=np.int64)
        xfrc_ad = np.array([d.xfrc_applied[info.bucket_body].ctypes.data], dtype=np.int64)
        c0 = time.process_time()
        bare_steps(mptr, dptr, ctrl_ad, xfrc_ad, forces, fext)
        best_mj = min(best_mj, time.process_time() - c0)
        hyd.reset(lengths[0].tolist(), rec["force"][0].tolist())
        state, status = hyd.state.copy(), np.zeros(1, dtype=np.int64)
        scratch = [np.zeros((1, 3)) for _ in range(3)]
        c0 = time.process_time()
        code = hydraulics_replay(cmds, lengths, state, hyd.cyl, hyd.simc, status, *scratch)
        best_hyd = min(best_hyd, time.process_time() - c0)
        assert code == 0, kn.status_message(int(code))
    n = len(forces)
    return round(1e6 * best_mj / n, 2), round(1e6 * best_hyd / n, 2)


_SECTIONS: dict = {}
_LAST = [time.perf_counter()]


def section(name):
    """Wall time since the last mark, kept under ``name`` (the bench's own budget, ``sections_s``)."""
    now = time.perf_counter()
    _SECTIONS[name] = round(now - _LAST[0], 2)
    _LAST[0] = now


def timed(fn, repeat):
    """Best (cpu, wall) seconds of ``repeat`` calls."""
    best_cpu = best_wall = float("inf")
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        best_cpu = min(best_cpu, time.process_time() - c0)
        best_wall = min(best_wall, time.perf_counter() - w0)
    return best_cpu, best_wall


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of the task per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="batch threads (0: all CPUs)")
    ap.add_argument("--sizes", default="1,16,256", help="batch sizes N")
    ap.add_argument("--machine-n", type=int, default=16, help="batch size of the machines' (and paper P + FF) batches")
    ap.add_argument("--dig-n", type=int, default=16, help="batch size of the dig cycle's batch (one of --sizes)")
    a = ap.parse_args()
    sizes = [int(s) for s in a.sizes.split(",")]
    nthread = a.threads or os.cpu_count()
    scn = load_scenario(None, {})
    des = load_design("tuned.toml")

    def parts():
        sim = Simulator(scenario_params(scn))
        ref = runner.build_reference(scn, sim, des.period)
        ctl = make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period)
        return sim, ref, ctl, runner.build_load(scn, ref, sim.dt)

    sim, ref, ctl, load = parts()
    rec = sim.run(a.duration, q0=ref.theta[0], controller=ctl, f_ext=load)
    steps = rec.n_samples - 1
    # the task's motion as actuator inputs: pressure forces (force + D hd) and the tip wrench
    forces = np.ascontiguousarray(rec["force"] + sim.params.plant.viscous_friction * rec["hd"])
    fext = np.ascontiguousarray(rec["f_ext"])
    m = sim.model
    info = sim.info
    section("import_and_setup")
    out = {"duration_s": a.duration, "dt_s": sim.dt, "steps": steps, "threads": nthread,
           "load_before": round(os.getloadavg()[0], 2)}

    def start_data():
        d = mujoco.MjData(m)
        d.qpos[:3] = ref.theta[0]
        mujoco.mj_forward(m, d)
        return d

    # -- the limit: the compiled loop, no plant work (compiled once outside the timing)
    def limit_run(nstep):
        d = start_data()
        mptr = np.array([m._address], dtype=np.int64)
        dptr = np.array([d._address], dtype=np.int64)
        ctrl_ad = np.array([d.ctrl.ctypes.data], dtype=np.int64)
        xfrc_ad = np.array([d.xfrc_applied[info.bucket_body].ctypes.data], dtype=np.int64)
        c0, w0 = time.process_time(), time.perf_counter()
        bare_steps(mptr, dptr, ctrl_ad, xfrc_ad, forces[:nstep], fext[:nstep])
        return time.process_time() - c0, time.perf_counter() - w0, d

    # -- the same motion through mujoco.rollout (its own C++ loop, in this thread)
    spec = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
    d = start_data()
    x0 = np.empty((1, mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_FULLPHYSICS))))
    mujoco.mj_getState(m, d, x0[0], int(mujoco.mjtState.mjSTATE_FULLPHYSICS))
    ctl_in = np.zeros((1, steps, m.nu + 6 * m.nbody))
    ctl_in[0, :, :3] = forces[:steps]
    xcol = m.nu + 6 * info.bucket_body
    ctl_in[0, :, xcol] = fext[:steps, 0]
    ctl_in[0, :, xcol + 2] = fext[:steps, 1]
    state = np.empty((1, steps, x0.shape[1]))
    sensordata = np.empty((1, steps, m.nsensordata))
    ro = mujoco.rollout.Rollout(nthread=0)

    def rollout_run():
        c0, w0 = time.process_time(), time.perf_counter()
        ro.rollout(m, d, x0, ctl_in, control_spec=spec, state=state, sensordata=sensordata)
        return time.process_time() - c0, time.perf_counter() - w0

    # both are cheap (about 10 ms a run) and the first runs of a process are slow (caches,
    # clock): a full run of each unmeasured, then 10 of each in turn, the best of each
    limit_run(steps)
    rollout_run()
    lim, rol = [], []
    for _ in range(10):
        lim.append(limit_run(steps))
        rol.append(rollout_run())
    ro.close()
    out["bare_limit_per_s"] = round(steps / min(r[0] for r in lim))
    out["bare_limit_wall_per_s"] = round(steps / min(r[1] for r in lim))
    d_limit = lim[-1][2]
    section("limit_and_rollout")
    out["bare_rollout_per_s"] = round(steps / min(r[0] for r in rol))
    out["bare_rollout_wall_per_s"] = round(steps / min(r[1] for r in rol))
    # the two limits replay the same motion: the same end state (a check on the replay)
    nq = m.nq
    out["limit_rollout_end_qpos_diff"] = float(np.max(np.abs(state[0, -1, 1:1 + nq] - d_limit.qpos)))

    def bare():
        d = start_data()
        ctrl, xfrc = d.ctrl, d.xfrc_applied[info.bucket_body]
        for k in range(steps):
            ctrl[:3] = forces[k]
            xfrc[0], xfrc[2] = fext[k]
            mujoco.mj_step(m, d)

    cpu, wall = timed(bare, a.repeat)
    out["bare_mj_step_per_s"] = round(steps / cpu)
    out["bare_mj_step_wall_per_s"] = round(steps / wall)
    section("bare_mj_step")

    def single():
        s, r, c, ld = parts()
        s.run(a.duration, q0=r.theta[0], controller=c, f_ext=ld)

    def single_loop_only():  # the loop alone (model build and reference excluded)
        c = make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period)
        c0, w0 = time.process_time(), time.perf_counter()
        sim.run(a.duration, q0=ref.theta[0], controller=c, f_ext=load)
        return time.process_time() - c0, time.perf_counter() - w0

    runs = [single_loop_only() for _ in range(a.repeat)]
    cpu, wall = min(r[0] for r in runs), min(r[1] for r in runs)
    out["single_closed_loop_per_s"] = round(steps / cpu)
    out["single_closed_loop_wall_per_s"] = round(steps / wall)
    cpu, wall = timed(single, 1)
    out["single_closed_loop_with_setup_s"] = round(cpu, 3)
    section("single")

    # the machines, single closed loop (the loop alone): the paper's attachment on the machine
    # circuit (keys machine_*: preset paper_circuit, named machine when these keys were made) and
    # the 20 t machine on the same circuit (keys machine20t_*: preset machine, + linkage and
    # rocking base), P + FF of the paper design on the paper path, the same seconds
    pdes = load_design("paper.toml")
    plants = {"paper": (sim, ref, load)}
    prec = sim.run(a.duration, q0=ref.theta[0], controller=make_controller("p+ff", pdes, reference=ref, period=pdes.period),
                   f_ext=load)
    out["paper_mujoco_us_per_step"], out["paper_hydraulics_us_per_step"] = split_costs(sim, prec, ref.theta[0])
    for preset, pname in (("machine", "paper_circuit"), ("machine20t", "machine")):
        mscn = machine_scenario(scn, pname)
        msim = Simulator(scenario_params(mscn))
        mref = runner.build_reference(mscn, msim, pdes.period)
        mload = runner.build_load(mscn, mref, msim.dt)
        plants[preset] = (msim, mref, mload)

        def machine_loop():
            c = make_controller("p+ff", pdes, reference=mref, period=pdes.period)
            c0, w0 = time.process_time(), time.perf_counter()
            mrec = msim.run(a.duration, q0=mref.theta[0], controller=c, f_ext=mload)
            return time.process_time() - c0, time.perf_counter() - w0, mrec

        machine_loop()  # compile its kernels outside the timing
        runs = [machine_loop() for _ in range(a.repeat)]
        out[f"{preset}_single_closed_loop_per_s"] = round(steps / min(r[0] for r in runs))
        out[f"{preset}_single_closed_loop_wall_per_s"] = round(steps / min(r[1] for r in runs))
        # where a plant-step's time goes: MuJoCo's step on this model and the hydraulics kernel,
        # each alone on this run's recorded inputs
        out[f"{preset}_mujoco_us_per_step"], out[f"{preset}_hydraulics_us_per_step"] = split_costs(
            msim, runs[-1][2], mref.theta[0])
    # what the linkage and the base cost: the 20 t machine's step over the same circuit's
    out["machine20t_over_machine_cost"] = round(out["machine_single_closed_loop_per_s"]
                                                / out["machine20t_single_closed_loop_per_s"], 3)
    out["machine20t_over_paper_cost"] = round(out["single_closed_loop_per_s"]
                                              / out["machine20t_single_closed_loop_per_s"], 3)
    section("machines_single")
    nbig = max(sizes)
    big_repeat = min(a.repeat, 2)  # the N = 256 and machine batches: seconds each

    # -- the limit at the batch's own size and threads: the same compiled loop (no plant work) over
    # nbig MjData split into nthread contiguous shards, one thread each (the batch engine's layout);
    # CPU time of every thread. The batch's plant work compared with MuJoCo's own stepping at that
    # size, where cache and the two threads' shared core cost what they cost either way
    from concurrent.futures import ThreadPoolExecutor

    big_data = [start_data() for _ in range(nbig)]
    bounds = np.linspace(0, nbig, nthread + 1).astype(int)
    shards = []
    for t in range(nthread):
        part = big_data[bounds[t]:bounds[t + 1]]
        shards.append((np.array([m._address] * len(part), dtype=np.int64),
                       np.array([x._address for x in part], dtype=np.int64),
                       np.array([x.ctrl.ctypes.data for x in part], dtype=np.int64),
                       np.array([x.xfrc_applied[info.bucket_body].ctypes.data for x in part], dtype=np.int64)))
    with ThreadPoolExecutor(max_workers=nthread) as pool:
        def limit_big(nstep):
            c0, w0 = time.process_time(), time.perf_counter()
            list(pool.map(lambda sh: bare_steps(*sh, forces[:nstep], fext[:nstep]), shards))
            return time.process_time() - c0, time.perf_counter() - w0

        limit_big(50)  # the threads started and every MjData stepped once, unmeasured
        big = [limit_big(steps)]  # then one pass: ~2 s, no record memory to warm (the batch's best of 2 has)
    del big_data, shards
    gc.collect()
    out[f"bare_limit_{nbig}_per_s"] = round(nbig * steps / min(r[0] for r in big))
    out[f"bare_limit_{nbig}_wall_per_s"] = round(nbig * steps / min(r[1] for r in big))
    section(f"limit_{nbig}")

    def bare_batch():
        b = mujoco.batch.Batch(m, nbig, nthread, persistent=True)
        qpos = b.bind("qpos")
        qpos[:, :3] = ref.theta[0]
        b.forward(stage=int(mujoco.mjtStage.mjSTAGE_VEL))
        ctrl, xfrc = b.bind("ctrl"), b.bind("xfrc_applied")
        for k in range(steps):
            ctrl[:, :3] = forces[k]
            xfrc[:, info.bucket_body, 0] = fext[k, 0]
            xfrc[:, info.bucket_body, 2] = fext[k, 1]
            b.step(stage=int(mujoco.mjtStage.mjSTAGE_VEL))

    cpu, wall = timed(bare_batch, 1)  # once: the former reference (the limit is the baseline now), ~4 s CPU a run
    gc.collect()  # the batch's thread pool goes with it
    out[f"bare_batch_step_{nbig}_per_s"] = round(nbig * steps / cpu)
    out[f"bare_batch_step_{nbig}_wall_per_s"] = round(nbig * steps / wall)
    section("bare_batch_step")

    for n in sizes:
        batch = BatchSimulator([sim.params] * n, nthread=nthread)

        def run_batch():
            ctls = [make_controller("p+ff+hinf-dob", des, reference=ref, period=des.period) for _ in range(n)]
            c0, w0 = time.process_time(), time.perf_counter()
            res = batch.run(a.duration, q0=np.tile(ref.theta[0], (n, 1)), controllers=ctls, loads=[load] * n)
            assert all(r.error is None for r in res)
            return time.process_time() - c0, time.perf_counter() - w0

        runs = [run_batch() for _ in range(big_repeat if n == nbig else a.repeat)]
        del batch
        gc.collect()
        cpu, wall = min(r[0] for r in runs), min(r[1] for r in runs)
        out[f"batch_closed_loop_{n}_per_s"] = round(n * steps / cpu)
        out[f"batch_closed_loop_{n}_wall_per_s"] = round(n * steps / wall)
        # the first run of a size: its record memory fresh (first touch, about 2-9 ns per byte
        # on this VM), the later ones reuse it (plant.batch.RecordBlocks)
        out[f"batch_closed_loop_{n}_first_run_per_s"] = round(n * steps / runs[0][0])
        section(f"batch_{n}")

    # digging on the batch engine (issue 20 item 4): N = --dig-n plants of the whole dig cycle
    # (scenarios/dig.toml, loam, 12.5 s: approach, penetrate, drag, curl, lift, hold) under the
    # same controller and design, each with its own terrain, fill and bucket mass in the compiled
    # loop; its plant-step rate over the paper task's batch at the same N (batch_closed_loop_N)
    dn = a.dig_n
    dscn = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "dig.toml", {})
    if f"batch_closed_loop_{dn}_per_s" in out:
        dbatch = BatchSimulator([scenario_params(dscn)] * dn, nthread=nthread)
        dref = runner.build_reference(dscn, dbatch.sims[0], des.period)

        def run_dig():
            ctls = [make_controller("p+ff+hinf-dob", des, reference=dref, period=des.period) for _ in range(dn)]
            loads = [build_dig_load(dscn, dref, dbatch.sims[0]) for _ in range(dn)]
            c0, w0 = time.process_time(), time.perf_counter()
            res = dbatch.run(dref.duration, q0=np.tile(dref.theta[0], (dn, 1)), controllers=ctls, loads=loads)
            assert all(r.error is None for r in res), res[0].error
            return time.process_time() - c0, time.perf_counter() - w0, res[0].record.n_samples - 1

        runs = [run_dig() for _ in range(big_repeat)]
        del dbatch
        gc.collect()
        dsteps = runs[0][2]
        out[f"batch_dig_{dn}_per_s"] = round(dn * dsteps / min(r[0] for r in runs))
        out[f"batch_dig_{dn}_wall_per_s"] = round(dn * dsteps / min(r[1] for r in runs))
        out["batch_dig_ratio"] = round(out[f"batch_dig_{dn}_per_s"] / out[f"batch_closed_loop_{dn}_per_s"], 3)
        out["batch_dig_ratio_wall"] = round(out[f"batch_dig_{dn}_wall_per_s"] / out[f"batch_closed_loop_{dn}_wall_per_s"], 3)
        section(f"batch_dig_{dn}")
    # the single dig run (run_task: the compiled loop with one dig member since d985e69; the Python
    # loop's before, about 30x), simulated seconds per CPU second of its run (docs/soil.md's target:
    # >= 20x; was a timed test, tests/test_dig.py)
    out["dig_single_real_time_factor_cpu"] = round(max(
        runner.run_task(dscn, kind="p+ff+hinf-dob", design="tuned.toml").metrics["real_time_factor_cpu"]
        for _ in range(big_repeat)), 1)
    section("dig_single")

    # the Gymnasium vector env (issue 19 item 4, excavator_mj/rl): N = 256 plants of the paper task on
    # the batch engine, one action per 20 ms (a P action on the observed reference, numpy on all
    # envs at once), the compiled step loop between actions; the same seconds as the batches
    try:
        import gymnasium as gym

        import excavator_mj.rl  # noqa: F401  (registers excavator_mj/Track-v0)
    except ImportError:  # the [rl] extra is not installed
        gym = None
    if gym is not None:
        venv = gym.make_vec("excavator_mj/Track-v0", num_envs=nbig, vectorization_mode="vector_entry_point",
                            nthread=nthread)
        core = venv.unwrapped._core
        nact, vratio = int(round(a.duration / core.period)), core.ratio

        def run_vec():
            o, _ = venv.reset(seed=0)
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(nact):
                o, _, term, _, _ = venv.step(np.clip(15.0 * (o[:, 12:15] - o[:, 0:3]), -1.0, 1.0))
            assert not term.any()
            return time.process_time() - c0, time.perf_counter() - w0

        runs = [run_vec() for _ in range(big_repeat)]
        venv.close()
        del venv, core
        gc.collect()
        vsteps = nbig * nact * vratio
        out[f"vector_env_{nbig}_per_s"] = round(vsteps / min(r[0] for r in runs))
        out[f"vector_env_{nbig}_wall_per_s"] = round(vsteps / min(r[1] for r in runs))
        out["vector_env_ratio"] = round(out[f"vector_env_{nbig}_per_s"] / out[f"batch_closed_loop_{nbig}_per_s"], 3)
        out["vector_env_ratio_wall"] = round(out[f"vector_env_{nbig}_wall_per_s"]
                                             / out[f"batch_closed_loop_{nbig}_wall_per_s"], 3)
        section(f"vector_env_{nbig}")

    # the machines' batches beside the paper plant's, all under P + FF of the paper design
    nm = a.machine_n
    for name, key in (("paper", "paper_pff_batch"), ("machine", "machine_batch"), ("machine20t", "machine20t_batch")):
        psim, pref, pload = plants[name]
        batch = BatchSimulator.of(psim, nm, nthread=nthread)

        def run_pff():
            ctls = [make_controller("p+ff", pdes, reference=pref, period=pdes.period) for _ in range(nm)]
            c0, w0 = time.process_time(), time.perf_counter()
            res = batch.run(a.duration, q0=np.tile(pref.theta[0], (nm, 1)), controllers=ctls, loads=[pload] * nm)
            assert all(r.error is None for r in res), res[0].error
            return time.process_time() - c0, time.perf_counter() - w0

        runs = [run_pff() for _ in range(big_repeat)]
        del batch
        gc.collect()
        out[f"{key}_per_s"] = round(nm * steps / min(r[0] for r in runs))
        out[f"{key}_wall_per_s"] = round(nm * steps / min(r[1] for r in runs))
        out[f"{key}_us_per_step"] = round(1e6 * min(r[0] for r in runs) / (nm * steps), 2)
        section(key)

    lim = out["bare_limit_per_s"]
    out["single_closed_loop_limit_ratio"] = round(out["single_closed_loop_per_s"] / lim, 3)
    if "batch_closed_loop_1_per_s" in out:  # the single run as run_task takes it for our controllers (issue 21 item 2)
        out["single_compiled_limit_ratio"] = round(out["batch_closed_loop_1_per_s"] / lim, 3)
    out["batch_limit_ratio"] = round(out[f"batch_closed_loop_{nbig}_per_s"] / lim, 3)
    # the same batch against the limit at its own size and threads (bare_limit_N), and that limit
    # against the one-thread one: how much of the gap is MuJoCo's own at N = nbig on these cores
    out["batch_same_n_limit_ratio"] = round(out[f"batch_closed_loop_{nbig}_per_s"] / out[f"bare_limit_{nbig}_per_s"], 3)
    out["limit_n_over_limit"] = round(out[f"bare_limit_{nbig}_per_s"] / lim, 3)
    out["machine_limit_ratio"] = round(out["machine_batch_per_s"] / lim, 3)
    out["machine20t_limit_ratio"] = round(out["machine20t_batch_per_s"] / lim, 3)
    out["paper_pff_batch_limit_ratio"] = round(out["paper_pff_batch_per_s"] / lim, 3)
    out["machine_over_paper_batch_cost"] = round(out["paper_pff_batch_per_s"] / out["machine_batch_per_s"], 3)
    out["machine20t_over_paper_batch_cost"] = round(out["paper_pff_batch_per_s"] / out["machine20t_batch_per_s"], 3)
    out["rollout_over_limit"] = round(out["bare_rollout_per_s"] / lim, 3)
    out["single_closed_loop_ratio"] = round(out["single_closed_loop_per_s"] / out["bare_mj_step_per_s"], 3)
    out["batch_ratio"] = round(out[f"batch_closed_loop_{nbig}_per_s"] / out[f"bare_batch_step_{nbig}_per_s"], 3)
    out["batch_ratio_wall"] = round(out[f"batch_closed_loop_{nbig}_wall_per_s"] / out[f"bare_batch_step_{nbig}_wall_per_s"], 3)
    out["real_time_factor_single"] = round(out["single_closed_loop_wall_per_s"] * sim.dt, 1)
    out["load_after"] = round(os.getloadavg()[0], 2)
    out["bench_cpu_s"] = round(time.process_time() - _T0[0], 1)
    out["bench_wall_s"] = round(time.perf_counter() - _T0[1], 1)
    out["sections_s"] = _SECTIONS
    print(json.dumps(out))


if __name__ == "__main__":
    main()
