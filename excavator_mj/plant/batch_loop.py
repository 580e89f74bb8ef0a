"""The batch engine's step loop, compiled: many steps of N plants in one call (docs/sweep.md).

Each simulation has its own ``MjData``; the loop calls MuJoCo's ``mj_step1`` / ``mj_step2``
(the C functions of the library the bindings load, resolved by name, so the compiled loop is
cached like the other kernels) around ``kernel.batch_step``: the order of ``Simulator.run``,
so a batch member reproduces its single run bit for bit (``tests/test_batch.py``). Without a
Python iteration per step the loop holds no GIL between its calls (threads step their shards
in parallel) and pays no per-step dispatch: 18 open-loop plants on two threads cost 54-58 us
per step per thread through ``Batch.step`` and a Python loop, and 34-42 us here.

Per step ``i`` of :func:`run_steps`, for every running simulation s: ``mj_step1`` (position
and velocity stages at the state), its MjData fields gathered into the stacked (N, 3) arrays
the kernels read; ``kernel.batch_step`` (sensors, controllers, hydraulics, friction, tip load,
record row); the cylinder forces and the tip wrench scattered back into its MjData; a
simulation at its last step finishes here (status FINISHED, its record rows i + 1); then
``mj_step2``. A state that is not finite, or an acceleration MuJoCo calls bad (its
``mjWARN_BADQACC``: NaN or beyond 1e10), stops the simulation (UNSTABLE).

Numba's on-disk cache of :func:`run_steps` is keyed by this file's time stamp only, not by the
kernels it inlines from ``kernel.py`` / ``circuit.py``; ``plant/jit_cache.py`` drops the three
modules' caches together whenever any of their sources changed (checked at import), so a cached
loop never runs old kernels. ``KERNEL_LAYOUT`` below stays as a record of the layout.
"""

from __future__ import annotations

import numba
import numpy as np

from . import kernel as kn
from . import terrain as tn
from .mjc import f64 as _f64
from .mjc import mj_step1 as _mj_step1
from .mjc import mj_step2 as _mj_step2
from .terrain import dig_step_filled

FINISHED = 1  # status of a simulation that reached its duration (batch.FINISHED)
#: the kernels' version this loop was compiled against (module docstring): issue 18 item 4, the pilot stage
KERNEL_LAYOUT = "the swing and the truck's dump inside the loop (SwingMembers, DS_TRUCK)"

# columns of the per-simulation address table (MjData fields the loop reads and writes)
AD_QPOS, AD_QVEL, AD_TENLEN, AD_TENVEL, AD_TIP, AD_COM, AD_XFRC, AD_CTRL, AD_QACC = range(9)
NADDR = 9
MJ_MAXVAL = 1e10  # mjMAXVAL: MuJoCo's bound on a sane acceleration (mj_checkAcc warns beyond it)



def addresses(datas, tip_site, bucket_body, joint_qpos=None, joint_dof=None) -> np.ndarray:
    """(N, NADDR) int64: every simulation's MjData field addresses for :func:`run_steps`
    (``tip_site``, ``bucket_body``: one index per simulation; ``joint_qpos``, ``joint_dof``: the
    boom's qpos and dof address of each, 0 by default: the three driven joints follow it). The
    addresses stay valid while the MjData live."""
    out = np.zeros((len(datas), NADDR), dtype=np.int64)
    for s, d in enumerate(datas):
        j0 = 0 if joint_qpos is None else int(joint_qpos[s])
        v0 = 0 if joint_dof is None else int(joint_dof[s])
        out[s, AD_QPOS] = d.qpos[j0:].ctypes.data
        out[s, AD_QVEL] = d.qvel[v0:].ctypes.data
        out[s, AD_TENLEN] = d.ten_length.ctypes.data
        out[s, AD_TENVEL] = d.ten_velocity.ctypes.data
        out[s, AD_TIP] = d.site_xpos[tip_site[s]].ctypes.data
        out[s, AD_COM] = d.xipos[bucket_body[s]].ctypes.data
        out[s, AD_XFRC] = d.xfrc_applied[bucket_body[s]].ctypes.data
        out[s, AD_CTRL] = d.ctrl.ctypes.data
        out[s, AD_QACC] = d.qacc[v0:].ctypes.data
    return out


