"""References for the closed loop: the paper's straight-line tip task (section 5) and
joint-space references from CSV. A reference is callable: ``ref(t) -> (theta, theta_dot,
theta_ddot)``, each (3,) in rad, rad/s, rad/s^2, tabulated on the controller's time grid."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import JOINTS
from ..errors import UserError
from .kinematics import Kinematics


def quintic(tau):
    """Position, velocity and acceleration of 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1]
    (zero velocity and acceleration at both ends), derivatives per unit tau."""
    tau = np.clip(tau, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


class JointReference:
    """A joint-space reference tabulated at ``period``; beyond its end it holds the last value."""

    def __init__(self, t, theta, theta_d, theta_dd, tip=None, description=""):
        self.t = np.asarray(t, dtype=float)
        self.theta, self.theta_d, self.theta_dd = (np.asarray(a, dtype=float) for a in (theta, theta_d, theta_dd))
        self.tip = None if tip is None else np.asarray(tip, dtype=float)  # (N, 2) Cartesian reference
        if len(self.t) < 2:
            raise UserError("trajectory: duration + hold is shorter than one controller period")
        self.period = float(self.t[1] - self.t[0])
        self.description = description
        self._zero = np.zeros(3)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def index(self, t: float) -> int:
        return min(max(int(round(t / self.period)), 0), len(self.t) - 1)

    def __call__(self, t: float):
        k = self.index(t)
        if t > self.t[-1] + 0.5 * self.period:  # holding the end point
            return self.theta[-1], self._zero, self._zero
        return self.theta[k], self.theta_d[k], self.theta_dd[k]

    def _interp(self, times, table):
        times = np.asarray(times, dtype=float)
        return np.stack([np.interp(times, self.t, table[:, i]) for i in range(table.shape[1])], axis=-1)

    def at(self, times):
        """Reference angles (N, 3) at arbitrary times (e.g. a run record's ``t``), interpolated
        linearly between grid points (error ~ theta_ddot period^2 / 8, < 1e-7 rad here)."""
        return self._interp(times, self.theta)

    def tip_at(self, times):
        """Cartesian tip reference (N, 2) [m] at arbitrary times."""
        return self._interp(times, self.tip)


def jacobians(kin: Kinematics, theta) -> np.ndarray:
    """(n, 3, 3) d(x, z, phi)/dq at the poses ``theta`` (n, 3): ``Kinematics.jacobian`` batched."""
    ph = np.cumsum(theta, axis=1)
    # sum over the links beyond each joint: reversed cumulative sums
    sx = np.cumsum((kin.L * np.sin(ph))[:, ::-1], axis=1)[:, ::-1]
    cz = np.cumsum((kin.L * np.cos(ph))[:, ::-1], axis=1)[:, ::-1]
    J = np.empty((len(theta), 3, 3))
    J[:, 0, :] = -sx
    J[:, 1, :] = cz
    J[:, 2, :] = 1.0
    return J


def joint_rates(kin: Kinematics, theta, t, vel, acc):
    """Joint rates and accelerations (n, 3) along a joint path ``theta`` (n, 3) whose tip moves
    with Cartesian rates ``vel`` and ``acc`` (n, 3): (x, z, phi) per s and per s^2. Batched 3x3
    solves ``J theta_dot = vel``, ``J theta_ddot = acc - Jdot theta_dot``. Raises ``UserError``
    with the time of the first singular pose."""
    J = jacobians(kin, theta)
    bad = np.flatnonzero(np.abs(np.linalg.det(J)) < 1e-6)
    if bad.size:
        raise UserError(f"trajectory: passes through a singular pose at t = {t[bad[0]]:.3f} s")
    theta_d = np.linalg.solve(J, np.asarray(vel, dtype=float)[..., None])[..., 0]
    w2 = np.cumsum(theta_d, axis=1) ** 2
    ph = np.cumsum(theta, axis=1)
    jdot_qd = np.zeros_like(theta_d)
    jdot_qd[:, 0] = -np.sum(kin.L * w2 * np.cos(ph), axis=1)
    jdot_qd[:, 1] = -np.sum(kin.L * w2 * np.sin(ph), axis=1)
    theta_dd = np.linalg.solve(J, (np.asarray(acc, dtype=float) - jdot_qd)[..., None])[..., 0]
    return theta_d, theta_dd


def _end_points(start, end, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """``start``, ``end`` as (2,) arrays [m], checked with ``duration`` [s] (a ``UserError`` naming the key)."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    if start.shape != (2,) or end.shape != (2,) or not np.all(np.isfinite([*start, *end])):
        raise UserError("trajectory.start/end: expected [x, z] in metres")
    if not (duration > 0 and math.isfinite(duration)):
        raise UserError(f"trajectory.duration: must be > 0 s, got {duration}")
    return start, end


def _joints_of_tip_path(kin: Kinematics, t, tip, vel, acc, bucket_angle: float, elbow: str):
    """(theta, theta_d, theta_dd) (n, 3) of a tip path (n, 2) [m] with its velocity and acceleration at
    constant bucket angle [rad]: inverse kinematics, the joint range checked, rates by the inverse Jacobian."""
    n = len(t)
    phi = np.full(n, bucket_angle)
    try:
        theta = kin.ik(tip[:, 0], tip[:, 1], phi, elbow)
    except UserError as exc:
        raise UserError(f"trajectory: {exc}") from None
    kin.check_range(theta, where="trajectory: ")
    zeros = np.zeros(n)
    theta_d, theta_dd = joint_rates(kin, theta, t, np.stack([vel[:, 0], vel[:, 1], zeros], axis=1),
                                    np.stack([acc[:, 0], acc[:, 1], zeros], axis=1))
    return theta, theta_d, theta_dd


def straight_line(kin: Kinematics, start, end, duration: float, bucket_angle: float, *,
                  period: float = 1e-3, hold: float = 0.0, elbow: str = "down") -> JointReference:
    """Tip on the straight line ``start -> end`` (x, z in m) in ``duration`` s with quintic
    timing and constant bucket angle to the ground ``bucket_angle`` [rad], then ``hold`` s at
    the end. Joint rates from the inverse Jacobian; rejects unreachable or out-of-range paths."""
    start, end = _end_points(start, end, duration)
    n = int(round((duration + hold) / period)) + 1
    t = np.arange(n) * period
    s, ds, dds = quintic(t / duration)
    d = end - start
    tip = start + s[:, None] * d
    vel = (ds / duration)[:, None] * d
    acc = (dds / duration**2)[:, None] * d
    theta, theta_d, theta_dd = _joints_of_tip_path(kin, t, tip, vel, acc, bucket_angle, elbow)
    desc = (f"straight line ({start[0]:.2f}, {start[1]:.2f}) -> ({end[0]:.2f}, {end[1]:.2f}) m in {duration:g} s, "
            f"bucket {math.degrees(bucket_angle):.1f} deg, quintic")
    return JointReference(t, theta, theta_d, theta_dd, tip=tip, description=desc)


def circular_arc(kin: Kinematics, start, end, sagitta: float, duration: float, bucket_angle: float, *,
                 period: float = 1e-3, hold: float = 0.0, elbow: str = "down") -> JointReference:
    """Tip on the circular arc from ``start`` to ``end`` (x, z in m) whose midpoint lies
    ``sagitta`` m from the chord's midpoint, to the left of start -> end (negative: to the right;
    0 is :func:`straight_line`), the angle along the arc timed by the quintic over ``duration`` s,
    constant bucket angle ``bucket_angle`` [rad], then ``hold`` s at the end."""
    if sagitta == 0.0:
        return straight_line(kin, start, end, duration, bucket_angle, period=period, hold=hold, elbow=elbow)
    start, end = _end_points(start, end, duration)
    if not math.isfinite(sagitta):
        raise UserError(f"trajectory.sagitta: must be finite, got {sagitta}")
    d = end - start
    chord = float(np.hypot(*d))
    if not chord > 0:
        raise UserError("trajectory.sagitta: an arc needs start != end")
    normal = np.array([-d[1], d[0]]) / chord  # the chord turned +90 deg (counter-clockwise in x-z)
    h = abs(float(sagitta))
    radius = (chord**2 / 4 + h**2) / (2 * h)
    centre = 0.5 * (start + end) + (sagitta - math.copysign(radius, sagitta)) * normal
    a0 = math.atan2(start[1] - centre[1], start[0] - centre[0])
    sweep = -math.copysign(2 * math.atan2(chord / 2, radius - h), sagitta)  # through the arc's midpoint
    n = int(round((duration + hold) / period)) + 1
    t = np.arange(n) * period
    s, ds, dds = quintic(t / duration)
    ang = a0 + sweep * s
    w = sweep * ds / duration  # angular rate along the arc [rad/s]
    alpha = sweep * dds / duration**2
    c, sn = np.cos(ang), np.sin(ang)
    tip = centre + radius * np.stack([c, sn], axis=1)
    vel = radius * w[:, None] * np.stack([-sn, c], axis=1)
    acc = radius * (alpha[:, None] * np.stack([-sn, c], axis=1) - (w**2)[:, None] * np.stack([c, sn], axis=1))
    theta, theta_d, theta_dd = _joints_of_tip_path(kin, t, tip, vel, acc, bucket_angle, elbow)
    desc = (f"circular arc ({start[0]:.2f}, {start[1]:.2f}) -> ({end[0]:.2f}, {end[1]:.2f}) m, sagitta "
            f"{sagitta:g} m (radius {radius:.2f} m) in {duration:g} s, bucket {math.degrees(bucket_angle):.1f} deg, quintic")
    return JointReference(t, theta, theta_d, theta_dd, tip=tip, description=desc)


DIG_PHASES = ("approach", "penetrate", "drag", "curl", "lift")


#: the longest reference a dig cycle tabulates [samples] (1e7: 2.8 h at 1 kHz, far beyond what a run can hold)
MAX_REFERENCE_SAMPLES = 10_000_000


def dig_cycle(kin: Kinematics, waypoints, bucket_angles, durations, *, phases=DIG_PHASES, drag: str = "drag",
              period: float = 1e-3, hold: float = 0.0, elbow: str = "down"):
    """A dig cycle through tip waypoints: phase ``k`` moves the tip on the straight line
    ``waypoints[k] -> waypoints[k + 1]`` (x, z in m) and the bucket angle to the ground from
    ``bucket_angles[k]`` to ``bucket_angles[k + 1]`` [rad], both with the quintic timing over
    ``durations[k]`` s (rest at every waypoint), then ``hold`` s at the last one.

    The default phases are approach, penetrate, drag (the bucket angle must stay constant: the
    paper's "constant angle excavating"), curl, lift. Returns ``(reference, phase_times)``,
    ``phase_times`` a dict ``name -> (t_start, t_end)`` [s] (also ``reference.phases``).
    Rejects waypoints out of reach, joint-range violations and singular poses (``UserError``).
    """
    P = len(phases)
    try:
        wp = np.array(waypoints, dtype=float)
        ang = np.array(bucket_angles, dtype=float)
        dur = np.array(durations, dtype=float)
    except (TypeError, ValueError):
        raise UserError("trajectory.waypoints: expected numbers ([[x, z], ...] m, angles, durations s)") from None
    if wp.shape != (P + 1, 2) or not np.all(np.isfinite(wp)):
        raise UserError(f"trajectory.waypoints: expected {P + 1} points [x, z] in metres "
                        f"(phases {', '.join(phases)}), got shape {wp.shape}")
    if ang.shape != (P + 1,) or not np.all(np.isfinite(ang)):
        raise UserError(f"trajectory.bucket_angles_deg: expected {P + 1} angles, one per waypoint, got {ang.size}")
    if dur.shape != (P,) or not np.all(np.isfinite(dur)) or np.any(dur <= 0):
        raise UserError(f"trajectory.durations: expected {P} durations > 0 s, one per phase, got {dur.tolist()}")
    if not (hold >= 0 and math.isfinite(hold)):
        raise UserError(f"trajectory.hold: must be >= 0 s, got {hold}")
    short = [k for k in range(P) if dur[k] < period]
    if short:  # a phase must last at least one reference sample (its quintic's accelerations grow as 1/T^2)
        raise UserError(f"trajectory.durations[{short[0]}]: {dur[short[0]]:g} s is shorter than the reference grid's step "
                        f"({period:g} s)")
    if (dur.sum() + hold) / period > MAX_REFERENCE_SAMPLES:
        raise UserError(f"trajectory.durations: the cycle lasts {dur.sum() + hold:.4g} s, more than "
                        f"{MAX_REFERENCE_SAMPLES * period:g} s of reference at {period:g} s")
    if drag in phases:
        k = phases.index(drag)
        if abs(ang[k] - ang[k + 1]) > 1e-12:
            raise UserError(f"trajectory.bucket_angles_deg: the {drag} phase keeps the bucket angle constant, "
                            f"but waypoints {k} and {k + 1} have {math.degrees(ang[k]):.2f} and "
                            f"{math.degrees(ang[k + 1]):.2f} deg")
    for k in range(P + 1):
        try:
            kin.ik(wp[k, 0], wp[k, 1], ang[k], elbow)
        except UserError:
            raise UserError(f"trajectory.waypoints: waypoint {k} ({wp[k, 0]:.3f}, {wp[k, 1]:.3f}) m is out of reach "
                            f"with bucket angle {math.degrees(ang[k]):.1f} deg") from None
    bounds = np.concatenate([[0.0], np.cumsum(dur)])
    n = int(round((bounds[-1] + hold) / period)) + 1
    t = np.arange(n) * period
    ph = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, P - 1)
    s, ds, dds = quintic((t - bounds[ph]) / dur[ph])
    dp = np.concatenate([wp[1:] - wp[:-1], (ang[1:] - ang[:-1])[:, None]], axis=1)[ph]  # (n, 3): dx, dz, dphi
    start = np.concatenate([wp[:-1], ang[:-1, None]], axis=1)[ph]
    pose = start + s[:, None] * dp
    vel = (ds / dur[ph])[:, None] * dp
    acc = (dds / dur[ph] ** 2)[:, None] * dp
    try:
        theta = kin.ik(pose[:, 0], pose[:, 1], pose[:, 2], elbow)
    except UserError as exc:
        raise UserError(f"trajectory: {exc}") from None
    kin.check_range(theta, where="trajectory: ")
    theta_d, theta_dd = joint_rates(kin, theta, t, vel, acc)
    phase_times = {name: (float(bounds[k]), float(bounds[k + 1])) for k, name in enumerate(phases)}
    desc = (f"dig cycle {' / '.join(phases)} in {bounds[-1]:g} s through "
            + " -> ".join(f"({x:.2f}, {z:.2f})" for x, z in wp) + " m")
    ref = JointReference(t, theta, theta_d, theta_dd, tip=pose[:, :2], description=desc)
    ref.phases = phase_times
    ref.bucket_angle = pose[:, 2]
    return ref, phase_times


