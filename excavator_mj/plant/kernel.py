"""The per-step physics kernels, compiled with numba: ONE implementation of the hydraulics and
of the record row, looping over N simulations (N = 1 for the single-run ``Simulator``, N for
the ``BatchSimulator``). The equations and their numerical treatment are those of
``excavator_mj.plant.hydraulics`` (paper eqs. 1-4) and, for a machine plant, of the circuit
elements in ``excavator_mj.plant.circuit`` (docs/plant.md, "The machine circuit").

Two loop bodies behind one entry point, chosen per simulation by ``simc[s, MACHINE]``:

* 0 - the paper plant: today's body, untouched (bit for bit the first version's numbers,
  ``tests/test_kernel.py``), plus the supply bookkeeping ``p_supply = P_s``, ``q_pump`` = the
  flow drawn from it;
* 1 - the machine circuit (:func:`_circuit_one`): pumps, load sensing, supply node,
  compensators, check valves, overlap and metering curve, 2nd-order spool, entrained air and
  hoses, leakage. With every element off it reproduces the paper body bit for bit
  (``tests/test_machine.py``).

Either body runs with the first version's timing (``simc[s, NSUB]`` = 0: one update per step,
the spool advanced over the coming step first) or, for ``plant.hydraulic_substeps`` = n >= 1,
with the valve aligned with the step MuJoCo has just taken and n sub-steps of dt/n
(:func:`_paper_substeps`, :func:`_circuit_substeps`; docs/plant.md "The valve aligned with the
step").

Array layout (float64, C order; the constants' columns are named below):

* ``cyl``   (N, 3, NCYL)  per-cylinder constants: A1, A2, z, z + S, V01, V02, k, k_rod (the rod
  port as the meter-in: retracting), spool-lag gain, valve sign; machine: spool wn, zeta, overlap,
  metering table (length, s, a), leakage coefficients, hose volumes; seal friction F_c, F_s, v_s
  (:func:`seal_friction_step`); k_rod_out (KRO, the rod port as the meter-out: extending; = k_rod
  unless ``rod_meter_out_ratio`` is set); the pilot stage; k_head_out (KHO, the head port as the
  meter-out: retracting; = k unless ``head_meter_out_ratio`` is set)
* ``simc``  (N, NSIM)     per-simulation constants: dt K, K, P_s, P_t, p_vapour, p_relief,
  dp_tr, sqrt(dp_tr); machine flag, supply and oil constants
* ``state`` (N, NSTATE [+ RING_ROWS], 3) per-cylinder state: spool, p1, p2, q1, q2, V1, V2,
  force, spool speed, pilot pressure; row SUP holds (p_supply, displacement, q_pump) of the
  simulation, SUPX (q_relief, q_leak of the supply node, p_LS); with a pilot delay, rows
  NSTATE .. NSTATE + RING_ROWS the ring of the last commands (:func:`state_rows`; simc[RLEN]
  of them used); the rest is per-step scratch
* ``status`` (N,) int64: 0 running, else why the simulation stopped (:func:`status_message`);
  a stopped simulation is skipped.

Python floats and numba floats are both IEEE double and numba calls the same libm for
``log`` and ``sqrt``, so the kernel reproduces the former pure-Python loop bit for bit
(``tests/test_kernel.py`` holds it against an independent scalar reference).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .. import JOINTS
from .circuit import (MODE_IDEAL, SUPPLY_MODES, chamber_capacitance, chamber_compress_cap, first_order_step, leakage_step,
                      load_sense_pressure, metering_opening, oil_content_fast, oil_density_ratio, oil_specific_volume,
                      orifice_pressure_be, pilot_spool_step, supply_step_soft,
                      pilot_transition, engine_speed_step, pump_torque_limit, pump_displacement_reference, spool_second_order_step, supply_step,
                      supply_steady_state)

# cyl columns (the paper's first ten; then the machine's valve, leakage, hoses, seals)
A1, A2, Z, ZS, V01, V02, K, KR, GAIN, SIGN = range(10)
WN, ZETA, OVERLAP, NTAB, CINT, CEXT, VH1, VH2, FC, FS, VSTR = range(10, 21)
NTABMAX = 8  # metering-curve table points at most
TS0 = 21  # metering_spool[0 .. NTABMAX)
TA0 = TS0 + NTABMAX  # metering_area[0 .. NTABMAX)
# the rod port's meter-out coefficient k_rod_out = k x rod_meter_out_ratio (that field 0: = k_rod, the
# rod_port_ratio's; the rod chamber to tank while the cylinder extends; KR is then the rod side's meter-in)
KRO = TA0 + NTABMAX
# the pilot stage (issue 18 item 4): on/off, the 3x3 transition of pilot_spool_step (9 columns from
# PHI0), the spool speed limit [1/s], the pilot delay [physics steps]
PON = KRO + 1
PHI0 = PON + 1
VMAX = PHI0 + 9
DSTEPS = VMAX + 1
# the head port's meter-out coefficient k_head_out = k x head_meter_out_ratio (that field 0: = k; the head
# chamber to tank while the cylinder retracts, e.g. the boom lowering on its overrunning load)
KHO = DSTEPS + 1
# a rotary row (the swing motor, issue 20 item 1): ROT 1 = its "length" is the swing angle [rad] and
# its chambers (the motor's ports and lines) keep their volumes V01, V02 while the rotor's swept
# pockets carry A1 = A2 = D [m^3/rad] of oil per radian from one port to the other; PREL the row's
# port relief pressure [Pa] (a cylinder's: plant.relief_pressure; the swing motor's: its cross-port
# reliefs)
ROT = KHO + 1
PREL = ROT + 1
NCYL = PREL + 1
# simc columns (the paper's first eight; then the machine circuit's)
DT_BULK, BULK, PS, PT, PLO, PHI, DP_TR, SQRT_DP_TR = range(8)
MACHINE, MODE, QMAX, VSUP, TAUP, BAND, MARGIN, CUTOFF, PMAIN, GREL, CLEAK, COMP, CHECK, AIR, NPOLY, PATM, \
    KHOSE, HOSEF, DT = range(8, 27)
NSUB = 27  # plant.hydraulic_substeps: 0 = the first version's step, n >= 1 = aligned valve, n sub-steps
RLEN = 28  # length of the pilot-delay ring of commands (state rows NSTATE ..), 0 = no delay
# the engine (issue 18 item 5; 0 in ENG = none): no-load speed [rad/s], governor gain T_r/(droop w_r)
# [N m s/rad], full-load torque T_r [N m], inertia [kg m^2], pump torque limit [N m], stall speed [rad/s]
ENG, WNL, KGOV, TRATED, JENG, TLIM, WSTALL = range(29, 36)
NSIM = 36
# state rows: per cylinder; SUP/SUPX per simulation (columns 0-2); UPEND (the command pending
# over the coming step) and HPREV (the cylinder lengths of the last step) for hydraulic_substeps
# >= 1; M0IN (soft oil: each meter-in chamber's last converged secant / tangent capacitance, the
# next sub-step's first guess; 0 = none, as after a reset); the rest per-step scratch
SPOOL, P1, P2, Q1, Q2, V1, V2, FORCE, XD, SUP, SUPX, KIN, PIN, CIN, QIN, AOP, CAP1, CAP2, PIN0, UPEND, HPREV, HSUB, \
    UNEW, ACC1, ACC2, ACCS, W0IN, M0IN = range(28)
# the pilot stage: PIL the pilot pressures (normalised), UDEL the delayed commands of this step,
# RIDX (column 0) the ring's write index; the ring of the last RLEN commands is rows NSTATE ..
PIL, UDEL, RIDX = range(28, 31)
# the engine: ENGS = (speed [rad/s], pump power p_s q_pump [W] of the step, its sub-step sum)
ENGS = 31
# a rotary row's length at the last hydraulic update (its swept volume is the change since)
HROT = 32
NSTATE = 33

#: the hydraulic functions by state column: the three cylinders, then the swing motor on a swing plant
FUNCTIONS = JOINTS + ("swing",)

# status codes: 0 running; 10 + i bad command on joint i; 20 + i chamber volume <= 0 on joint i
OK = 0
BAD_COMMAND = 10
BAD_VOLUME = 20
UNSTABLE = 30  # set by the loop (MuJoCo warnings or non-finite state)
STALL = 50  # the engine's speed fell below engine.stall_speed
CALLBACK = 40  # set by the loop (a user callable failed)


def status_message(code: int) -> str:
    """What a status code means (without the time, which the loop adds)."""
    names = FUNCTIONS
    if BAD_COMMAND <= code < BAD_COMMAND + 4:
        return f"{names[code - BAD_COMMAND]} valve command is nan"
    if code == BAD_VOLUME + 3:
        return "swing motor: a port's oil volume is not positive (the swing turned faster than the oil can follow)"
    if BAD_VOLUME <= code < BAD_VOLUME + 3:
        return f"{names[code - BAD_VOLUME]} cylinder chamber volume is not positive (past a stroke end)"
    if code == UNSTABLE:
        return "MuJoCo reported an unstable state"
    if code == STALL:
        return "the engine stalled (its speed fell below engine.stall_speed)"
    return f"status {code}"


_JIT = dict(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@numba.njit(**_JIT)
def orifice(p0, p_port, g, dp_tr, sqrt_dp_tr):
    """Backward-Euler pressure after flow through an orifice to ``p_port`` [Pa].

    Solves ``p = p0 + g f(p_port - p)`` exactly, ``f(dp) = sign(dp) sqrt|dp|`` made linear
    below ``dp_tr``; ``g = dt K / V * k |x|`` [Pa^0.5]."""
    d0 = p_port - p0
    thr = dp_tr + g * sqrt_dp_tr
    if d0 >= thr:
        s = 2.0 * d0 / (g + math.sqrt(g * g + 4.0 * d0))
        return p_port - s * s
    if d0 <= -thr:
        s = -2.0 * d0 / (g + math.sqrt(g * g - 4.0 * d0))
        return p_port + s * s
    return p_port - d0 / (1.0 + g / sqrt_dp_tr)


@numba.njit(**_JIT)
def saturated(u):
    """A valve command clipped to [-1, 1]; NaN stays NaN (the callers stop the run on it)."""
    if -1.0 <= u <= 1.0:
        return u
    if u > 1.0:
        return 1.0
    if u < -1.0:
        return -1.0
    return u


@numba.njit(**_JIT)
def _paper_cylinder(st, i, c, u, hi, bulk, dt_bulk, ps, pt, plo, phi, dp_tr, sq):
    """Cylinder ``i`` of one simulation's paper plant over one (sub-)step (eqs. 1-4): the spool
    lag toward ``u`` (``c[GAIN]``), the exact compression to length ``hi`` [m], the
    backward-Euler orifice update (``dt_bulk`` = dt K_m), the relief/cavitation clip. Writes
    the spool, volumes and pressures into ``st`` (NSTATE, 3); returns (the signed opening,
    head inflow, rod outflow [m^3/s], both 0 with the valve closed). The volumes must be
    positive (the callers check)."""
    x = st[SPOOL, i]
    x += c[GAIN] * (u - x)
    if -1e-9 < x - u < 1e-9:  # the lag has arrived: a closed valve is exactly closed
        x = u
    st[SPOOL, i] = x
    v1 = c[A1] * (hi - c[Z]) + c[V01]
    v2 = c[A2] * (c[ZS] - hi) + c[V02]
    p1 = st[P1, i] + bulk * math.log(st[V1, i] / v1)
    p2 = st[P2, i] + bulk * math.log(st[V2, i] / v2)
    st[V1, i] = v1
    st[V2, i] = v2
    xv = x * c[SIGN]
    q1 = 0.0
    q2 = 0.0
    if xv != 0.0:
        c1 = dt_bulk / v1
        c2 = dt_bulk / v2
        if xv > 0.0:
            n1 = orifice(p1, ps, c1 * c[K] * xv, dp_tr, sq)
            n2 = orifice(p2, pt, c2 * c[KRO] * xv, dp_tr, sq)
        else:
            n1 = orifice(p1, pt, -c1 * c[KHO] * xv, dp_tr, sq)
            n2 = orifice(p2, ps, -c2 * c[KR] * xv, dp_tr, sq)
        q1 = (n1 - p1) / c1
        q2 = (p2 - n2) / c2
        p1 = n1
        p2 = n2
    st[P1, i] = plo if p1 < plo else (phi if p1 > phi else p1)
    st[P2, i] = plo if p2 < plo else (phi if p2 > phi else p2)
    return xv, q1, q2


@numba.njit(**_JIT)
def hydraulics_step(cmd, h, state, cyl, simc, status, out):
    """One step of every running simulation's three cylinders (eqs. 1-4).

    ``cmd`` (N, 3) valve commands (joint sign convention, saturated to [-1, 1] here),
    ``h`` (N, >=3) cylinder lengths [m]; writes ``state`` and the pressure forces
    A1 p1 - A2 p2 [N] into ``out[:, :3]`` (the actuators' ctrl)."""
    n = cmd.shape[0]
    for s in range(n):
        if status[s] != 0:
            continue
        dt_bulk = simc[s, DT_BULK]
        bulk = simc[s, BULK]
        ps = simc[s, PS]
        pt = simc[s, PT]
        plo = simc[s, PLO]
        phi = simc[s, PHI]
        dp_tr = simc[s, DP_TR]
        sq = simc[s, SQRT_DP_TR]
        if simc[s, MACHINE] != 0.0:
            us = cmd[s]
            if simc[s, RLEN] != 0.0:  # pilot delay: the commands of round(pilot_delay/dt) steps ago
                if not _delayed_commands(s, cmd, state[s], cyl, simc, status):
                    continue
                us = state[s, UDEL]
            if simc[s, NSUB] != 0.0:  # the valve aligned with the step, the pressures in sub-steps
                _circuit_substeps(s, us, h, state, cyl, simc, status, out)
            else:
                _circuit_one(s, us, h[s], state, cyl, simc, status, out)
            continue
        if simc[s, NSUB] != 0.0:
            _paper_substeps(s, cmd, h, state, cyl, simc, status, out)
            continue
        q_drawn = 0.0  # flow drawn from the supply (meter-in; negative = back into it)
        for i in range(3):
            c = cyl[s, i]
            u = saturated(cmd[s, i])
            if u != u:  # NaN
                status[s] = BAD_COMMAND + i
                break
            hi = h[s, i]
            if not (c[A1] * (hi - c[Z]) + c[V01] > 0.0 and c[A2] * (c[ZS] - hi) + c[V02] > 0.0):
                status[s] = BAD_VOLUME + i
                break
            xv, q1, q2 = _paper_cylinder(state[s], i, c, u, hi, bulk, dt_bulk, ps, pt, plo, phi, dp_tr, sq)
            state[s, Q1, i] = q1
            state[s, Q2, i] = q2
            if xv != 0.0:
                q_drawn += q1 if xv > 0.0 else -q2
            f = c[A1] * state[s, P1, i] - c[A2] * state[s, P2, i]
            state[s, FORCE, i] = f
            out[s, i] = f
        state[s, SUP, 0] = ps
        state[s, SUP, 2] = q_drawn
        state[s, ENGS, 1] = ps * q_drawn  # bookkeeping: the power drawn from the ideal source
    return 0


@numba.njit(**_JIT)
def oil_content(p, volume, hose_volume, bulk, air, npoly, patm, khose):
    """Oil in a chamber [m^3 at 0 gauge]: V_tot(p)/v(p), the quantity ``chamber_compress``
    conserves (V_tot = V + V_hose p/K_hose, v from ``circuit.oil_specific_volume``)."""
    sh = hose_volume / khose if khose > 0.0 else 0.0
    return (volume + sh * p) / oil_specific_volume(p, bulk, air, npoly, patm)


@numba.njit(**_JIT)
def orifice_soft(p0, p_port, gk, cap, volume, hose_volume, bulk, air, npoly, patm, khose, dp_tr, sq, check):
    """Backward-Euler orifice step of a chamber whose oil stiffness varies with pressure
    (entrained air, hoses): solves the oil balance m(p) - m(p0) = v(p0) dt k a f(p_port - p)
    (``oil_content``) instead of freezing the capacitance at p0, by iterating the closed-form
    orifice solve on the secant capacitance (m(p) - m(p0)) v(p0)/(p - p0). ``gk`` = dt k a
    [m^3/Pa^0.5], ``cap`` the capacitance at p0. Returns (p, secant capacitance): the step's
    flow is cap_s (p - p0)/dt. With a constant modulus the secant is the capacitance and the
    first solve is the answer."""
    c = cap
    if check:
        p = orifice_pressure_be(p0, p_port, gk / c, dp_tr, True)
    else:
        p = orifice(p0, p_port, gk / c, dp_tr, sq)
    u0 = oil_density_ratio(p0, bulk, air, npoly, patm)[0]  # (the law's two functions in one evaluation)
    w0 = 1.0 / u0
    m0 = (volume + (hose_volume / khose if khose > 0.0 else 0.0) * p0) * u0
    for _ in range(30):
        d = p - p0
        if not (abs(d) > 1e-6 * (abs(p0) + patm)):
            break
        c = w0 * (oil_content_fast(p, volume, hose_volume, bulk, air, npoly, patm, khose) - m0) / d
        if check:
            pn = orifice_pressure_be(p0, p_port, gk / c, dp_tr, True)
        else:
            pn = orifice(p0, p_port, gk / c, dp_tr, sq)
        done = abs(pn - p) <= 1e-10 * (abs(pn) + patm)
        p = pn
        if done:
            break
    return p, c


@numba.njit(**_JIT)
def _circuit_one(s, us, hs, state, cyl, simc, status, out):
    """One step of simulation ``s``'s machine circuit (docs/plant.md, "One step of one machine")
    with valve commands ``us`` (nf,) and cylinder lengths ``hs`` (>= nf,) [m] (nf = the state's
    last axis: 3, or 4 with the swing motor, a rotary row: ``ROT``).

    Order: (1) load-sensing signal and pump displacement at the start-of-step state, (2) spools
    and openings, (3) exact compression and capacitances, (4) meter-in: the supply node with
    compensators and check valves solved implicitly together (``supply_step``), or the ideal
    source's implicit orifice, (5) meter-out to tank, (6) leakage, (7) port reliefs and
    cavitation, (8) pressure force. With every element off each line reduces to the paper
    body's expression, so the numbers are the paper plant's bit for bit."""
    st = state[s]
    sc = simc[s]
    nf = st.shape[1]  # the functions: boom, arm, bucket (and the swing motor on a swing plant)
    dt = sc[DT]
    dt_bulk = sc[DT_BULK]
    bulk = sc[BULK]
    ps_set = sc[PS]
    pt = sc[PT]
    plo = sc[PLO]
    dp_tr = sc[DP_TR]
    sq = sc[SQRT_DP_TR]
    mode = int(sc[MODE])
    air = sc[AIR]
    npoly = sc[NPOLY]
    patm = sc[PATM]
    khose = sc[KHOSE]
    rigid = air <= 0.0 and khose <= 0.0
    check = sc[CHECK] != 0.0
    sup = st[SUP]
    kin = st[KIN]
    pin = st[PIN]
    cin = st[CIN]
    qin = st[QIN]
    # 1. pump regulator and displacement, on the start-of-step openings and pressures
    q_pump = 0.0
    pls = pt
    if mode != MODE_IDEAL:
        for i in range(nf):
            c = cyl[s, i]
            nt = int(c[NTAB])
            a0 = metering_opening(st[SPOOL, i] * c[SIGN], c[OVERLAP], c[TS0:TS0 + NTABMAX], c[TA0:TA0 + NTABMAX], nt)
            pin[i] = st[P1, i] if a0 >= 0.0 else st[P2, i]
            kin[i] = abs(a0)
        pls = load_sense_pressure(pin, kin, pt)
        eps_ref = pump_displacement_reference(mode, sup[0], pls, ps_set, sc[MARGIN], sc[CUTOFF], sc[BAND])
        if sc[ENG] != 0.0:  # the pumps turn with the engine; the torque limiter caps p_s D <= T_lim
            qmax = sc[QMAX] * st[ENGS, 0] / sc[WNL]
            sup[1] = pump_torque_limit(first_order_step(sup[1], eps_ref, sc[TAUP], dt), sup[0], sc[QMAX] / sc[WNL],
                                       sc[TLIM])
            q_pump = sup[1] * qmax
        else:
            sup[1] = first_order_step(sup[1], eps_ref, sc[TAUP], dt)
            q_pump = sup[1] * sc[QMAX]
    # 2.-3. spools, openings, compression, capacitances; the meter-in paths set up
    for i in range(nf):
        c = cyl[s, i]
        u = saturated(us[i])
        if u != u:  # NaN
            status[s] = BAD_COMMAND + i
            return
        x = st[SPOOL, i]
        if c[PON] != 0.0:  # pilot-operated: pilot pressure, then the main spool with its speed limit
            pil, x, xd = pilot_spool_step(st[PIL, i], x, st[XD, i], u, c[PHI0:PHI0 + 9], c[WN], c[ZETA], c[VMAX], dt)
            st[PIL, i] = pil
            st[XD, i] = xd
        elif c[WN] > 0.0:
            x, xd = spool_second_order_step(x, st[XD, i], u, c[WN], c[ZETA], dt)
            st[XD, i] = xd
        else:
            x += c[GAIN] * (u - x)
            if -1e-9 < x - u < 1e-9:  # the lag has arrived: a closed valve is exactly closed
                x = u
        st[SPOOL, i] = x
        hi = hs[i]
        rot = c[ROT] != 0.0
        if rot:  # the port's oil spread over its volume and the pocket the rotor swept since the last update
            dh = hi - st[HROT, i]
            st[HROT, i] = hi
            v1 = c[V01] + c[A1] * dh
            v2 = c[V02] - c[A2] * dh
        else:
            v1 = c[A1] * (hi - c[Z]) + c[V01]
            v2 = c[A2] * (c[ZS] - hi) + c[V02]
        if not (v1 > 0.0 and v2 > 0.0):
            status[s] = BAD_VOLUME + i
            return
        if rigid:
            p1 = st[P1, i] + bulk * math.log(st[V1, i] / v1)
            p2 = st[P2, i] + bulk * math.log(st[V2, i] / v2)
            cap1 = v1 / bulk
            cap2 = v2 / bulk
        else:
            p1, cap1 = chamber_compress_cap(st[P1, i], st[V1, i], v1, c[VH1], bulk, air, npoly, patm, khose)
            p2, cap2 = chamber_compress_cap(st[P2, i], st[V2, i], v2, c[VH2], bulk, air, npoly, patm, khose)
        if rot:  # the pockets carried on: the ports keep their own volumes, at the new pressures
            v1 = c[V01]
            v2 = c[V02]
            if rigid:
                cap1 = v1 / bulk
                cap2 = v2 / bulk
            else:
                cap1 = chamber_capacitance(p1, v1, c[VH1], bulk, air, npoly, patm, khose)
                cap2 = chamber_capacitance(p2, v2, c[VH2], bulk, air, npoly, patm, khose)
        st[V1, i] = v1
        st[V2, i] = v2
        nt = int(c[NTAB])
        a = metering_opening(x * c[SIGN], c[OVERLAP], c[TS0:TS0 + NTABMAX], c[TA0:TA0 + NTABMAX], nt)
        st[P1, i] = p1
        st[P2, i] = p2
        st[AOP, i] = a
        st[CAP1, i] = cap1
        st[CAP2, i] = cap2
        if a > 0.0:
            kin[i] = c[K] * a
            pin[i] = p1
            cin[i] = cap1
        elif a < 0.0:
            kin[i] = c[KR] * -a
            pin[i] = p2
            cin[i] = cap2
        else:
            kin[i] = 0.0
            pin[i] = p1
            cin[i] = cap1
        qin[i] = 0.0
    # 4. meter-in
    if mode == MODE_IDEAL:
        q_pump = 0.0
        for i in range(nf):
            a = st[AOP, i]
            if a == 0.0:
                continue
            c = cyl[s, i]
            p0 = pin[i]
            if rigid:
                if a > 0.0:
                    ci = dt_bulk / st[V1, i]
                    g = ci * c[K] * a
                else:
                    ci = dt_bulk / st[V2, i]
                    g = -ci * c[KR] * a
                if check:
                    pn = orifice_pressure_be(p0, ps_set, g, dp_tr, True)
                else:
                    pn = orifice(p0, ps_set, g, dp_tr, sq)
                qin[i] = (pn - p0) / ci
            else:
                if a > 0.0:
                    pn, cs = orifice_soft(p0, ps_set, dt * c[K] * a, st[CAP1, i], st[V1, i], c[VH1], bulk, air, npoly,
                                          patm, khose, dp_tr, sq, check)
                else:
                    pn, cs = orifice_soft(p0, ps_set, -dt * c[KR] * a, st[CAP2, i], st[V2, i], c[VH2], bulk, air, npoly,
                                          patm, khose, dp_tr, sq, check)
                qin[i] = cs * (pn - p0) / dt
            pin[i] = pn
            q_pump += qin[i]
        sup[0] = ps_set
        sup[1] = 1.0
        st[SUPX, 0] = 0.0
        st[SUPX, 1] = 0.0
    else:
        comp = sc[COMP] != 0.0
        ps0 = sup[0]
        if rigid:
            cs = sc[VSUP] / bulk
            p_s, q_rel, q_leak = supply_step(ps0, cs, q_pump, sc[PMAIN], sc[GREL], sc[CLEAK], pt, plo, kin, pin, cin,
                                             dp_tr, comp, check, dt, qin)
        else:
            # soft oil: the node's oil balance m(p) - m(p0) = v(p0) dt q solved in supply_step_soft's
            # Newton itself; the meter-in chambers on their secant capacitances (the same balance,
            # as orifice_soft), a fixed point over that solve until a further update of the secants
            # would move no pressure by more than 1e-10 of it. The iteration starts from the last
            # sub-step's converged secant / tangent ratio of each chamber (row M0IN, kept across
            # steps; 0 = none), its first update is extrapolated (below), and every solve after the
            # first starts its Newton at the previous solve's supply pressure: the same fixed point
            # in fewer solves
            vs = sc[VSUP]
            vhs = sc[HOSEF] * vs
            cs = chamber_capacitance(ps0, vs, vhs, bulk, air, npoly, patm, khose)
            pin0 = st[PIN0]
            w0in = st[W0IN]  # v(p0) of each meter-in chamber, computed once when first needed
            rho = st[M0IN]
            for i in range(nf):
                pin0[i] = pin[i]
                w0in[i] = math.nan
                if kin[i] > 0.0 and rho[i] > 0.0:
                    cin[i] *= rho[i]
            p_s = ps0
            for it in range(30):
                for i in range(nf):
                    pin[i] = pin0[i]
                p_s, q_rel, q_leak = supply_step_soft(ps0, cs, q_pump, sc[PMAIN], sc[GREL], sc[CLEAK], pt, plo, kin,
                                                      pin, cin, dp_tr, comp, check, dt, qin, vs, vhs, bulk, air, npoly,
                                                      patm, khose, p_s)
                moved = False
                for i in range(nf):
                    if kin[i] > 0.0:
                        c = cyl[s, i]
                        if st[AOP, i] > 0.0:
                            vol, vh, ctan = st[V1, i], c[VH1], st[CAP1, i]
                        else:
                            vol, vh, ctan = st[V2, i], c[VH2], st[CAP2, i]
                        d = pin[i] - pin0[i]
                        cn = ctan  # a step too small for a secant: the tangent (as orifice_soft)
                        secant = abs(d) > 1e-6 * (abs(pin0[i]) + patm)
                        if secant:
                            if math.isnan(w0in[i]):
                                w0in[i] = 1.0 / oil_density_ratio(pin0[i], bulk, air, npoly, patm)[0]
                            sh = vh / khose if khose > 0.0 else 0.0
                            m0 = (vol + sh * pin0[i]) / w0in[i]  # oil_content(pin0[i], ...)
                            cn = w0in[i] * (oil_content_fast(pin[i], vol, vh, bulk, air, npoly, patm, khose) - m0) / d
                        # the pressure the change of secant would still move: below 1e-10 of it, done
                        moved = moved or abs(cn - cin[i]) * abs(d) > 1e-10 * cin[i] * (abs(pin[i]) + patm)
                        if it == 0 and secant:
                            # the secant c1 = F(c0) of the first solve, extrapolated to the fixed point
                            # c = F(c): F's slope L = -(c1 - c_tan)/c0 when the flow does not depend on
                            # c (the secant's offset from the tangent goes as the step, the step as 1/c),
                            # c = (c1 - L c0)/(1 - L); smaller when it does: between c1 and that
                            slope = -(cn - ctan) / cin[i]
                            cn = (cn - slope * cin[i]) / (1.0 - slope)
                        cin[i] = cn
                if not moved:
                    break
            for i in range(nf):
                if kin[i] > 0.0:
                    rho[i] = cin[i] / (st[CAP1, i] if st[AOP, i] > 0.0 else st[CAP2, i])
        sup[0] = p_s
        st[SUPX, 0] = q_rel
        st[SUPX, 1] = q_leak
    sup[2] = q_pump
    st[SUPX, 2] = pls
    pw = sup[0] * q_pump  # the pumps' hydraulic power over the step [W] (end-of-step pressure)
    st[ENGS, 1] = pw
    if sc[ENG] != 0.0:
        w = engine_speed_step(st[ENGS, 0], pw, sc[WNL], sc[KGOV], sc[TRATED], sc[JENG], dt)
        st[ENGS, 0] = w
        if w < sc[WSTALL]:
            status[s] = STALL
            return
    # 5.-8. meter-out to tank, leakage, port reliefs / cavitation, force
    for i in range(nf):
        c = cyl[s, i]
        a = st[AOP, i]
        p1 = st[P1, i]
        p2 = st[P2, i]
        if a > 0.0:
            p1 = pin[i]
            st[Q1, i] = qin[i]
            if rigid:
                ci = dt_bulk / st[V2, i]
                n2 = orifice(p2, pt, ci * c[KRO] * a, dp_tr, sq)
                st[Q2, i] = (p2 - n2) / ci
            else:
                n2, cs = orifice_soft(p2, pt, dt * c[KRO] * a, st[CAP2, i], st[V2, i], c[VH2], bulk, air, npoly, patm,
                                      khose, dp_tr, sq, False)
                st[Q2, i] = cs * (p2 - n2) / dt
            p2 = n2
        elif a < 0.0:
            p2 = pin[i]
            st[Q2, i] = -qin[i]
            if rigid:
                ci = dt_bulk / st[V1, i]
                n1 = orifice(p1, pt, -ci * c[KHO] * a, dp_tr, sq)
                st[Q1, i] = (n1 - p1) / ci
            else:
                n1, cs = orifice_soft(p1, pt, -dt * c[KHO] * a, st[CAP1, i], st[V1, i], c[VH1], bulk, air, npoly, patm,
                                      khose, dp_tr, sq, False)
                st[Q1, i] = cs * (n1 - p1) / dt
            p1 = n1
        else:
            st[Q1, i] = 0.0
            st[Q2, i] = 0.0
        p1, p2 = leakage_step(p1, p2, st[CAP1, i], st[CAP2, i], c[CINT], c[CEXT], c[CEXT], pt, dt)
        pr = c[PREL]  # the port reliefs and make-up
        p1 = plo if p1 < plo else (pr if p1 > pr else p1)
        p2 = plo if p2 < plo else (pr if p2 > pr else p2)
        st[P1, i] = p1
        st[P2, i] = p2
        f = c[A1] * p1 - c[A2] * p2
        st[FORCE, i] = f
        out[s, i] = f


# -- hydraulic_substeps >= 1: the valve aligned with the step, the pressures in sub-steps ----------
@numba.njit(**_JIT)
def _delayed_commands(s, cmd, st, cyl, simc, status):
    """The pilot delay of simulation ``s``: its saturated commands of this step go into the ring
    (state rows NSTATE .. NSTATE + simc[RLEN]), and ``st[UDEL, i]`` gets joint i's command of
    cyl[DSTEPS] steps ago (0 before t = 0: the valves were closed). False, with the status
    set, on a NaN command (seen when it is given, not when it would act)."""
    ln = int(simc[s, RLEN])
    k = int(st[RIDX, 0])
    for i in range(st.shape[1]):
        u = saturated(cmd[s, i])
        if u != u:  # NaN
            status[s] = BAD_COMMAND + i
            return False
        st[NSTATE + k, i] = u
    for i in range(st.shape[1]):
        j = k - int(cyl[s, i, DSTEPS])
        if j < 0:
            j += ln
        st[UDEL, i] = st[NSTATE + j, i]
    st[RIDX, 0] = k + 1 if k + 1 < ln else 0
    return True


@numba.njit(**_JIT)
def _pending_commands(s, us, st, status):
    """Saturate simulation ``s``'s commands ``us`` (3,) into ``st[UNEW]`` (they act over the
    coming step); False, with the status set, on a NaN."""
    for i in range(st.shape[1]):
        u = saturated(us[i])
        if u != u:  # NaN
            status[s] = BAD_COMMAND + i
            return False
        st[UNEW, i] = u
    return True


@numba.njit(**_JIT)
def _sub_length(h0, h1, k, n):
    """Cylinder length [m] at sub-step ``k`` of ``n`` between the last step's ``h0`` and this
    step's ``h1`` (MuJoCo moves the cylinder at a constant speed over its step); ``h1`` at k = n."""
    if k == n:
        return h1
    return h0 + (h1 - h0) * (k / n)


@numba.njit(**_JIT)
def _paper_substeps(s, cmd, h, state, cyl, simc, status, out):
    """One MuJoCo step of simulation ``s``'s paper plant in ``n = simc[s, NSUB]`` sub-steps
    (``plant.hydraulic_substeps``, docs/plant.md "Step size").

    The pressures are advanced over the step MuJoCo has just taken, from the last lengths
    ``state[HPREV]`` to ``h``, so the spool follows the command that acted over that step
    (``state[UPEND]``, from the spool at its start): valve, compression and flow on the same
    interval. Each sub-step is the paper body's update at dt/n (spool lag, exact compression
    to the interpolated length, backward-Euler orifices, relief/cavitation clip); flows are the
    step's means, the force the end-of-step pressures'. ``cmd`` is stored for the next step.
    Bit for bit the circuit body's :func:`_circuit_substeps` with every element off."""
    st = state[s]
    sc = simc[s]
    if not _pending_commands(s, cmd[s], st, status):
        return
    n = int(sc[NSUB])
    dt_bulk = sc[DT_BULK]  # of one sub-step
    bulk = sc[BULK]
    ps = sc[PS]
    pt = sc[PT]
    plo = sc[PLO]
    phi = sc[PHI]
    dp_tr = sc[DP_TR]
    sq = sc[SQRT_DP_TR]
    for i in range(3):
        c = cyl[s, i]
        hi = h[s, i]
        if not (c[A1] * (hi - c[Z]) + c[V01] > 0.0 and c[A2] * (c[ZS] - hi) + c[V02] > 0.0):
            status[s] = BAD_VOLUME + i
            return
        st[ACC1, i] = 0.0
        st[ACC2, i] = 0.0
    q_drawn = 0.0
    pw = 0.0
    for k in range(1, n + 1):
        qk = 0.0
        for i in range(3):
            c = cyl[s, i]
            hi = _sub_length(st[HPREV, i], h[s, i], k, n)
            xv, q1, q2 = _paper_cylinder(st, i, c, st[UPEND, i], hi, bulk, dt_bulk, ps, pt, plo, phi, dp_tr, sq)
            if xv != 0.0:
                st[ACC1, i] += q1
                st[ACC2, i] += q2
                qk += q1 if xv > 0.0 else -q2
        q_drawn += qk
        pw += ps * qk
    for i in range(3):
        c = cyl[s, i]
        st[Q1, i] = st[ACC1, i] / n
        st[Q2, i] = st[ACC2, i] / n
        st[UPEND, i] = st[UNEW, i]
        st[HPREV, i] = h[s, i]
        f = c[A1] * st[P1, i] - c[A2] * st[P2, i]
        st[FORCE, i] = f
        out[s, i] = f
    st[SUP, 0] = ps
    st[SUP, 2] = q_drawn / n
    st[ENGS, 1] = pw / n


@numba.njit(**_JIT)
def _circuit_substeps(s, us, h, state, cyl, simc, status, out):
    """One MuJoCo step of simulation ``s``'s machine circuit in ``n = simc[s, NSUB]`` sub-steps:
    :func:`_circuit_one` at dt/n, n times, on the lengths interpolated from ``state[HPREV]``
    to ``h`` under the pending command ``state[UPEND]`` (as :func:`_paper_substeps`). Flows
    (chambers, pump, main relief, node leakage) are the step's means, pressures and force the
    end of the step's; the commands ``us`` (3,) are stored for the next step."""
    st = state[s]
    if not _pending_commands(s, us, st, status):
        return
    n = int(simc[s, NSUB])
    for i in range(st.shape[1]):
        st[ACC1, i] = 0.0
        st[ACC2, i] = 0.0
        st[ACCS, i] = 0.0
    st[ENGS, 2] = 0.0
    for k in range(1, n + 1):
        for i in range(st.shape[1]):
            st[HSUB, i] = _sub_length(st[HPREV, i], h[s, i], k, n)
        _circuit_one(s, st[UPEND], st[HSUB], state, cyl, simc, status, out)
        if status[s] != 0:
            return
        for i in range(st.shape[1]):
            st[ACC1, i] += st[Q1, i]
            st[ACC2, i] += st[Q2, i]
        st[ACCS, 0] += st[SUP, 2]
        st[ACCS, 1] += st[SUPX, 0]
        st[ACCS, 2] += st[SUPX, 1]
        st[ENGS, 2] += st[ENGS, 1]
    st[ENGS, 1] = st[ENGS, 2] / n
    for i in range(st.shape[1]):
        st[Q1, i] = st[ACC1, i] / n
        st[Q2, i] = st[ACC2, i] / n
        st[UPEND, i] = st[UNEW, i]
        st[HPREV, i] = h[s, i]
    st[SUP, 2] = st[ACCS, 0] / n
    st[SUPX, 0] = st[ACCS, 1] / n
    st[SUPX, 1] = st[ACCS, 2] / n


@numba.njit(**_JIT)
def seal_friction_step(hd, cyl, status, out):
    """The Stribeck part of the seal friction, added to the actuator forces ``out`` (N, 3) [N].

    The tendon's MuJoCo ``frictionloss`` (a dry-friction constraint) is set to the static level
    F_s (``Simulator``); while the cylinder slides at ``hd`` [m/s] this adds back
    (F_s - F_c)(1 - exp(-(v/v_s)^2)) sign(v), so the net friction is the Stribeck curve
    g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2) (circuit.stribeck_magnitude) while sticking is
    the constraint's, exact up to F_s. Smooth, zero at rest, bounded slope: explicit is
    stable (docs/plant.md). Simulations with F_s = F_c are untouched."""
    n = out.shape[0]
    for s in range(n):
        if status[s] != 0:
            continue
        for i in range(3):
            c = cyl[s, i]
            ds = c[FS] - c[FC]
            if ds > 0.0:
                v = hd[s, i]
                r = v / c[VSTR]
                e = ds * (1.0 - math.exp(-r * r))
                if v > 0.0:
                    out[s, i] += e
                elif v < 0.0:
                    out[s, i] -= e
    return 0


# -- the run record: one row per step ----------------------------------------------------
#: record columns in order (must match excavator_mj.plant.record.FIELDS)
COL_T, COL_Q, COL_QD, COL_TIP, COL_H, COL_HD, COL_P1, COL_P2, COL_FORCE, COL_SPOOL, COL_CMD, \
    COL_FEXT, COL_Q1, COL_Q2, COL_REF, COL_DHAT, COL_PSUP, COL_QPUMP, COL_QSENSED, COL_ENGSPD, COL_PPOW = 0, 1, 4, 7, \
    9, 12, 15, 18, 21, 24, 27, 30, 32, 35, 38, 41, 44, 45, 46, 49, 50
WIDTH = 51


@numba.njit(**_JIT)
def record_rows(rec, i, t, qpos, qvel, tip, ten_len, ten_vel, state, cmd, fext, ref, dhat, damping, status, sensed):
    """Write row ``i`` of every running simulation's record ``rec`` (N, steps, WIDTH).

    ``tip`` (N, 3) site position; ``fext`` (N, 2); ``damping`` (N, 3) the tendon damping D,
    so the recorded force is eq. 4's A1 p1 - A2 p2 - D dh/dt; ``sensed`` (N, >= 3) the
    controller's last sensed angles (:func:`sensors_step`; NaN in open loop)."""
    n = rec.shape[0]
    for s in range(n):
        if status[s] != 0:
            continue
        r = rec[s, i]
        r[COL_T] = t
        for k in range(3):
            r[COL_Q + k] = qpos[s, k]
            r[COL_QD + k] = qvel[s, k]
            r[COL_H + k] = ten_len[s, k]
            hd = ten_vel[s, k]
            r[COL_HD + k] = hd
            r[COL_P1 + k] = state[s, P1, k]
            r[COL_P2 + k] = state[s, P2, k]
            r[COL_FORCE + k] = state[s, FORCE, k] - damping[s, k] * hd
            r[COL_SPOOL + k] = state[s, SPOOL, k]
            r[COL_CMD + k] = cmd[s, k]
            r[COL_Q1 + k] = state[s, Q1, k]
            r[COL_Q2 + k] = state[s, Q2, k]
            r[COL_REF + k] = ref[s, k]
            r[COL_DHAT + k] = dhat[s, k]
            r[COL_QSENSED + k] = sensed[s, k]
        r[COL_TIP] = tip[s, 0]
        r[COL_TIP + 1] = tip[s, 2]
        r[COL_FEXT] = fext[s, 0]
        r[COL_FEXT + 1] = fext[s, 1]
        r[COL_PSUP] = state[s, SUP, 0]
        r[COL_QPUMP] = state[s, SUP, 2]
        r[COL_ENGSPD] = state[s, ENGS, 0]
        r[COL_PPOW] = state[s, ENGS, 1]
    return 0


@numba.njit(**_JIT)
def tip_velocity(tip, anchors, qvel, out):
    """Planar tip velocity (N, 2) [m/s]: each joint's rate turns everything beyond its axis
    (``anchors`` (N, nbody_or_njnt, 3) joint anchors of boom, arm, bucket)."""
    n = tip.shape[0]
    for s in range(n):
        vx = 0.0
        vz = 0.0
        for k in range(3):
            rx = tip[s, 0] - anchors[s, k, 0]
            rz = tip[s, 2] - anchors[s, k, 2]
            vx -= qvel[s, k] * rz
            vz += qvel[s, k] * rx
        out[s, 0] = vx
        out[s, 1] = vz
    return 0


@numba.njit(**_JIT)
def add_base_velocity(tip, anchors, axes, qd, slide_mask, out):
    """Add the rocking base's share to the planar tip velocity ``out`` (N, 2) [m/s] that
    :func:`tip_velocity` summed over the arm's three hinges: base joint k (world axis
    ``axes[:, k]``, anchor ``anchors[:, k]``, rate ``qd[:, k]``) moves the tip at
    qd_k a_k × (tip − anchor_k) as a hinge, at qd_k a_k as a slide (bit k of ``slide_mask``).
    The sum is the tip's world velocity (``mujoco.mj_objectVelocity``'s, tests/test_machine.py)."""
    n = tip.shape[0]
    for s in range(n):
        for k in range(qd.shape[1]):
            w = qd[s, k]
            ax = axes[s, k, 0]
            ay = axes[s, k, 1]
            az = axes[s, k, 2]
            if (slide_mask >> k) & 1:
                out[s, 0] += w * ax
                out[s, 1] += w * az
            else:
                rx = tip[s, 0] - anchors[s, k, 0]
                ry = tip[s, 1] - anchors[s, k, 1]
                rz = tip[s, 2] - anchors[s, k, 2]
                out[s, 0] += w * (ay * rz - az * ry)
                out[s, 1] += w * (ax * ry - ay * rx)
    return 0


@numba.njit(**_JIT)
def apply_tip_force(fext, tip, com, xfrc):
    """The tip force (N, 2) as a wrench on the bucket body at its centre of mass (xfrc_applied)."""
    n = fext.shape[0]
    for s in range(n):
        fx = fext[s, 0]
        fz = fext[s, 1]
        xfrc[s, 0] = fx
        xfrc[s, 2] = fz
        xfrc[s, 4] = (tip[s, 2] - com[s, 2]) * fx - (tip[s, 0] - com[s, 0]) * fz
    return 0


# -- the sensors: what the controllers see (issue 11 item 5; docs/plant.md "Sensors") ----------
# sens columns: ring length (delay steps + 1), encoder step [rad], angle noise std [rad],
# pressure noise std [Pa]
SENS_LEN, SENS_RES, SENS_ANG, SENS_P = range(4)
NSENS = 4
NMEAS = 12  # a measurement: q (3), qd (3), p1 (3), p2 (3)


@numba.njit(**_JIT)
def sensors_step(i, row, sample, qpos, qvel, state, hist, sens, noise, out, status, active):
    """The sensor chain of N simulations at physics step ``i``.

    Every running simulation's true measurement of step ``i`` (q, q̇ at the state, p1, p2
    before the step's hydraulic update: what the controller sees with perfect sensors) goes
    into its ring buffer ``hist`` (N, >= L, 12), L = delay + 1 (no buffer when L = 1). With
    ``sample`` (a controller step), the simulations with ``active`` set get in ``out`` (N, 12)
    the measurement of step i - delay (the rest state before t = 0: ``hist`` starts filled
    with it), its angles rounded to a multiple of the encoder step (``res round(q/res)``, half
    away from zero) and then ``std * noise[s, row]`` added (``noise`` (N, rows, 9) standard
    normals: 3 angles, then p1, p2; q̇ is delayed only). Perfect sensors copy the values."""
    n = qpos.shape[0]
    for s in range(n):
        if status[s] != 0:
            continue
        ln = int(sens[s, SENS_LEN])
        if ln > 1:
            h = hist[s, i % ln]
            for k in range(3):
                h[k] = qpos[s, k]
                h[3 + k] = qvel[s, k]
                h[6 + k] = state[s, P1, k]
                h[9 + k] = state[s, P2, k]
        if not (sample and active[s]):
            continue
        o = out[s]
        if ln > 1:
            h = hist[s, (i + 1) % ln]  # written at step i - delay (or the rest state)
            for k in range(NMEAS):
                o[k] = h[k]
        else:
            for k in range(3):
                o[k] = qpos[s, k]
                o[3 + k] = qvel[s, k]
                o[6 + k] = state[s, P1, k]
                o[9 + k] = state[s, P2, k]
        res = sens[s, SENS_RES]
        if res > 0.0:
            for k in range(3):
                x = o[k] / res
                o[k] = res * (math.floor(x + 0.5) if x >= 0.0 else -math.floor(-x + 0.5))
        sd = sens[s, SENS_ANG]
        if sd > 0.0:
            for k in range(3):
                o[k] += sd * noise[s, row, k]
        sd = sens[s, SENS_P]
        if sd > 0.0:
            for k in range(6):
                o[6 + k] += sd * noise[s, row, 3 + k]
    return 0


# -- the controllers: N stacked linear controllers (built by excavator_mj.synthesis.controllers)
#: deadband compensation: below this |u| the inverse of the overlap is a straight line through 0
DEADBAND_THRESHOLD = 0.01


@numba.njit(**_JIT)
def deadband_inverse(u, o):
    """Overlap (deadband) compensation of a saturated command ``u`` in [-1, 1] for a spool of
    overlap ``o``: ``sign(u) (o + (1 - o)|u|)`` for |u| > DEADBAND_THRESHOLD, the inverse of the
    valve's a = sign(x)(|x| - o)/(1 - o), so the opening is u again once the spool has arrived;
    below the threshold the line from 0 to that point (continuous, odd: no ±o jump at every
    sign change of a noisy u). ``o = 0`` returns u."""
    a = u if u >= 0.0 else -u
    th = DEADBAND_THRESHOLD
    if a > th:
        v = o + (1.0 - o) * a
    else:
        v = a * (o + (1.0 - o) * th) / th
    return v if u >= 0.0 else -v


#: a valve compensation table per joint (``linear_step``'s ``comp``): [n, opening knots a_0 .. a_{K-1},
#: command knots x_0 .. x_{K-1}] with K = NTABMAX; n = 0: none, n = 2 with a = (0, 1), x = (o, 1): the
#: deadband compensation of overlap o (:func:`deadband_inverse`, exactly); then the link-gain
#: schedule from LINK0: [m, θ_lo [rad], 1/Δθ [1/rad], scale s_0 .. s_{m-1}] (m = 0: none; m <= NLINK)
NLINK = 65
LINK0 = 1 + 2 * NTABMAX
COMP_WIDTH = LINK0 + 3 + NLINK


@numba.njit(**_JIT)
def valve_inverse(u, tab):
    """The inverse of a valve's static opening curve for a saturated command ``u`` in [-1, 1]:
    the command x whose opening a(x) (overlap, then the metering curve:
    ``circuit.metering_opening``) is |u|, signed as u. ``tab``: one row of ``linear_step``'s
    ``comp`` (knots (a_k, x_k), k < n, a_0 = 0 < a_1 < ... ; x_0 the overlap), linear between
    the knots; below |u| = DEADBAND_THRESHOLD the line from 0 to that point (continuous, odd),
    as :func:`deadband_inverse`, which a two-knot table (0, o), (1, 1) calls exactly."""
    n = int(tab[0])
    k0 = 1 + NTABMAX
    if n == 2 and tab[1] == 0.0 and tab[2] == 1.0 and tab[k0 + 1] == 1.0:
        return deadband_inverse(u, tab[k0])
    a = u if u >= 0.0 else -u
    th = DEADBAND_THRESHOLD
    b = a if a > th else th
    i = 1
    while i < n - 1 and tab[1 + i] < b:
        i += 1
    a0 = tab[i]
    x0 = tab[k0 + i - 1]
    v = x0 + (b - a0) * (tab[k0 + i] - x0) / (tab[1 + i] - a0)
    if v > 1.0:
        v = 1.0
    if a <= th:
        v = a * v / th
    return v if u >= 0.0 else -v


@numba.njit(**_JIT)
def swing_control(r, rd, psi, psid, kp, inv_kv, kv, Phi, Gy, Gu, C, Dy, xi, xn, valve_on, tab, out):
    """One sample of the swing's position and rate loop (``synthesis.swing.SwingController``,
    the single run's and the batch's arithmetic): the reference angle ``r`` [rad] and rate ``rd``
    [rad/s] at the sample, the measured ``psi`` [rad] and ``psid`` [rad/s];
    v = rd + kp (r - psi), u = v / K_v + kv (v - psid) (``inv_kv`` = 1 / K_v). With a DOB
    (``xi`` of length > 0: its discrete state, ``Phi``, ``Gy``, ``Gu``, ``C``, ``Dy``)
    d = C xi + Dy psi, u = sat(u - d), xi <- Phi xi + Gy psi + Gu u (``xn`` scratch). Then
    saturated and, with ``valve_on``, through the valve's opening-curve inverse ``tab``
    (:func:`valve_inverse`). ``out[0]`` the valve command, ``out[1]`` d (NaN without a DOB)."""
    v = rd + kp * (r - psi)
    u = v * inv_kv + kv * (v - psid)
    nx = xi.shape[0]
    d = math.nan
    if nx > 0:
        acc = 0.0
        for k in range(nx):
            acc += C[k] * xi[k]
        d = acc + Dy * psi
        u = u - d
        u = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
        for j in range(nx):
            a = 0.0
            for k in range(nx):
                a += Phi[j, k] * xi[k]
            xn[j] = a + Gy[j] * psi + Gu[j] * u
        for j in range(nx):
            xi[j] = xn[j]
    u = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
    if valve_on:
        u = valve_inverse(u, tab)
    out[0] = u
    out[1] = d
    return 0


def deadband_table(o: float) -> np.ndarray:
    """``kernel.valve_inverse``'s table of the deadband compensation of overlap ``o`` [-]
    (none for o = 0)."""
    tab = np.zeros(COMP_WIDTH)
    if o > 0.0:
        tab[0] = 2.0
        tab[1:3] = (0.0, 1.0)
        tab[1 + NTABMAX: 3 + NTABMAX] = (float(o), 1.0)
    return tab


def valve_table(joint) -> np.ndarray:
    """``kernel.valve_inverse``'s table of the inverse of a valve's static opening curve
    (``circuit.metering_opening``: ``spool_overlap`` o, then ``metering_spool`` s_k ->
    ``metering_area`` A_k): knots (A_k, o + (1 - o) s_k), with A(1) = 1 added when the table
    stops short of full stroke. A linear valve without overlap gets none. ValueError when the
    curve is not strictly increasing (it has no inverse)."""
    o = float(joint.spool_overlap)
    ts = [float(v) for v in joint.metering_spool]
    ta = [float(v) for v in joint.metering_area]
    if not ts:
        return deadband_table(o)
    if ts[-1] < 1.0:
        ts.append(1.0)
        ta.append(ta[-1])
    if len(ts) > NTABMAX or ts[0] != 0.0 or ta[0] != 0.0 or any(b <= a for a, b in zip(ta, ta[1:])):
        raise ValueError(f"valve_compensation: the opening curve {list(zip(ts, ta))} is not strictly increasing "
                         "from (0, 0) (no inverse)")
    tab = np.zeros(COMP_WIDTH)
    tab[0] = len(ts)
    tab[1:1 + len(ts)] = ta
    tab[1 + NTABMAX:1 + NTABMAX + len(ts)] = [o + (1.0 - o) * v for v in ts]
    return tab



@numba.njit(**_JIT)
def link_scale(q, tab):
    """The link-gain schedule's scale at joint angle ``q`` [rad]: linear between the table's
    points (held at the ends), from ``tab[LINK0:]`` (one row of ``linear_step``'s ``comp``)."""
    m = int(tab[LINK0])
    x = (q - tab[LINK0 + 1]) * tab[LINK0 + 2]
    if x <= 0.0:
        return tab[LINK0 + 3]
    if x >= m - 1:
        return tab[LINK0 + 2 + m]
    i = int(x)
    f = x - i
    return tab[LINK0 + 3 + i] * (1.0 - f) + tab[LINK0 + 4 + i] * f


def link_table(tab: np.ndarray, theta_lo: float, theta_hi: float, scale) -> np.ndarray:
    """``tab`` (a ``comp`` row) with the link-gain schedule ``scale`` (m values [-] on an even
    grid from ``theta_lo`` to ``theta_hi`` [rad]) filled in."""
    scale = np.asarray(scale, float)
    m = len(scale)
    if not (2 <= m <= NLINK) or not np.all(np.isfinite(scale)) or np.any(scale <= 0.0) or not theta_hi > theta_lo:
        raise ValueError(f"link-gain schedule: {m} positive scales (2..{NLINK}) over a range, got {scale!r}")
    out = np.array(tab, float)
    out[LINK0] = m
    out[LINK0 + 1] = theta_lo
    out[LINK0 + 2] = (m - 1) / (theta_hi - theta_lo)
    out[LINK0 + 3:LINK0 + 3 + m] = scale
    return out


@numba.njit(**_JIT)
def linear_step(z, H, G, out, xnext, nx, iu, active, comp):
    """One update of N stacked controllers (paper Fig. 7 as one discrete linear system).

    Per controller s (``active[s]`` true): ``out = H z[:nin]`` (rows: v = c − d̂ (3), d̂ (3)),
    ``u = sat(v)`` to [-1, 1] written into ``out[:, :3]`` and ``z[iu:iu + 3]``, then
    ``ξ ← G z`` (the first ``nx`` entries of z). ``z`` (N, nin + 3) holds
    [ξ (nx), q (3), θ_r (3), θ̇_r (3), θ̈_r (3), 1, u (3)] with the measured angles and the
    reference already filled in. ``comp`` (N, 3, COMP_WIDTH): a joint whose table has n > 0
    gets the valve compensation (:func:`valve_inverse`: the deadband, or the whole opening
    curve) on its valve command ``out``; the DOB (z) keeps the saturated u, the command of the
    compensated valve's linear model. A joint with a link-gain schedule (``comp[.., LINK0]`` > 0)
    sends the valve sat(s(θ) u) (s = :func:`link_scale` at the measured angle θ) and its DOB sees
    sat(s u) / s, the command in the model's units the valve carries out (anti-windup)."""
    for s in range(z.shape[0]):
        if active[s]:
            linear_member(s, z, H, G, out, xnext, nx, iu, comp, out, False)
    return 0


@numba.njit(**_JIT)
def linear_member(s, z, H, G, out, xnext, nx, iu, comp, resid, use_resid):
    """Controller s's update of :func:`linear_step`. With ``use_resid`` a residual ``resid[s]``
    (3,) is added to its saturated command v: the valve gets sat(v + resid) through the same
    compensation and the observer's u is that command, the one applied (the batch session's
    residual mode, ``batch_loop._residual_control``)."""
    nin = H.shape[2]
    for r in range(6):
        acc = 0.0
        for j in range(nin):
            acc += H[s, r, j] * z[s, j]
        out[s, r] = acc
    for r in range(3):
        v = out[s, r]
        v = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
        if use_resid:
            v = v + resid[s, r]
            v = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
        w = v  # what the valve carries out, before the inverse of its curve
        if comp[s, r, LINK0] > 0.0:
            sc = link_scale(z[s, nx + r], comp[s, r])
            w = v * sc
            w = 1.0 if w > 1.0 else (-1.0 if w < -1.0 else w)
            v = w / sc
        z[s, iu + r] = v  # the DOB's u (the column is unused without observer states)
        out[s, r] = valve_inverse(w, comp[s, r]) if comp[s, r, 0] > 0.0 else w
    if nx:
        for r in range(nx):
            acc = 0.0
            for j in range(nin + 3):
                acc += G[s, r, j] * z[s, j]
            xnext[s, r] = acc
        for r in range(nx):
            z[s, r] = xnext[s, r]
    return 0


def machine_circuit(params) -> bool:
    """Whether any element of the machine circuit is on (then the plant runs :func:`_circuit_one`;
    the Stribeck seal friction is :func:`seal_friction_step`, outside the circuit)."""
    sp, oil = params.supply, params.oil
    if sp.mode != "ideal" or sp.check_valves or params.engine.model != "none" or oil.air_fraction > 0.0 or oil.hose_bulk_modulus > 0.0:
        return True
    return any(j.spool_overlap > 0.0 or len(j.metering_spool) > 0 or j.spool_natural_frequency > 0.0
               or j.internal_leakage > 0.0 or j.external_leakage > 0.0 or pilot_stage(j) for j in params.joints)


def pilot_stage(joint) -> bool:
    """Whether a joint's valve is pilot-operated (any of pilot_delay, pilot_time_constant,
    spool_max_speed on; issue 18 item 4)."""
    return joint.pilot_delay > 0.0 or joint.pilot_time_constant > 0.0 or joint.spool_max_speed > 0.0


#: rows of the pilot-delay ring in a plant's state when any joint has a delay: a fixed capacity,
#: so a plant's state has the same shape at every dt (the ring's used length is simc[RLEN]);
#: a delay of at most RING_ROWS - 1 steps (0.51 s at 0.5 ms)
RING_ROWS = 1024


def ring_length(params, dt: float) -> int:
    """The used length of a plant's pilot-delay ring at MuJoCo step ``dt`` [s]: the longest delay
    in steps (round(pilot_delay / dt)) + 1, or 0 when no joint has a delay. A delay the ring
    cannot hold is a ``UserError`` naming the field."""
    from ..errors import UserError

    d = 0
    for name, j in zip(JOINTS, params.joints):
        k = int(round(j.pilot_delay / dt))
        if k >= RING_ROWS:
            raise UserError(f"{name}.pilot_delay: {j.pilot_delay:g} s is {k} steps of {dt:g} s; at most "
                            f"{RING_ROWS - 1} steps")
        d = max(d, k)
    return d + 1 if d > 0 else 0


def state_rows(params, dt: float) -> int:
    """The state rows a plant needs (``state`` (N, rows, 3)): NSTATE, + RING_ROWS with a pilot delay."""
    return NSTATE + (RING_ROWS if ring_length(params, dt) else 0)


def stribeck(params) -> bool:
    """Whether any cylinder's seal friction has a static level above its Coulomb level."""
    return any(j.static_friction > j.seal_friction for j in params.joints)


def constants(params, dt: float, valve_sign, *, machine: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(cyl (nf, NCYL), simc (NSIM,)) of one plant (nf = 3, 4 with the swing (:func:`has_swing`): the
    swing motor's row :func:`swing_row` last): ``params`` (Params), MuJoCo step ``dt`` [s] (the
    spool gain and the dt-scaled constants are of one hydraulic sub-step, dt / plant.hydraulic_substeps),
    ``valve_sign`` (3,) +1 where extending the cylinder raises the joint angle. ``machine``
    forces the circuit body on or off (default: on when an element is, :func:`machine_circuit`)."""
    pl, sp, oil = params.plant, params.supply, params.oil
    root = math.sqrt(2.0 / pl.density)
    nsub = pl.hydraulic_substeps
    h = dt / nsub if nsub >= 1 else dt  # the hydraulic update's step: a sub-step, or (0) the whole step
    cyl = np.zeros((3, NCYL))
    for i, j in enumerate(params.joints):
        k = pl.discharge_coefficient * j.orifice_width * j.max_spool_stroke * root
        cyl[i, A1], cyl[i, A2] = j.head_area, j.rod_area
        cyl[i, Z], cyl[i, ZS] = j.closed_length, j.closed_length + j.stroke
        cyl[i, V01], cyl[i, V02] = j.dead_volume_head, j.dead_volume_rod
        cyl[i, K], cyl[i, KR] = k, k * j.rod_port_ratio
        cyl[i, KRO] = k * (j.rod_meter_out_ratio if j.rod_meter_out_ratio > 0.0 else j.rod_port_ratio)
        cyl[i, KHO] = k * j.head_meter_out_ratio if j.head_meter_out_ratio > 0.0 else k
        cyl[i, GAIN] = 1.0 - math.exp(-h / j.spool_time_constant)
        cyl[i, SIGN] = 1.0 if valve_sign[i] > 0 else -1.0
        cyl[i, WN], cyl[i, ZETA] = j.spool_natural_frequency, j.spool_damping
        cyl[i, OVERLAP] = j.spool_overlap
        nt = len(j.metering_spool)
        if nt > NTABMAX:
            raise ValueError(f"metering table: at most {NTABMAX} points, got {nt}")
        cyl[i, NTAB] = nt
        cyl[i, TS0:TS0 + nt] = j.metering_spool
        cyl[i, TA0:TA0 + nt] = j.metering_area
        cyl[i, CINT], cyl[i, CEXT] = j.internal_leakage, j.external_leakage
        cyl[i, VH1], cyl[i, VH2] = oil.hose_fraction * j.dead_volume_head, oil.hose_fraction * j.dead_volume_rod
        cyl[i, FC], cyl[i, FS] = j.seal_friction, max(j.seal_friction, j.static_friction)
        cyl[i, VSTR] = j.stribeck_velocity
        if j.pilot_time_constant > 0.0 or j.spool_max_speed > 0.0:  # validated: spool_natural_frequency > 0
            cyl[i, PON] = 1.0
            cyl[i, PHI0:PHI0 + 9] = pilot_transition(j.pilot_time_constant, j.spool_natural_frequency,
                                                     j.spool_damping, h)
            cyl[i, VMAX] = j.spool_max_speed
        cyl[i, DSTEPS] = int(round(j.pilot_delay / dt))
        cyl[i, PREL] = pl.relief_pressure
    if has_swing(params):
        cyl = np.vstack([cyl, swing_row(params, cyl[0])])
    simc = np.zeros(NSIM)
    simc[DT_BULK], simc[BULK] = h * pl.bulk_modulus, pl.bulk_modulus
    simc[PS], simc[PT] = pl.supply_pressure, pl.tank_pressure
    simc[PLO], simc[PHI] = pl.vapour_pressure, pl.relief_pressure
    simc[DP_TR], simc[SQRT_DP_TR] = pl.laminar_transition_pressure, math.sqrt(pl.laminar_transition_pressure)
    simc[MACHINE] = float(machine_circuit(params) if machine is None else machine)
    simc[MODE] = SUPPLY_MODES.index(sp.mode)
    simc[QMAX], simc[VSUP], simc[TAUP] = sp.max_flow, sp.volume, sp.displacement_time_constant
    simc[BAND], simc[MARGIN], simc[CUTOFF] = sp.regulator_band, sp.ls_margin, sp.pressure_cutoff
    simc[PMAIN], simc[GREL], simc[CLEAK] = sp.main_relief_pressure, sp.max_flow / sp.relief_override, sp.leakage
    simc[COMP], simc[CHECK] = float(sp.compensator == "post"), float(sp.check_valves)
    simc[AIR], simc[NPOLY], simc[PATM] = oil.air_fraction, oil.polytropic_index, oil.atmospheric_pressure
    simc[KHOSE], simc[HOSEF], simc[DT] = oil.hose_bulk_modulus, oil.hose_fraction, h
    simc[NSUB] = nsub
    simc[RLEN] = ring_length(params, dt)
    en = params.engine
    if en.model != "none" and simc[MACHINE] != 0.0 and sp.mode != "ideal":  # an ideal source has no pumps to drive
        t_r = en.rated_power / en.rated_speed
        simc[ENG] = 1.0
        simc[WNL] = en.rated_speed * (1.0 + en.droop)
        simc[KGOV] = t_r / (en.droop * en.rated_speed)
        simc[TRATED] = t_r
        simc[JENG] = en.inertia
        simc[TLIM] = en.pump_power_fraction * t_r
        simc[WSTALL] = en.stall_speed
    return cyl, simc


def has_swing(params) -> bool:
    """Whether the plant has the swing joint and motor (``plant.model = "machine_swing"``): a 4th
    row in its constants and state."""
    return params.plant.model == "machine_swing"


def swing_row(params, boom_row: np.ndarray) -> np.ndarray:
    """The swing motor's constants (NCYL,): a rotary row (``ROT``) of displacement
    D = D_m i / (2 pi) [m^3/rad] on both ports, port volumes ``swing.port_volume`` (their hose
    share as the cylinders'), its own spool orifice ``swing.orifice_width`` (the same edge both
    ways: a symmetric motor spool), cross-port relief ``swing.relief_pressure``, leakage across the
    motor ``swing.leakage``; the valve's dynamics, pilot stage, overlap and metering curve those of
    ``boom_row`` (the same valve block)."""
    sw, pl, oil = params.swing, params.plant, params.oil
    row = boom_row.copy()
    d = sw.displacement_per_rad
    k = pl.discharge_coefficient * sw.orifice_width * params.boom.max_spool_stroke * math.sqrt(2.0 / pl.density)
    row[A1] = row[A2] = d
    row[Z], row[ZS] = 0.0, 0.0
    row[V01] = row[V02] = sw.port_volume
    row[K] = row[KR] = row[KRO] = row[KHO] = k
    row[SIGN] = 1.0
    row[CINT], row[CEXT] = sw.leakage, 0.0
    row[VH1] = row[VH2] = oil.hose_fraction * sw.port_volume
    row[FC] = row[FS] = 0.0  # the motor's and the bearing's friction: the swing joint's (models.build_spec)
    row[VSTR] = 1.0
    row[ROT] = 1.0
    row[PREL] = sw.relief_pressure
    return row


def engine_start(simc, p_s: float, q_pump: float) -> tuple[float, float]:
    """(engine speed [rad/s], displacement factor) of the steady start: the speed where the
    governor's torque T_r (w_nl - w)/(droop w_r) balances the standby pump power p_s q_pump
    (circuit.engine_speed_step's steady state, the droop line's root nearest w_nl), and the
    factor w_nl / w by which the displacement grows so the pumps still deliver ``q_pump``.
    Without an engine: (NaN, 1)."""
    if simc[ENG] == 0.0:
        return math.nan, 1.0
    wnl, k = float(simc[WNL]), float(simc[KGOV])
    p = p_s * q_pump
    disc = wnl * wnl - 4.0 * p / k
    w = 0.5 * (wnl + math.sqrt(disc)) if disc > 0.0 else 0.5 * wnl
    return w, wnl / w


def supply_start(simc) -> tuple[float, float]:
    """(p_supply [Pa], displacement [-]) at the start of a run with every valve closed: the
    pumps' steady standby state (``circuit.supply_steady_state``), so a run starts without a
    pump transient; the ideal source: (P_s, 1)."""
    mode = int(simc[MODE])
    if simc[MACHINE] == 0.0 or mode == MODE_IDEAL:
        return float(simc[PS]), 1.0
    ps, eps = supply_steady_state(mode, simc[PT], simc[PS], simc[MARGIN], simc[CUTOFF], simc[BAND], simc[QMAX], 0.0,
                                  simc[CLEAK], simc[PT], simc[PMAIN], simc[GREL])
    return float(ps), float(eps)


# -- the batch engine's step: every kernel of one step in one call (one GIL release) -----------
@numba.njit(**_JIT)
def controller_inputs(z, iq, t, sensed, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row):
    """The stacked controllers' input vector z (:func:`linear_step`) of every simulation at
    time ``t`` [s]: the sensed angles and the row (angles, rates, accelerations) of its
    tabulated reference (``ref_tab[ref_of[s]]``, every ``ref_period[s]`` s, held after
    ``ref_end[s]`` at ``hold_row[s]``)."""
    for s in range(z.shape[0]):
        controller_input(s, z, iq, t, sensed, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row)
    return 0


@numba.njit(**_JIT)
def controller_input(s, z, iq, t, sensed, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row):
    """Simulation s's row of :func:`controller_inputs` at its time ``t`` [s]."""
    for c in range(3):
        z[s, iq + c] = sensed[s, c]
    k = min(np.int64(np.rint(t / ref_period[s])), ref_last[s])
    if t > ref_end[s]:
        k = hold_row[s]
    for c in range(9):
        z[s, iq + 3 + c] = ref_tab[ref_of[s], k, c]
    return 0


@numba.njit(**_JIT)
def controller_outputs(active, out, z, iq, cmd, ref, dhat):
    """The valve commands, reference angles and load estimates of the stepped controllers."""
    for s in range(out.shape[0]):
        if active[s]:
            controller_output(s, out, z, iq, cmd, ref, dhat)
    return 0


@numba.njit(**_JIT)
def controller_output(s, out, z, iq, cmd, ref, dhat):
    """Simulation s's valve commands, reference angles and load estimates (:func:`controller_outputs`)."""
    for c in range(3):
        cmd[s, c] = out[s, c]
        ref[s, c] = z[s, iq + 3 + c]
        dhat[s, c] = out[s, 3 + c]
    return 0


@numba.njit(**_JIT)
def gather_columns(row, rec, i, keep, status):
    """Step ``i``'s kept columns ``keep`` of every running simulation's scratch row
    ``row`` (N, 1, WIDTH) into the record ``rec`` (N, steps, len(keep))."""
    for s in range(row.shape[0]):
        if status[s] != 0:
            continue
        r = rec[s, i]
        for c in range(keep.shape[0]):
            r[c] = row[s, 0, keep[c]]
    return 0


@numba.njit(**_JIT)
def batch_step(i, t, control, sample_row, delayed, qpos, qvel, state, hist, sens, noise, sensed, status, active,
               z, iq, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row, H, G, ctl_out, xnext, nx, iu, comp,
               cmd, ref, dhat, ten_len, ten_vel, cyl, simc, forces, friction, any_load, tables, tip, com, xfrc,
               rec, row_i, damping, compact, rec_kept, keep):
    """One step of the batch engine between ``mj_step1`` and ``mj_step2`` (``batch_loop.run_steps``),
    in the order of ``Simulator.run``:
    with ``control``, sensors (noise row ``sample_row``) and the stacked controllers; else, with
    ``delayed`` sensors, their ring; hydraulics and seal friction (``friction``) into
    ``forces`` (N, 3) (the caller puts them into each running simulation's ctrl);
    the tip load ``tables[i]`` (``any_load``) and the record row (``row_i`` of ``rec``, or with
    ``compact`` a scratch row whose ``keep`` columns go to ``rec_kept[i]``). The same kernels
    as one call each, so the same numbers."""
    if control:
        sensors_step(i, sample_row, True, qpos, qvel, state, hist, sens, noise, sensed, status, active)
        controller_inputs(z, iq, t, sensed, ref_tab, ref_of, ref_period, ref_last, ref_end, hold_row)
        linear_step(z, H, G, ctl_out, xnext, nx, iu, active, comp)
        controller_outputs(active, ctl_out, z, iq, cmd, ref, dhat)
    elif delayed:
        sensors_step(i, 0, False, qpos, qvel, state, hist, sens, noise, sensed, status, active)
    hydraulics_step(cmd, ten_len, state, cyl, simc, status, forces)
    if friction:
        seal_friction_step(ten_vel, cyl, status, forces)
    fext = tables[i]
    if any_load:
        apply_tip_force(fext, tip, com, xfrc)
    record_rows(rec, row_i, t, qpos, qvel, tip, ten_len, ten_vel, state, cmd, fext, ref, dhat, damping, status, sensed)
    if compact:
        gather_columns(rec, rec_kept, i, keep, status)
    return 0