@numba.njit(**kn._JIT)
def _gather(ad, status, qpos, qvel, ten_len, ten_vel, tip, com, any_load):
    """Every running simulation's MjData fields the kernels read into the stacked (N, 3) arrays
    (the bucket's centre of mass only when a tip load needs it)."""
    for s in range(status.shape[0]):
        if status[s] != 0:
            continue
        a = _f64(ad[s, AD_QPOS])
        b = _f64(ad[s, AD_QVEL])
        c = _f64(ad[s, AD_TENLEN])
        e = _f64(ad[s, AD_TENVEL])
        f = _f64(ad[s, AD_TIP])
        for k in range(3):
            qpos[s, k] = a[k]
            qvel[s, k] = b[k]
            ten_len[s, k] = c[k]
            ten_vel[s, k] = e[k]
            tip[s, k] = f[k]
        for k in range(3, ten_len.shape[1]):  # a swing plant's motor, its fourth tendon
            ten_len[s, k] = c[k]
            ten_vel[s, k] = e[k]
        if any_load:
            g = _f64(ad[s, AD_COM])
            for k in range(3):
                com[s, k] = g[k]
    return 0


@numba.njit(**kn._JIT)
def _unstable(ad, s):
    """Whether simulation s's step was unstable: a state that is not finite, or an acceleration
    MuJoCo calls bad (NaN or beyond mjMAXVAL: its mjWARN_BADQACC, which the single run reads)."""
    q = _f64(ad[s, AD_QPOS])
    v = _f64(ad[s, AD_QVEL])
    a = _f64(ad[s, AD_QACC])
    for k in range(3):
        if not (np.isfinite(q[k]) and np.isfinite(v[k])):
            return True
        if not (-MJ_MAXVAL <= a[k] <= MJ_MAXVAL):
            return True
    return False


@numba.njit(**kn._JIT)
def _finish_step(s, mptr, dptr, ad, forces, xfrc, any_load):
    """Member s's cylinder forces into its ctrl (and, with ``any_load``, its tip wrench into
    xfrc_applied), then ``mj_step2``; true when MuJoCo's state went bad (:func:`_unstable`)."""
    c = _f64(ad[s, AD_CTRL])
    for k in range(3):
        c[k] = forces[s, k]
    for k in range(3, forces.shape[1]):  # a swing plant's motor torque, its fourth
        c[k] = forces[s, k]
    if any_load:
        x = _f64(ad[s, AD_XFRC])
        for k in range(6):
            x[k] = xfrc[s, k]
    _mj_step2(mptr[s], dptr[s])
    return _unstable(ad, s)