def dig_cycle_from_config(kin: Kinematics, tr: dict, *, period: float = 1e-3):
    """``dig_cycle`` from the scenario's ``[trajectory]`` table: ``waypoints`` [[x, z], ...] m,
    ``bucket_angles_deg``, ``durations`` s, optional ``hold`` s and ``elbow`` (docs/soil.md)."""
    for key in ("waypoints", "bucket_angles_deg", "durations"):
        if key not in tr:
            raise UserError(f"trajectory.{key}: required for a dig cycle")
    try:
        angles = [math.radians(float(a)) for a in tr["bucket_angles_deg"]]
    except (TypeError, ValueError):
        raise UserError(f"trajectory.bucket_angles_deg: expected a list of numbers, got {tr['bucket_angles_deg']!r}") from None
    return dig_cycle(kin, tr["waypoints"], angles, tr["durations"], period=period,
                     hold=float(tr.get("hold", 0.0)), elbow=tr.get("elbow", "down"))


def phase_mask(phases: dict, times, name: str) -> np.ndarray:
    """Boolean mask of the samples ``times`` [s] inside phase ``name`` (its closed interval)."""
    t0, t1 = phases[name]
    times = np.asarray(times, dtype=float)
    return (times >= t0 - 1e-12) & (times <= t1 + 1e-12)