@numba.njit(**kn._JIT)
def run_steps(i0, i1, dt, steps, mptr, dptr, ad, fail_step, open_loop, commands_t, has_commands,
              ratio, any_closed, noisy, row_base, delayed, qpos, qvel, state, hist, sens, noise, sensed, status,
              active, z, iq, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row, H, G, ctl_out, xnext, nx, iu,
              comp, cmd, ref, dhat, ten_len, ten_vel, cyl, simc, forces, friction, any_load, tables, tip, com,
              xfrc, rec, damping, compact, rec_kept, keep, rows, dig, dad, dsz, dpar, dn, anchors, tipvel, swing, swa,
              sws, swp, swx, sw_out):
    """Steps ``i0 .. i1 - 1`` of every running simulation (module docstring). ``steps`` (N,)
    each one's last step; ``mptr``, ``dptr`` (N,) its MjModel / MjData addresses, ``ad`` its
    field addresses (:func:`addresses`); ``fail_step`` (N,) gets the step at which a
    simulation stopped with a non-FINISHED status, ``rows`` (N,) its record's row count; a
    stopped simulation's ``active`` (its controller steps) goes false.
    ``commands_t`` (steps, N, 3): the open-loop members' valve commands (``has_commands``).
    Noise rows are ``i // ratio - row_base`` (the caller draws the chunk; ``noisy``).
    The rest are ``kernel.batch_step``'s arguments (with ``compact``, ``rec`` is the scratch
    row; else the record itself, written at row i). Returns the number of running
    simulations left.

    With ``dig`` (dig members, ``dsz[s, DS_ON]``; ``any_load`` true): per step, after
    ``mj_step1``, each running dig member's soil force (:func:`_dig_member`, the single run's
    ``DigLoad`` kernel on the same state) goes into its row of the load table ``tables[i]``,
    which ``kernel.batch_step`` applies and records like a tabulated load; the wrench is then
    re-applied at the member's point of action (the blade's centre of pressure,
    ``kernel.apply_tip_force`` as ``Simulator.run`` calls it). The dig load reads only the state
    after ``mj_step1`` and writes only its own arrays and its model's bucket body, which the
    controller and hydraulics do not read, so computing it before them gives the single run's
    numbers (one difference: a member the hydraulics stop at step i has logged and cut step i
    too; its record ends before it). ``dad`` .. ``tipvel``: the dig tables
    (``plant.batch.DigMembers``; zero rows without ``dig``).

    With ``swing`` (a batch of swing plants: ``cmd``, ``state``, ``cyl``, ``forces``, ``ten_len``,
    ``ten_vel`` with a fourth column, the motor's), each swing member's command and brake
    (:func:`_swing_commands`) before the step's hydraulics, its swing record row
    (:func:`_swing_records`) after the record's: ``swa`` .. ``sw_out`` the tables of
    ``plant.swing.SwingMembers`` (zero rows without ``swing``)."""
    n = status.shape[0]
    running = 0
    for i in range(i0, i1):
        t = i * dt
        for s in range(n):
            if status[s] == 0:
                _mj_step1(mptr[s], dptr[s])
        _gather(ad, status, qpos, qvel, ten_len, ten_vel, tip, com, any_load)
        if dig:
            _dig_loads(i, steps, False, dt, status, dad, dsz, dpar, dn, qpos, qvel, tip, anchors, tipvel, tables[i])
        if has_commands:
            for s in range(n):
                if open_loop[s] and status[s] == 0:
                    for k in range(3):
                        cmd[s, k] = commands_t[i, s, k]
        control = any_closed and i % ratio == 0
        sample_row = 0
        if noisy and control:
            sample_row = i // ratio - row_base
        row_i = i
        if compact:
            row_i = 0
        if swing:
            _swing_commands(i, status, swa, sws, swp, swx, sw_out, cmd)
        kn.batch_step(i, t, control, sample_row, delayed, qpos, qvel, state, hist, sens, noise, sensed, status,
                      active, z, iq, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row, H, G, ctl_out, xnext,
                      nx, iu, comp, cmd, ref, dhat, ten_len, ten_vel, cyl, simc, forces, friction, any_load,
                      tables, tip, com, xfrc, rec, row_i, damping, compact, rec_kept, keep)
        if swing:
            _swing_records(i, status, swa, sws, swx, state, tip)
        if dig:
            _dig_apply(status, dad, dsz, tables[i], com, xfrc)
        running = 0
        for s in range(n):
            st = status[s]
            if st == FINISHED:
                continue
            if st != 0:  # the kernels stopped it at this step (row i not written)
                if fail_step[s] < 0:
                    fail_step[s] = i
                    rows[s] = i
                    active[s] = False  # its controller stops too
                continue
            if i == steps[s]:
                status[s] = FINISHED
                rows[s] = i + 1
                active[s] = False
                continue
            if _finish_step(s, mptr, dptr, ad, forces, xfrc, any_load):
                status[s] = kn.UNSTABLE
                fail_step[s] = i
                rows[s] = i + 1
                active[s] = False
                continue
            running += 1
        if running == 0:
            return 0
    return running


# -- digging inside the loop (issue 20 item 4): the soil, terrain and fill of each dig member ----------
# Each dig member's arrays (its DigLoad's state, log and point, its terrain's heights, its soil's
# tables, the bucket body's inertial arrays of its own MjModel, its MjData's joint anchors) are
# read and written in place through their addresses (``plant.batch.DigMembers``), one table row
# per member: no Python and no allocation per step.
(DA_STATE, DA_H, DA_TAB, DA_EXT, DA_GRID, DA_TOOL, DA_LOG, DA_EXTRA, DA_POINT, DA_EMPTY, DA_FILLCOM, DA_APPLIED,
 DA_BMASS, DA_BIPOS, DA_BINERTIA, DA_BIQUAT, DA_ANCHOR, DA_ANGLES, DA_BANCHOR, DA_BAXIS, DA_BQVEL, DA_FILLAT,
 DA_TACC, DA_TVOL, DA_TPAR) = range(25)
NDIGADDR = 25  # + the rocking base's joint anchors, axes and rates in its MjData (DS_NBASE of them); + a truck
# member's (task/truck_loading.TruckLoad): the fill's centre in its MjData (the payload site), the load's
# cumulative volumes (3,), their log (DS_TVOLROWS, 3) and its dump constants (terrain.TRUCK_NPAR,)
# integer sizes: dig member?, terrain nodes, the soil table's (alpha, depth, slope) nodes, log rows,
# extra-load rows, bodies of the model, the bucket body, whether the soil sees the actual bucket
# angle (else the angle table, DA_ANGLES, of DS_ANGLES rows), the state / grid / tool / empty sizes
(DS_ON, DS_NODES, DS_NA, DS_ND, DS_NS, DS_LOGROWS, DS_EXTRAROWS, DS_NBODY, DS_BODY, DS_ACTUAL, DS_ANGLES,
 DS_STATE, DS_GRID, DS_TOOL, DS_EMPTY, DS_NBASE, DS_BSLIDE, DS_TRUCK, DS_TVOLROWS) = range(19)
NDIGSIZE = 19  # + the base's joint count and slide mask (kernel.add_base_velocity); a truck member?, its log rows
# float parameters: Digging's (x0, dx, width, bank capacity, spill length, v0, slope length), the
# extra load's period, s_max, the soil's density, the fill box's aspect, the angle table's period
(DP_X0, DP_DX, DP_WIDTH, DP_CAP, DP_SPILL, DP_V0, DP_SLOPELEN, DP_EXTRAPER, DP_SMAX, DP_DENSITY, DP_ASPECT,
 DP_ANGLEPER) = range(12)
NDIGPAR = 12