def from_csv(path: str | Path, kin: Kinematics, *, period: float = 1e-3, hold: float = 0.0) -> JointReference:
    """Joint-space reference from CSV rows ``t, boom, arm, bucket`` (rad; or ``boom_deg``...
    headers in degrees), interpolated by a C2 cubic spline on the controller grid."""
    from scipy.interpolate import CubicSpline

    from ..fileio import csv_rows, read_text
    from ..plant.sim import MAX_STEPS

    path = Path(path)
    rows = csv_rows(read_text(path, "reference file"), str(path))
    header = [c.strip() for c in rows[0]] if rows else []
    if header == ["t", *JOINTS]:
        scale = 1.0
    elif header == ["t", *(f"{j}_deg" for j in JOINTS)]:
        scale = math.pi / 180
    else:
        raise UserError(f"{path}:1: header must be 't,boom,arm,bucket' (rad) or 't,boom_deg,arm_deg,bucket_deg'")
    for lineno, r in enumerate(rows[1:], start=2):
        if len(r) != 4:
            raise UserError(f"{path}:{lineno}: expected 4 columns, got {len(r)}")
    try:
        data = np.array([[float(c) for c in r] for r in rows[1:]])
    except ValueError:
        raise UserError(f"{path}: non-numeric value") from None
    if data.ndim != 2 or data.shape[0] < 4 or data.shape[1] != 4:
        raise UserError(f"{path}: need at least 4 rows of 4 columns")
    if np.any(np.diff(data[:, 0]) <= 0) or not np.all(np.isfinite(data)):
        raise UserError(f"{path}: times must increase and values be finite")
    span = data[-1, 0] - data[0, 0] + hold
    if span / period > MAX_STEPS:
        raise UserError(f"{path}: the reference lasts {span:.6g} s, {span / period:.3g} controller periods; "
                        f"at most {MAX_STEPS} steps fit in a run")
    spline = CubicSpline(data[:, 0] - data[0, 0], data[:, 1:] * scale, bc_type="clamped")
    n = int(round(span / period)) + 1
    t = np.arange(n) * period
    tt = np.minimum(t, data[-1, 0] - data[0, 0])
    theta = spline(tt)
    kin.check_range(theta, where=f"{path}: ")
    inside = (t <= data[-1, 0] - data[0, 0])[:, None]  # held (at rest) after the last row
    theta_d = spline(tt, 1) * inside
    theta_dd = spline(tt, 2) * inside
    x, z, _ = kin.fk(theta)
    return JointReference(t, theta, theta_d, theta_dd, tip=np.stack([x, z], axis=1), description=f"joint reference {path.name}")