@numba.njit(**kn._JIT)
def _dig_member(s, t, dad, dsz, dpar, dn, qpos, qvel, tip, anchors, tipvel, fext):
    """Member s's dig load at time ``t`` (``terrain.DigLoad.__call__``'s kernel,
    ``dig_step_filled``, on its own arrays): the tip velocity from its joint anchors (as
    ``Simulator.run`` computes it), the soil force into ``fext[s]``; its log row, terrain cut,
    fill and the bucket's mass in its model as the single run leaves them."""
    an = numba.carray(_f64(dad[s, DA_ANCHOR]), (3, 3))
    for k in range(3):
        for c in range(3):
            anchors[s, k, c] = an[k, c]
    kn.tip_velocity(tip[s:s + 1], anchors[s:s + 1], qvel[s:s + 1], tipvel[s:s + 1])
    nb = dsz[s, DS_NBASE]
    if nb > 0:  # the rocking base's share: the tip's world velocity (Simulator.run's)
        kn.add_base_velocity(tip[s:s + 1], numba.carray(_f64(dad[s, DA_BANCHOR]), (1, nb, 3)),
                             numba.carray(_f64(dad[s, DA_BAXIS]), (1, nb, 3)),
                             numba.carray(_f64(dad[s, DA_BQVEL]), (1, nb)), dsz[s, DS_BSLIDE], tipvel[s:s + 1])
    state = numba.carray(_f64(dad[s, DA_STATE]), (dsz[s, DS_STATE],))
    h = numba.carray(_f64(dad[s, DA_H]), (dsz[s, DS_NODES],))
    na, nd, ns = dsz[s, DS_NA], dsz[s, DS_ND], dsz[s, DS_NS]
    tab = numba.carray(_f64(dad[s, DA_TAB]), (na, nd, ns, 2))
    ext = numba.carray(_f64(dad[s, DA_EXT]), (na, nd, ns, 3))
    grid = numba.carray(_f64(dad[s, DA_GRID]), (dsz[s, DS_GRID],))
    tool = numba.carray(_f64(dad[s, DA_TOOL]), (dsz[s, DS_TOOL],))
    log = numba.carray(_f64(dad[s, DA_LOG]), (dsz[s, DS_LOGROWS], 7))
    extra = numba.carray(_f64(dad[s, DA_EXTRA]), (dsz[s, DS_EXTRAROWS], 2))
    point = numba.carray(_f64(dad[s, DA_POINT]), (1, 3))
    empty = numba.carray(_f64(dad[s, DA_EMPTY]), (dsz[s, DS_EMPTY],))
    fill_com = numba.carray(_f64(dad[s, DA_FILLCOM]), (3,))
    applied = numba.carray(_f64(dad[s, DA_APPLIED]), (1,))
    nb = dsz[s, DS_NBODY]
    bmass = numba.carray(_f64(dad[s, DA_BMASS]), (nb,))
    bipos = numba.carray(_f64(dad[s, DA_BIPOS]), (nb, 3))
    binertia = numba.carray(_f64(dad[s, DA_BINERTIA]), (nb, 3))
    biquat = numba.carray(_f64(dad[s, DA_BIQUAT]), (nb, 4))
    angles = numba.carray(_f64(dad[s, DA_ANGLES]), (dsz[s, DS_ANGLES],))
    q = qpos[s] if dsz[s, DS_ACTUAL] != 0 else qpos[s, 0:0]  # empty: the angle table
    p = dpar[s]
    truck = dsz[s, DS_TRUCK] != 0
    z_tip = tip[s, 2]
    on_strip = True
    if truck:  # swung away from the soil strip, the soil sees the tip high above the ground (TruckLoad)
        tp = numba.carray(_f64(dad[s, DA_TPAR]), (tn.TRUCK_NPAR,))
        on_strip, z_tip = tn.truck_tip_height(tip[s, 1], z_tip, tp)
    fx, fz, dn[s] = dig_step_filled(state, h, p[DP_X0], p[DP_DX], p[DP_WIDTH], p[DP_CAP], p[DP_SPILL], tab, grid,
                                    p[DP_V0], p[DP_SLOPELEN], ext, tool, tip[s, 0], z_tip, tipvel[s, 0],
                                    tipvel[s, 1], t, q, angles, p[DP_ANGLEPER], log, dn[s], extra, p[DP_EXTRAPER],
                                    p[DP_SMAX], point, empty, fill_com, p[DP_DENSITY], p[DP_ASPECT], applied, bmass,
                                    bipos, binertia, biquat, dsz[s, DS_BODY])
    fext[s, 0] = fx
    fext[s, 1] = fz
    if truck:  # the dump (TruckLoad's kernel), its volumes into the row this step logged
        tn.truck_dump(state, h, tp, on_strip, qpos[s, 0] + qpos[s, 1] + qpos[s, 2],
                      numba.carray(_f64(dad[s, DA_FILLAT]), (3,)), numba.carray(_f64(dad[s, DA_TACC]), (3,)),
                      numba.carray(_f64(dad[s, DA_TVOL]), (dsz[s, DS_TVOLROWS], 3)), dn[s] - 1)
    return 0


# -- the swing inside the loop: the truck-loading cycle's upper structure (plant/swing.py's SwingDrive) ---------
# Per swing member (``plant.swing.SwingMembers``): addresses of its swing angle and rate in its MjData, the
# swing dof's frictionloss in its own MjModel (the parking brake), its swing record table, its controller's
# reference table (angle, rate at each sample) and DOB matrices, its valve's inverse table
(SA_PSI, SA_PSID, SA_FRIC, SA_TAB, SA_REF, SA_PHI, SA_GY, SA_GU, SA_C, SA_XI, SA_XN, SA_VALVE) = range(12)
NSWADDR = 12
# sizes: swing member?, has a controller?, its steps per sample, reference rows, DOB order, valve inverse?, the
# brake's delay [steps], record rows, valve table length
(SZ_ON, SZ_CTRL, SZ_RATIO, SZ_NREF, SZ_NXI, SZ_VALVE, SZ_DELAY, SZ_ROWS, SZ_NVALVE) = range(9)
NSWSIZE = 9
# parameters: kp, 1 / K_v, kv, the DOB's Dy, the joint's own friction torque, the brake torque, the neutral band
(SP_KP, SP_INVKV, SP_KV, SP_DY, SP_FRIC, SP_BRAKE, SP_NEUTRAL) = range(7)
NSWPAR = 7
# state: the command, the last reference angle, the DOB's estimate, steps in neutral, brake engaged (1 / 0)
(SX_U, SX_REF, SX_DHAT, SX_NEUTRAL, SX_ENGAGED) = range(5)
NSWSTATE = 5
SWING_WIDTH = 13  # the swing record's columns (plant/swing.py SWING_FIELDS)


@numba.njit(**kn._JIT)
def _swing_commands(i, status, swa, sws, swp, swx, out2, cmd):
    """Step ``i``'s swing valve command of every running swing member into ``cmd[s, 3]`` and its
    brake (the single run's too: ``plant.swing.SwingDrive``): our controller at its samples (``kernel.swing_control``
    on the reference table's row ``i // ratio``), the command held between; the brake engages
    after ``delay`` steps of a neutral command and releases at the next command, written into
    its model's swing frictionloss."""
    for s in range(status.shape[0]):
        if status[s] != 0 or sws[s, SZ_ON] == 0:
            continue
        x = swx[s]
        p = swp[s]
        if sws[s, SZ_CTRL] != 0 and i % sws[s, SZ_RATIO] == 0:
            nref = sws[s, SZ_NREF]
            k = i // sws[s, SZ_RATIO]
            if k >= nref:
                k = nref - 1
            ref = numba.carray(_f64(swa[s, SA_REF]), (nref, 2))
            nx = sws[s, SZ_NXI]
            kn.swing_control(ref[k, 0], ref[k, 1], _f64(swa[s, SA_PSI])[0], _f64(swa[s, SA_PSID])[0], p[SP_KP],
                             p[SP_INVKV], p[SP_KV], numba.carray(_f64(swa[s, SA_PHI]), (nx, nx)),
                             numba.carray(_f64(swa[s, SA_GY]), (nx,)), numba.carray(_f64(swa[s, SA_GU]), (nx,)),
                             numba.carray(_f64(swa[s, SA_C]), (nx,)), p[SP_DY], numba.carray(_f64(swa[s, SA_XI]), (nx,)),
                             numba.carray(_f64(swa[s, SA_XN]), (nx,)), sws[s, SZ_VALVE] != 0,
                             numba.carray(_f64(swa[s, SA_VALVE]), (sws[s, SZ_NVALVE],)), out2[s])
            x[SX_U] = out2[s, 0]
            x[SX_REF] = ref[k, 0]
            x[SX_DHAT] = out2[s, 1]
        u = x[SX_U]
        cmd[s, 3] = u
        if abs(u) < p[SP_NEUTRAL]:
            x[SX_NEUTRAL] += 1.0
        else:
            x[SX_NEUTRAL] = 0.0
        engaged = x[SX_NEUTRAL] >= sws[s, SZ_DELAY]
        if engaged != (x[SX_ENGAGED] != 0.0):
            x[SX_ENGAGED] = 1.0 if engaged else 0.0
            f = _f64(swa[s, SA_FRIC])
            f[0] = p[SP_FRIC] + (p[SP_BRAKE] if engaged else 0.0)
    return 0


@numba.njit(**kn._JIT)
def _swing_records(i, status, swa, sws, swx, state, tip):
    """Row ``i`` of every running swing member's swing record (``plant.swing.LAYOUT``'s columns; the single run's too)."""
    for s in range(status.shape[0]):
        if status[s] != 0 or sws[s, SZ_ON] == 0 or i >= sws[s, SZ_ROWS]:
            continue
        r = numba.carray(_f64(swa[s, SA_TAB]), (sws[s, SZ_ROWS], SWING_WIDTH))[i]
        x = swx[s]
        r[0] = _f64(swa[s, SA_PSI])[0]
        r[1] = _f64(swa[s, SA_PSID])[0]
        r[2] = state[s, kn.P1, 3]
        r[3] = state[s, kn.P2, 3]
        r[4] = state[s, kn.FORCE, 3]
        r[5] = x[SX_U]
        r[6] = state[s, kn.SPOOL, 3]
        r[7] = x[SX_REF]
        r[8] = x[SX_ENGAGED]
        r[9] = state[s, kn.Q1, 3]
        r[10] = tip[s, 0]
        r[11] = tip[s, 1]
        r[12] = tip[s, 2]
    return 0


@numba.njit(**kn._JIT)
def _dig_loads(i, local, per_member, dt, status, dad, dsz, dpar, dn, qpos, qvel, tip, anchors, tipvel, fext):
    """Every running dig member's soil force of its step into ``fext[s]`` (:func:`_dig_member`):
    the step is ``i`` (:func:`run_steps`: all members at one step) or, with ``per_member``,
    ``local[s] + i`` (:func:`run_segment`: each member at its own step)."""
    for s in range(status.shape[0]):
        if status[s] == 0 and dsz[s, DS_ON] != 0:
            k = local[s] + i if per_member else i
            _dig_member(s, k * dt, dad, dsz, dpar, dn, qpos, qvel, tip, anchors, tipvel, fext)
    return 0


@numba.njit(**kn._JIT)
def _dig_apply(status, dad, dsz, fext, com, xfrc):
    """Every running dig member's wrench re-applied at its point of action (the blade's centre
    of pressure, ``kernel.apply_tip_force`` as ``Simulator.run`` calls it), over the tip wrench."""
    for s in range(status.shape[0]):
        if status[s] == 0 and dsz[s, DS_ON] != 0:
            point = numba.carray(_f64(dad[s, DA_POINT]), (1, 3))
            kn.apply_tip_force(fext[s:s + 1], point, com[s:s + 1], xfrc[s:s + 1])
    return 0


@numba.njit(**kn._JIT)
def _sample(i, qpos, qvel, state, hist, sens, noisy, noise_tab, noise_cur, noise1, sensed, status, active):
    """The sensors' sample of step ``i`` for the members with ``active`` set (each its own next
    noise row ``noise_tab[s, noise_cur[s]]``: members of a session may be at different samples)."""
    if noisy:
        for s in range(status.shape[0]):
            if active[s] and status[s] == 0:
                c = min(noise_cur[s], noise_tab.shape[1] - 1)
                for k in range(9):
                    noise1[s, 0, k] = noise_tab[s, c, k]
                noise_cur[s] += 1
    kn.sensors_step(i, 0, True, qpos, qvel, state, hist, sens, noise1, sensed, status, active)


@numba.njit(**kn._JIT)
def _residual_control(tl, z, iq, sensed, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row, H, G, out, xnext,
                      nx, iu, status, comp, resid, cmd, ref, dhat):
    """Our stacked controllers (``kernel.linear_step``'s arithmetic, each member at its own time
    ``tl[s]``) with a residual ``resid`` (N, 3) added to their saturated command v: the valve gets
    sat(v + resid) (through the same compensation), and the observers see that command, the one
    applied, so they do not take the residual for a disturbance (``kernel.linear_member``)."""
    for s in range(z.shape[0]):
        if status[s] != 0:
            continue
        kn.controller_input(s, z, iq, tl[s], sensed, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row)
        kn.linear_member(s, z, H, G, out, xnext, nx, iu, comp, resid, True)
        kn.controller_output(s, out, z, iq, cmd, ref, dhat)
    return 0


@numba.njit(**kn._JIT)
def run_segment(g0, nsteps, dt, end_step, local, mptr, dptr, ad, fail_step, rows, status, active, fresh, delayed,
                qpos, qvel, state, hist, sens, noisy, noise_tab, noise_cur, noise1, sensed, residual, dob_ratio, tl,
                z, iq, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row, H, G, ctl_out, xnext, nx, iu, comp,
                resid, cmd, ref, dhat, ten_len, ten_vel, cyl, simc, forces, friction, any_load, tables, fext, tip,
                com, xfrc, rec_row, damping, recording, rec, keep, tcol, dig, dad, dsz, dpar, dn, anchors, tipvel):
    """One control period of a session (``batch.BatchSession``): from the pause at global step
    ``g0`` (every running member after its ``mj_step1`` and sensor sample of that step, waiting
    for its command) through ``nsteps`` steps to the next pause at ``g0 + nsteps``, where the
    sensors are sampled again (``sensed``) and the loop returns. ``nsteps = 0`` only brings the
    members with ``fresh`` set to their first pause (``mj_step1`` and the sample of their step 0).

    Members keep their own step count: member s is at its step ``local[s]`` (the record's row,
    the load table's ``tables[s, local]``, its time; ``global`` steps only index the sensors'
    delay rings), so one member may start a new episode while the others run on. Per step, in
    the order of ``Simulator.run`` (the same kernels as ``kernel.batch_step``): ``mj_step1``,
    sensors, the command (the caller's ``cmd``, held over the period; with ``residual``, our
    stacked controllers every ``dob_ratio`` steps plus the caller's ``resid``:
    :func:`_residual_control`), hydraulics, seal friction, tip load, the record row (with
    ``recording``: the ``keep`` columns of a scratch row into ``rec[s, local]``, the time
    column ``tcol`` the member's own), ``mj_step2``. A member finishes after its step
    ``end_step[s]`` (FINISHED, its rows ``end_step + 1``); one stopped by the kernels or by
    MuJoCo gets ``fail_step`` (its own step) as in :func:`run_steps`. With ``dig``, the dig
    members (``dsz[s, DS_ON]``; the tables of ``plant.batch.DigMembers``) get their soil force
    as in :func:`run_steps` (the same :func:`_dig_loads` before the step's command and
    hydraulics, :func:`_dig_apply` after the tip load), the others their tabulated load.
    Returns the number of members still running."""
    n = status.shape[0]
    running = 0
    for j in range(nsteps + 1):
        i = g0 + j
        first = j == 0
        for s in range(n):
            if status[s] == 0 and (fresh[s] or not first):
                _mj_step1(mptr[s], dptr[s])
        _gather(ad, status, qpos, qvel, ten_len, ten_vel, tip, com, any_load)
        if first:
            for s in range(n):
                active[s] = fresh[s]
                fresh[s] = False
            _sample(i, qpos, qvel, state, hist, sens, noisy, noise_tab, noise_cur, noise1, sensed, status, active)
        elif j == nsteps or (residual and j % dob_ratio == 0):
            for s in range(n):
                active[s] = True
            _sample(i, qpos, qvel, state, hist, sens, noisy, noise_tab, noise_cur, noise1, sensed, status, active)
        elif delayed:
            kn.sensors_step(i, 0, False, qpos, qvel, state, hist, sens, noise1, sensed, status, active)
        if j == nsteps:
            break
        if dig:
            _dig_loads(j, local, True, dt, status, dad, dsz, dpar, dn, qpos, qvel, tip, anchors, tipvel, fext)
        if residual and j % dob_ratio == 0:
            for s in range(n):
                tl[s] = (local[s] + j) * dt
            _residual_control(tl, z, iq, sensed, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row, H, G,
                              ctl_out, xnext, nx, iu, status, comp, resid, cmd, ref, dhat)
        kn.hydraulics_step(cmd, ten_len, state, cyl, simc, status, forces)
        if friction:
            kn.seal_friction_step(ten_vel, cyl, status, forces)
        if any_load:
            for s in range(n):
                if status[s] == 0 and dsz[s, DS_ON] == 0:
                    li = min(local[s] + j, tables.shape[1] - 1)
                    fext[s, 0] = tables[s, li, 0]
                    fext[s, 1] = tables[s, li, 1]
            kn.apply_tip_force(fext, tip, com, xfrc)
            if dig:
                _dig_apply(status, dad, dsz, fext, com, xfrc)
        if recording:
            kn.record_rows(rec_row, 0, 0.0, qpos, qvel, tip, ten_len, ten_vel, state, cmd, fext, ref, dhat, damping,
                           status, sensed)
            for s in range(n):
                if status[s] != 0:
                    continue
                r = rec[s, local[s] + j]
                for c in range(keep.shape[0]):
                    r[c] = rec_row[s, 0, keep[c]]
                if tcol >= 0:
                    r[tcol] = (local[s] + j) * dt
        running = 0
        for s in range(n):
            st = status[s]
            if st == FINISHED:
                continue
            li = local[s] + j
            if st != 0:
                if fail_step[s] < 0:
                    fail_step[s] = li
                    rows[s] = li
                continue
            if li == end_step[s]:
                status[s] = FINISHED
                rows[s] = li + 1
                continue
            rows[s] = li + 1
            if _finish_step(s, mptr, dptr, ad, forces, xfrc, any_load):
                status[s] = kn.UNSTABLE
                fail_step[s] = li
                continue
            running += 1
    running = 0
    for s in range(n):
        if status[s] == 0:
            running += 1
    return running
