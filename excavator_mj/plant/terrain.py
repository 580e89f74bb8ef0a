"""The terrain the bucket digs: a 2-D height profile along x and the soil the bucket carries.

The profile is ``h[i]`` [m] at nodes ``x[i] = x_min + i dx`` (a few cm apart), each node the
top of a soil column ``dx`` long and ``width`` wide (the tool's width: the terrain is the strip
the bucket cuts). Between nodes the surface is linear; beyond the ends it is flat.

Soil moves only through the bucket (docs/soil.md, "conservation"):

- **cut**: every step the bucket tip moves from ``(xa, za)`` to ``(xb, zb)``; each node it passes
  over (``x[i]`` in ``[min(xa, xb), max(xa, xb)]``) is lowered to the tip's path there (linear
  between the two positions) when the soil stood above it. The removed volume
  ``sum (h_old - h_new) dx width`` goes into the bucket: the swept area of the cutting edge.
- **spill**: fill beyond ``capacity`` [m^3] is laid back on the nodes just ahead of the tip
  (a heap in front of the bucket).
- **dump**: the whole fill is spread evenly over the nodes of a given x range.

Every transfer adds to one side exactly what it took from the other, so ``volume() + fill``
stays constant to rounding (tests/test_terrain.py checks 1e-9 of the moved volume).

The cutting depth for the FEE is ``d = max(0, s - z_tip)`` with ``s`` the highest surface in
``[x_tip - dx, x_tip + dx]``: the undisturbed soil just ahead of the edge (the node just behind
it was cut to the tip's own height), continuous as the tip enters from above. The surface slope
for the FEE is the chord of the surface ahead of the tip (from ``dx`` to ``dx + 0.25 m``).

Per-step kernels are numba-compiled (``dig_step``, ``dig_step_batch``); ``Digging`` wraps the
soil model, the terrain and the fill for one simulation.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..errors import UserError
from .soil import SoilModel, bucket_force

SHAPES = ("flat", "slope", "trench")
CONFIG_KEYS = ("shape", "height", "x_min", "x_max", "resolution", "slope_deg", "x_ref", "trench_start",
               "trench_end", "trench_depth", "bucket_capacity", "spill_length")
DEFAULTS = {"shape": "flat", "height": -1.0, "x_min": 2.0, "x_max": 11.0, "resolution": 0.02, "slope_deg": 0.0,
            "x_ref": 6.0, "trench_start": 5.0, "trench_end": 6.0, "trench_depth": 0.5, "bucket_capacity": 1.0,
            "spill_length": 0.3}

# state vector of one simulation (float64): previous tip x, z, whether they are set, fill [m^3,
# bank volume], the last depth [m], cumulative spilled [m^3], cumulative cut [m^3], the last soil
# force's point: its distance [m] from the tip along the blade toward the pivot
_PX, _PZ, _HAS, _FILL, _DEPTH, _SPILL, _CUT, _SAPP = range(8)
STATE_SIZE = 8
SLOPE_LENGTH = 0.25  # m: the surface slope for the FEE is the chord over this length ahead of the tip


# ---------------------------------------------------------------------------------------------
# kernels

@numba.njit(cache=True)
def surface(h, x0, dx, x):
    """Surface height [m] at x (linear between nodes, flat beyond the ends)."""
    n = h.shape[0]
    f = (x - x0) / dx
    if f <= 0.0:
        return h[0]
    if f >= n - 1:
        return h[n - 1]
    i = int(f)
    t = f - i
    return (1.0 - t) * h[i] + t * h[i + 1]


@numba.njit(cache=True)
def cutting_depth(h, x0, dx, x, z):
    """Depth [m] of the tip below the highest surface within one node spacing of it (0 above)."""
    s = max(surface(h, x0, dx, x - dx), surface(h, x0, dx, x + dx))
    n = h.shape[0]
    lo = int(math.ceil((x - dx - x0) / dx))
    hi = int(math.floor((x + dx - x0) / dx))
    for i in range(max(lo, 0), min(hi, n - 1) + 1):
        if h[i] > s:
            s = h[i]
    d = s - z
    return d if d > 0.0 else 0.0


@numba.njit(cache=True)
def cut(h, x0, dx, xa, za, xb, zb):
    """Lower the nodes the tip passed over (from (xa, za) to (xb, zb)) to its path; returns the
    removed cross-section area [m^2] (times the width: the volume)."""
    n = h.shape[0]
    lo_x, hi_x = (xa, xb) if xa <= xb else (xb, xa)
    lo = int(math.ceil((lo_x - x0) / dx))
    hi = int(math.floor((hi_x - x0) / dx))
    removed = 0.0
    span = xb - xa
    for i in range(max(lo, 0), min(hi, n - 1) + 1):
        xi = x0 + i * dx
        if span != 0.0:
            t = (xi - xa) / span
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            zp = za + t * (zb - za)
        else:
            zp = za if za < zb else zb
        if h[i] > zp:
            removed += (h[i] - zp) * dx
            h[i] = zp
    return removed


@numba.njit(cache=True)
def deposit(h, x0, dx, xa, xb, area):
    """Spread ``area`` [m^2] evenly over the nodes in [xa, xb] (at least the nearest node)."""
    n = h.shape[0]
    lo_x, hi_x = (xa, xb) if xa <= xb else (xb, xa)
    lo = max(int(math.ceil((lo_x - x0) / dx)), 0)
    hi = min(int(math.floor((hi_x - x0) / dx)), n - 1)
    if hi < lo:
        k = int(round((0.5 * (lo_x + hi_x) - x0) / dx))
        lo = hi = min(max(k, 0), n - 1)
    dh = area / (dx * (hi - lo + 1))
    for i in range(lo, hi + 1):
        h[i] += dh


#: a truck-loading cycle's dump constants (``task/truck_loading.TruckLoad.dump_params``, read by
#: :func:`truck_tip_height` and :func:`truck_dump`): the soil strip's half width [m], the height the
#: soil sees off the strip [m], the bucket's bank capacity [m^3], the mouth elevations of a full and an
#: empty hold [rad], the mouth's outward normal (x, z) in the bucket frame, the truck bed's box (x0, x1,
#: y0, y1 [m], floor z [m]), the terrain's x0, dx and width [m]
(TK_HALFW, TK_HIGH, TK_CAP, TK_FULL, TK_EMPTY, TK_MOUTHX, TK_MOUTHZ, TK_BEDX0, TK_BEDX1, TK_BEDY0, TK_BEDY1,
 TK_FLOOR, TK_X0, TK_DX, TK_WIDTH) = range(15)
TRUCK_NPAR = 15


@numba.njit(cache=True)
def mouth_elevation_at(mx, mz, beta):
    """The elevation [rad] of a bucket mouth's outward normal (mx, mz) (bucket frame) at the
    pin-tip angle ``beta`` [rad] (the bucket frame's x along its pin-tip line, turned by beta about
    -y: local (x, z) -> world z = x sin beta + z cos beta)."""
    return math.asin(max(-1.0, min(1.0, mx * math.sin(beta) + mz * math.cos(beta))))


@numba.njit(cache=True)
def truck_tip_height(tip_y, tip_z, tp):
    """(on the strip?, the tip height the soil sees [m]): swung away from the soil strip (|y| beyond
    its half width) the soil sees the tip ``tp[TK_HIGH]`` high, above any ground."""
    on_strip = abs(tip_y) <= tp[TK_HALFW]
    return on_strip, (tip_z if on_strip else tp[TK_HIGH])


@numba.njit(cache=True)
def truck_dump(state, h, tp, on_strip, beta, fill_at, acc, volumes, k):
    """The truck-loading cycle's dump after a soil step (``task/truck_loading`` module docstring; the
    single run's ``TruckLoad`` and the batch's truck members call it): out of the soil (``state``'s
    depth <= 0), the fill beyond the share of the bucket's capacity its mouth's elevation at
    ``beta`` [rad] holds leaves the bucket from ``fill_at`` (3,) [m, world], into the bed
    (``acc[0]``), back onto the strip ``h`` (``acc[1]``, spread over 0.3 m) or beside it
    (``acc[2]``) [m^3 bank, cumulative]; ``acc`` into ``volumes[k]`` (a row of the load's log)."""
    fill = state[_FILL]
    if state[_DEPTH] <= 0.0 and fill > 0.0:
        e = mouth_elevation_at(tp[TK_MOUTHX], tp[TK_MOUTHZ], beta)
        share = min(max((e - tp[TK_EMPTY]) / (tp[TK_FULL] - tp[TK_EMPTY]), 0.0), 1.0)
        out = fill - share * tp[TK_CAP]
        if out > 0.0:
            state[_FILL] -= out
            x, y, z = fill_at[0], fill_at[1], fill_at[2]
            if tp[TK_BEDX0] <= x <= tp[TK_BEDX1] and tp[TK_BEDY0] <= y <= tp[TK_BEDY1] and z >= tp[TK_FLOOR]:
                acc[0] += out
            elif on_strip:
                deposit(h, tp[TK_X0], tp[TK_DX], x - 0.15, x + 0.15, out / tp[TK_WIDTH])
                acc[1] += out
            else:
                acc[2] += out
    if 0 <= k < volumes.shape[0]:
        for c in range(3):
            volumes[k, c] = acc[c]
    return 0


@numba.njit(cache=True)
def surface_slope(h, x0, dx, x, s, length):
    """Slope [rad] of the surface ahead of ``x`` in the travel direction ``s`` (+1 / -1), rising
    ahead positive: the chord from one node spacing to ``length`` beyond it."""
    za = surface(h, x0, dx, x + s * dx)
    zb = surface(h, x0, dx, x + s * (dx + length))
    return math.atan((zb - za) / length)


@numba.njit(cache=True)
def dig_step(state, h, x0, dx, width, capacity, spill_length, tab, grid, v0, slope_length, ext, tool,
             x, z, vx, vz, bucket_angle):
    """One simulation step of digging: the soil force on the bucket (fx, fz) [N] from the
    terrain as it stands and the fill before this step (``soil.bucket_force``; its point's
    distance along the blade from the tip into ``state[_SAPP]``), then the cut along the tip's
    path since the previous step (fill, spill).

    ``state`` (STATE_SIZE,) float64 is updated in place; ``h`` the heights, updated in place.
    ``capacity`` [m^3] is in bank volume (the heaped capacity over the swell factor).
    Inputs: tip x, z [m], tip velocity vx, vz [m/s], bucket angle [rad].
    """
    d = cutting_depth(h, x0, dx, x, z)
    state[_DEPTH] = d
    fx = fz = 0.0
    state[_SAPP] = 0.0
    if d > 0.0:
        slope = surface_slope(h, x0, dx, x, 1.0 if vx >= 0.0 else -1.0, slope_length)
        fx, fz, state[_SAPP] = bucket_force(tab, ext, grid, tool, d, vx, vz, bucket_angle, slope, state[_FILL])
    if state[_HAS] != 0.0:
        moved = cut(h, x0, dx, state[_PX], state[_PZ], x, z) * width
        state[_FILL] += moved
        state[_CUT] += moved
        excess = state[_FILL] - capacity
        if excess > 0.0:
            s = 1.0 if vx >= 0.0 else -1.0
            deposit(h, x0, dx, x + s * dx, x + s * spill_length, excess / width)
            state[_FILL] -= excess
            state[_SPILL] += excess
    state[_PX] = x
    state[_PZ] = z
    state[_HAS] = 1.0
    return fx, fz


@numba.njit(cache=True)
def dig_step_batch(state, h, x0, dx, width, capacity, spill_length, tab, grid, v0, slope_length, ext, tool,
                   x, z, vx, vz, bucket_angle, out):
    """``dig_step`` over N simulations of the same soil: state (N, STATE_SIZE), h (N, n_nodes),
    x, z, vx, vz, bucket_angle (N,); forces into ``out`` (N, 2)."""
    for k in range(x.shape[0]):
        fx, fz = dig_step(state[k], h[k], x0, dx, width, capacity, spill_length, tab, grid, v0, slope_length,
                          ext, tool, x[k], z[k], vx[k], vz[k], bucket_angle[k])
        out[k, 0] = fx
        out[k, 1] = fz
    return out


LOG_COLUMNS = ("t", "depth", "fill", "fx", "fz", "bucket_angle", "s_app")


@numba.njit(cache=True)
def dig_step_logged(state, h, x0, dx, width, capacity, spill_length, tab, grid, v0, slope_length, ext, tool,
                    x, z, vx, vz, t, qpos, angle_table, angle_period, log, n):
    """``dig_step`` with the bucket's actual angle ``qpos[0] + qpos[1] + qpos[2]`` (the plant's
    joint angles, a view of MuJoCo's ``qpos`` read at the call) or, when ``qpos`` is empty, the
    angle looked up in ``angle_table`` (one value per ``angle_period`` s, the last held) at time
    ``t``; the row ``LOG_COLUMNS`` (t, depth, fill, fx, fz, bucket angle, the force's point along
    the blade) written to ``log[n]`` (or to ``log[n - 1]`` when ``t`` repeats the previous row's
    time). Returns (fx, fz, bucket angle, rows logged)."""
    if qpos.shape[0] >= 3:
        angle = qpos[0] + qpos[1] + qpos[2]
    else:
        k = int(round(t / angle_period))
        last = angle_table.shape[0] - 1
        if k > last:
            k = last
        elif k < 0:
            k = 0
        angle = angle_table[k]
    fx, fz = dig_step(state, h, x0, dx, width, capacity, spill_length, tab, grid, v0, slope_length, ext, tool,
                      x, z, vx, vz, angle)
    if n > 0 and log[n - 1, 0] == t:
        n -= 1
    if n < log.shape[0]:
        log[n, 0] = t
        log[n, 1] = state[_DEPTH]
        log[n, 2] = state[_FILL]
        log[n, 3] = fx
        log[n, 4] = fz
        log[n, 5] = angle
        log[n, 6] = state[_SAPP]
        n += 1
    return fx, fz, angle, n


# ---------------------------------------------------------------------------------------------
# the terrain

class Terrain:
    """Height profile ``h`` [m] at nodes ``x``; ``width`` [m] the strip's width (the tool's)."""

    def __init__(self, x_min: float, resolution: float, heights, width: float):
        heights = np.array(heights, dtype=float)
        if heights.ndim != 1 or heights.size < 2 or not np.all(np.isfinite(heights)):
            raise UserError("terrain: the height profile needs >= 2 finite values")
        if not (resolution > 0 and math.isfinite(resolution)):
            raise UserError(f"terrain.resolution: must be > 0 m, got {resolution!r}")
        if not (width > 0 and math.isfinite(width)):
            raise UserError(f"soil.tool_width: must be > 0 m, got {width!r}")
        self.x0 = float(x_min)
        self.dx = float(resolution)
        self.h = heights
        self.h_initial = heights.copy()
        self.width = float(width)

    @property
    def x(self) -> np.ndarray:
        return self.x0 + self.dx * np.arange(self.h.size)

    @classmethod
    def from_config(cls, cfg: dict | None, width: float) -> "Terrain":
        """The scenario's ``[terrain]`` table (keys in ``CONFIG_KEYS``, docs/soil.md)."""
        c = validate_config(cfg)
        n = int(round((c["x_max"] - c["x_min"]) / c["resolution"])) + 1
        x = c["x_min"] + c["resolution"] * np.arange(n)
        h = np.full(n, c["height"])
        if c["shape"] == "slope":
            h = c["height"] + math.tan(math.radians(c["slope_deg"])) * (x - c["x_ref"])
        elif c["shape"] == "trench":
            inside = (x >= c["trench_start"] - 1e-12) & (x <= c["trench_end"] + 1e-12)
            h[inside] -= c["trench_depth"]
        return cls(c["x_min"], c["resolution"], h, width)

    def surface(self, x) -> np.ndarray:
        """Surface height [m] at x (array)."""
        return np.interp(x, self.x, self.h)

    def volume(self) -> float:
        """Soil volume [m^3] above z = 0 (negative below: only differences matter)."""
        return float(np.sum(self.h) * self.dx * self.width)

    def moved_volume(self) -> float:
        """Volume [m^3] the terrain has lost since the start (>0: in the bucket)."""
        return float(np.sum(self.h_initial - self.h) * self.dx * self.width)

    def depth(self, x: float, z: float) -> float:
        return cutting_depth(self.h, self.x0, self.dx, float(x), float(z))


def validate_config(cfg: dict | None) -> dict:
    """Defaults merged with ``cfg``, checked; ``UserError`` names the field."""
    cfg = dict(cfg or {})
    unknown = sorted(set(cfg) - set(CONFIG_KEYS))
    if unknown:
        raise UserError(f"terrain.{unknown[0]}: unknown key (known: {', '.join(CONFIG_KEYS)})")
    c = {**DEFAULTS, **cfg}
    if c["shape"] not in SHAPES:
        raise UserError(f"terrain.shape: unknown shape {c['shape']!r} (choose {', '.join(SHAPES)})")
    for k in CONFIG_KEYS[1:]:
        v = c[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UserError(f"terrain.{k}: expected a number, got {v!r}")
        c[k] = float(v)
    if not 0.001 <= c["resolution"] <= 0.2:
        raise UserError(f"terrain.resolution: must be in [0.001, 0.2] m, got {c['resolution']}")
    if not c["x_max"] > c["x_min"]:
        raise UserError(f"terrain.x_max: must be > terrain.x_min ({c['x_min']} m), got {c['x_max']}")
    if (c["x_max"] - c["x_min"]) / c["resolution"] > 200_000:
        raise UserError("terrain.resolution: more than 200000 nodes")
    if not -80.0 < c["slope_deg"] < 80.0:
        raise UserError(f"terrain.slope_deg: must be in (-80, 80) deg, got {c['slope_deg']}")
    if c["trench_depth"] < 0:
        raise UserError(f"terrain.trench_depth: must be >= 0 m, got {c['trench_depth']}")
    if c["shape"] == "trench" and not c["trench_end"] > c["trench_start"]:
        raise UserError(f"terrain.trench_end: must be > terrain.trench_start ({c['trench_start']} m)")
    if not c["bucket_capacity"] > 0:
        raise UserError(f"terrain.bucket_capacity: must be > 0 m^3, got {c['bucket_capacity']}")
    if not c["spill_length"] > 0:
        raise UserError(f"terrain.spill_length: must be > 0 m, got {c['spill_length']}")
    return c


# ---------------------------------------------------------------------------------------------
# soil + terrain + fill for one simulation

class Digging:
    """What the simulator calls each physics step (docs/soil.md, "integration")::

        dig = Digging(soil_model, terrain, capacity=1.0)
        fx, fz = dig.step(tip_x, tip_z, tip_vx, bucket_angle)   # N, before mj_step2
        dig.fill_volume, dig.fill_mass                            # m^3, kg (bucket payload)

    ``step`` evaluates the FEE on the terrain as it stands, then cuts along the tip's path since
    the previous call and moves the soil into the bucket (spilling beyond ``capacity``).
    """

    def __init__(self, soil: SoilModel, terrain: Terrain, *, capacity: float = DEFAULTS["bucket_capacity"],
                 spill_length: float = DEFAULTS["spill_length"], slope_length: float = SLOPE_LENGTH):
        if abs(terrain.width - soil.width) > 1e-12:
            raise UserError(f"terrain: width {terrain.width} m differs from soil.tool_width {soil.width} m")
        self.soil = soil
        self.terrain = terrain
        self.capacity = float(capacity)
        self.spill_length = float(spill_length)
        self.state = np.zeros(STATE_SIZE)
        s = soil
        self.slope_length = float(slope_length)
        self.swell_factor = float(s.soil.swell_factor)
        # the heaped capacity is a loose volume; the fill is tracked in bank volume (its mass / density)
        self.bank_capacity = self.capacity / self.swell_factor
        self._args = (terrain.x0, terrain.dx, s.width, self.bank_capacity, self.spill_length, s.table, s.grid, s.v0,
                      self.slope_length, s.ext, s.tool)

    @classmethod
    def from_config(cls, soil_cfg: dict | None, terrain_cfg: dict | None) -> "Digging":
        from .soil import soil_model_from_config

        soil = soil_model_from_config(soil_cfg)
        c = validate_config(terrain_cfg)
        return cls(soil, Terrain.from_config(c, soil.width), capacity=c["bucket_capacity"],
                   spill_length=c["spill_length"])

    def step(self, x: float, z: float, vx: float, bucket_angle: float, vz: float = 0.0) -> tuple[float, float]:
        """Soil force (fx, fz) [N] on the bucket with its tip at (x, z) [m], tip velocity
        (vx, vz) [m/s], bucket angle [rad]; then cut and fill. The force acts on the blade line
        ``application_distance`` [m] from the tip toward the pivot."""
        return dig_step(self.state, self.terrain.h, *self._args, x, z, vx, vz, bucket_angle)

    @property
    def application_distance(self) -> float:
        """Distance [m] from the tip along the blade (toward the pivot) of the last step's force."""
        return float(self.state[_SAPP])

    def reset_path(self) -> None:
        """Forget the previous tip position (e.g. after teleporting the arm)."""
        self.state[_HAS] = 0.0

    def dump(self, x_from: float, x_to: float) -> float:
        """Empty the bucket evenly onto the terrain in [x_from, x_to]; returns the volume [m^3]."""
        v = float(self.state[_FILL])
        if v > 0:
            t = self.terrain
            deposit(t.h, t.x0, t.dx, float(x_from), float(x_to), v / t.width)
            self.state[_FILL] = 0.0
        return v

    @property
    def depth(self) -> float:
        """Cutting depth [m] at the last step."""
        return float(self.state[_DEPTH])

    @property
    def fill_volume(self) -> float:
        return float(self.state[_FILL])

    @property
    def fill_mass(self) -> float:
        return self.fill_volume * self.soil.soil.density

    @property
    def fill_loose_volume(self) -> float:
        """The fill's loose volume [m^3] in the bucket (bank volume x swell factor): what is
        compared with the heaped capacity."""
        return self.fill_volume * self.swell_factor

    @property
    def spilled_volume(self) -> float:
        return float(self.state[_SPILL])

    @property
    def cut_volume(self) -> float:
        return float(self.state[_CUT])


# ---------------------------------------------------------------------------------------------
# the bucket's mass with its fill, written into MuJoCo's model

@numba.njit(cache=True)
def _mat2quat(R, q):
    """(w, x, y, z) of a proper rotation matrix (Shepperd's method, as ``mju_mat2Quat``)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for k in range(4):
        q[k] /= n


@numba.njit(cache=True)
def set_filled_bucket(empty, fill_com, density, width, aspect, volume, body_mass, body_ipos, body_inertia,
                      body_iquat, b):
    """Write the bucket body ``b``'s mass, centre of mass, principal inertia and its axes into
    MuJoCo's model arrays for a fill of ``volume`` [m^3] (``filled_bucket_inertia`` in compiled
    form: the fill a uniform box ``fill_box(volume, width, aspect)`` centred at ``fill_com``).

    ``empty`` (20,): the empty bucket's mass, com (3), inertia tensor about its com in the body
    frame (9, row-major), its iquat (w, x, y, z) and principal inertia (3) (``empty_bucket``;
    written back exactly when ``volume`` is 0)."""
    m1 = empty[0]
    if volume <= 0.0:
        body_mass[b] = m1
        for k in range(3):
            body_ipos[b, k] = empty[1 + k]
        for k in range(3):
            body_inertia[b, k] = empty[17 + k]
        for k in range(4):
            body_iquat[b, k] = empty[13 + k]
        return
    m2 = density * volume
    area = volume / width
    hz = math.sqrt(area / aspect)
    a, bw, c = aspect * hz, width, hz
    m = m1 + m2
    com = np.empty(3)
    for k in range(3):
        com[k] = (m1 * empty[1 + k] + m2 * fill_com[k]) / m
    inertia = empty[4:13].reshape(3, 3).copy()
    inertia[0, 0] += m2 / 12.0 * (bw * bw + c * c)
    inertia[1, 1] += m2 / 12.0 * (a * a + c * c)
    inertia[2, 2] += m2 / 12.0 * (a * a + bw * bw)
    for mass, o in ((m1, 1), (m2, -1)):
        r = np.empty(3)
        for k in range(3):
            r[k] = (empty[1 + k] if o == 1 else fill_com[k]) - com[k]
        rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        for i in range(3):
            for j in range(3):
                inertia[i, j] += mass * ((rr if i == j else 0.0) - r[i] * r[j])
    body_mass[b] = m
    for k in range(3):
        body_ipos[b, k] = com[k]
    scale = abs(inertia[0, 0]) + abs(inertia[1, 1]) + abs(inertia[2, 2])
    if abs(inertia[0, 1]) <= 1e-15 * scale and abs(inertia[1, 2]) <= 1e-15 * scale:
        # planar bucket (y the joint axis, both parts centred on y = 0): y is a principal axis and
        # the x-z block turns by theta about y: closed form, no eigen-solver (~1 us per step saved)
        ixx, izz, ixz = inertia[0, 0], inertia[2, 2], inertia[0, 2]
        theta = 0.5 * math.atan2(2.0 * ixz, ixx - izz)
        c, s_ = math.cos(theta), math.sin(theta)
        i1 = c * c * ixx + 2.0 * s_ * c * ixz + s_ * s_ * izz  # along (cos theta, 0, sin theta)
        i3 = s_ * s_ * ixx - 2.0 * s_ * c * ixz + c * c * izz  # along (-sin theta, 0, cos theta)
        body_inertia[b, 0] = i1
        body_inertia[b, 1] = inertia[1, 1]
        body_inertia[b, 2] = i3
        # axes (cos t, 0, sin t), (0, 1, 0), (-sin t, 0, cos t): a rotation by -t about y
        body_iquat[b, 0] = math.cos(0.5 * theta)
        body_iquat[b, 1] = 0.0
        body_iquat[b, 2] = -math.sin(0.5 * theta)
        body_iquat[b, 3] = 0.0
        return
    vals, vecs = np.linalg.eigh(inertia)
    if np.linalg.det(vecs) < 0.0:
        vecs[:, 0] = -vecs[:, 0]
    q = np.empty(4)
    _mat2quat(vecs, q)
    for k in range(3):
        body_inertia[b, k] = vals[k]
    for k in range(4):
        body_iquat[b, k] = q[k]


@numba.njit(cache=True)
def dig_step_filled(state, h, x0, dx, width, capacity, spill_length, tab, grid, v0, slope_length, ext, tool,
                    x, z, vx, vz, t, qpos, angle_table, angle_period, log, n, extra, extra_period, s_max, point,
                    empty, fill_com, density, aspect, applied, body_mass, body_ipos, body_inertia, body_iquat, b):
    """``dig_step_logged``, plus a tabulated extra tip force ``extra`` (steps, 2) [N] at
    ``round(t / extra_period)`` (the harmonic load; an empty table adds nothing), plus the bucket
    body's mass and inertia set for the fill after this step's cut (``set_filled_bucket``)
    whenever the fill changed (``applied[0]``: the fill last written). MuJoCo reads the model's
    mass at the next step's position stage (``mj_step1``): the mass of step k's dynamics is the
    fill after step k - 1. ``point`` (1, 3) gets the point the force acts at: on the blade line,
    the soil force's distance from the tip (at most ``s_max``, the tip -> pivot length) toward
    the pivot (the harmonic load, tabulated at the tip, is moved along its line of action only
    when the soil pushes too: a documented approximation). Returns (fx, fz, rows logged)."""
    fx, fz, angle, n = dig_step_logged(state, h, x0, dx, width, capacity, spill_length, tab, grid, v0, slope_length,
                                       ext, tool, x, z, vx, vz, t, qpos, angle_table, angle_period, log, n)
    sa = state[_SAPP]
    if sa > s_max:
        sa = s_max
    vol = state[_FILL]
    if b >= 0 and vol != applied[0]:
        set_filled_bucket(empty, fill_com, density, width, aspect, vol, body_mass, body_ipos, body_inertia,
                          body_iquat, b)
        applied[0] = vol
    bx = -math.cos(angle)  # tip -> pivot
    bz = -math.sin(angle)
    if extra.shape[0] > 0:
        k = int(round(t / extra_period))
        if k > extra.shape[0] - 1:
            k = extra.shape[0] - 1
        cross_soil = bz * fx - bx * fz
        fx += extra[k, 0]
        fz += extra[k, 1]
        # the harmonic load acts at the tip: the point on the blade line that keeps the moment
        cross = bz * fx - bx * fz
        if sa != 0.0:
            sa = sa * cross_soil / cross if abs(cross) > 1e-12 * (abs(fx) + abs(fz)) + 1e-300 else 0.0
    point[0, 0] = x + sa * bx
    point[0, 1] = 0.0
    point[0, 2] = z + sa * bz
    return fx, fz, n


def empty_bucket(model, body: int) -> np.ndarray:
    """The (20,) ``empty`` vector of ``set_filled_bucket`` from the model's current bucket body:
    mass, com (3), inertia tensor about the com in the body frame (9), iquat (4), principal
    inertia (3)."""
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(model.body_iquat[body], dtype=float))
    R = R.reshape(3, 3)
    tensor = R @ np.diag(model.body_inertia[body]) @ R.T
    return np.concatenate([[model.body_mass[body]], model.body_ipos[body], tensor.ravel(), model.body_iquat[body],
                           model.body_inertia[body]]).astype(float)


class DigLoad:
    """``Digging`` behind the simulator's ``f_ext(t, tip_xz, tip_vel_xz) -> (fx, fz)`` hook, with
    a log of every call (for the record's ``f_soil`` and the digging metrics) and, given the
    simulator's ``model`` and the bucket ``body``, the fill's mass on the bucket.

    The hook does not pass the bucket angle. With ``qpos`` (a view of the simulator's
    ``data.qpos`` over boom, arm, bucket: the state after ``mj_step1``, when the hook is called)
    the soil sees the bucket's **actual** angle ``q0 + q1 + q2``; without it, ``bucket_angle``
    is a table [rad], one value per ``period`` s (e.g. a dig reference's ``bucket_angle`` and
    ``period``; the last value held), looked up inside the kernel. The log holds ``t``,
    ``depth``, ``fill`` [m^3], ``fx``, ``fz``, ``bucket_angle`` (the one used), ``s_app`` per
    call; a repeated call at the same time (the simulator probes the load at t = 0 before the
    run) replaces the row; a call at the same tip position cuts nothing. ``steps``: the log's
    length (calls beyond it are not logged).

    **Point of action.** The force acts on the blade line at the centre of pressure
    (``soil.bucket_force``), at most ``s_max`` [m] (the tip -> pivot length) from the tip:
    ``application_point`` (1, 3) holds it after each call, and the simulator applies the force
    there instead of at the tip (``Simulator.run``: an ``f_ext`` with an ``application_point``).

    **Fill mass.** With ``model`` (an ``MjModel``) and ``body`` (the bucket's id), every call
    whose cut changed the fill writes the bucket body's ``body_mass``, ``body_ipos``,
    ``body_inertia`` and ``body_iquat`` for empty bucket + fill (``filled_bucket_inertia``:
    the fill a uniform box of the bucket's width at ``fill_com``, the model's ``payload`` site,
    in the bucket body frame). The call comes after ``mj_step1``, and MuJoCo reads the body's
    inertial properties in the position stage (``mj_step1`` of the next step: ``cinert``,
    ``qM``, the gravity in ``qfrc_bias``), so **the mass lags one physics step**: the dynamics
    of step k use the fill after step k - 1's cut (at 0.5 ms, at most a few grams of soil).
    ``restore()`` writes the empty bucket back.

    ``extra``: an optional tabulated tip force (steps, 2) [N] at ``extra_period`` added to the
    soil's (the scenario's harmonic load on a dig cycle).
    """

    def __init__(self, dig: Digging, bucket_angle, period: float, *, steps: int = 1 << 16, model=None,
                 body: int | None = None, fill_com=None, aspect: float = 1.2, extra=None, extra_period: float = 1.0,
                 qpos=None, s_max: float = math.inf):
        self.dig = dig
        self.angles = np.ascontiguousarray(np.atleast_1d(np.asarray(bucket_angle, dtype=float)))
        if not (period > 0 and np.all(np.isfinite(self.angles))):
            raise ValueError("DigLoad: a finite bucket-angle table and a period > 0 s")
        self.period = float(period)
        self._log = np.zeros((int(steps), len(LOG_COLUMNS)))
        self.qpos = np.zeros(0) if qpos is None else qpos  # a view: read at every call
        if self.qpos.shape != (0,) and (self.qpos.ndim != 1 or self.qpos.shape[0] != 3):
            raise ValueError("DigLoad: qpos must be a (3,) view of boom, arm, bucket angles")
        self.s_max = float(s_max)
        self.application_point = np.zeros((1, 3))
        self._n = 0
        self._args = dig._args
        self.extra = np.zeros((0, 2)) if extra is None else np.ascontiguousarray(extra, dtype=float).reshape(-1, 2)
        self.extra_period = float(extra_period)
        self.model, self.body = model, (-1 if body is None or model is None else int(body))
        self._applied = np.zeros(1)
        self.density = float(dig.soil.soil.density)
        self.aspect = float(aspect)
        if self.body >= 0:
            if fill_com is None:
                fill_com = model.site("payload").pos
            self.fill_com = np.array(fill_com, dtype=float)
            self.empty = empty_bucket(model, self.body)
            self._arrays = (model.body_mass, model.body_ipos, model.body_inertia, model.body_iquat)
        else:
            self.fill_com = np.zeros(3)
            self.empty = np.zeros(20)
            z = np.zeros((1, 4))
            self._arrays = (np.zeros(1), z[:, :3].copy(), z[:, :3].copy(), z.copy())
        self._mass_args = (self.empty, self.fill_com, self.density, self.aspect, self._applied, *self._arrays,
                           self.body)

    def bind_model(self, model) -> None:
        """Write the fill's mass into ``model`` (a copy of the model the load was made for, same
        bucket body) from now on: the batch engine gives each dig member its own model."""
        if self.body < 0:
            return
        self.model = model
        self._arrays = (model.body_mass, model.body_ipos, model.body_inertia, model.body_iquat)
        self._mass_args = (self.empty, self.fill_com, self.density, self.aspect, self._applied, *self._arrays,
                           self.body)

    @classmethod
    def from_reference(cls, dig: Digging, reference, dt: float, **kwargs) -> "DigLoad":
        """For a dig reference (``trajectory.dig_cycle``) run at physics step ``dt`` (keywords
        as the constructor: ``model``, ``body`` for the fill's mass, ``extra``)."""
        steps = int(round(reference.duration / dt)) + 2
        return cls(dig, reference.bucket_angle, reference.period, steps=steps, **kwargs)

    def __call__(self, t, tip_xz, tip_vel_xz):
        fx, fz, self._n = dig_step_filled(self.dig.state, self.dig.terrain.h, *self._args, tip_xz[0], tip_xz[1],
                                          tip_vel_xz[0], tip_vel_xz[1], t, self.qpos, self.angles, self.period,
                                          self._log, self._n, self.extra, self.extra_period, self.s_max,
                                          self.application_point, *self._mass_args)
        return fx, fz

    def restore(self) -> None:
        """Write the empty bucket's inertial properties back into the model."""
        self.fill_bucket(0.0)

    def fill_bucket(self, volume: float) -> None:
        """Write the bucket with a fill of ``volume`` [m^3, bank] into the model (as a cut would)."""
        if self.body >= 0:
            set_filled_bucket(self.empty, self.fill_com, self.density, self.dig.soil.width, self.aspect, float(volume),
                              *self._arrays, self.body)
            self._applied[0] = float(volume)

    def bucket_mass(self, fill_volume) -> np.ndarray:
        """The bucket body's mass [kg] for fill volumes [m^3] (what the model gets)."""
        return self.empty[0] + self.density * np.asarray(fill_volume, dtype=float)

    @property
    def log(self) -> dict:
        """Arrays per logged call: ``t`` [s], ``depth`` [m], ``fill`` [m^3, bank volume], ``f_soil``
        (n, 2) [N], ``bucket_angle`` [rad] (what the soil saw), ``s_app`` [m] (the force's point
        from the tip along the blade, before the cap at ``s_max``)."""
        L = self._log[: self._n]
        return {"t": L[:, 0].copy(), "depth": L[:, 1].copy(), "fill": L[:, 2].copy(), "f_soil": L[:, 3:5].copy(),
                "bucket_angle": L[:, 5].copy(), "s_app": L[:, 6].copy()}

    def metrics(self) -> dict:
        """The soil side of issue 12's metrics (SI): ``fill_volume_m3``, ``fill_mass_kg`` (at
        the end), ``soil_force_max_n``, ``soil_force_mean_n`` (|f| over the steps in the soil),
        plus ``spilled_volume_m3``, ``max_depth_m`` and ``fill_loose_volume_m3`` (the fill's
        loose volume, bank x swell factor; ``fill_volume_m3`` is the bank volume)."""
        L = self.log
        f = np.hypot(L["f_soil"][:, 0], L["f_soil"][:, 1])
        inside = L["depth"] > 0
        return {
            "fill_volume_m3": self.dig.fill_volume,
            "fill_mass_kg": self.dig.fill_mass,
            "soil_force_max_n": float(f.max()) if f.size else 0.0,
            "soil_force_mean_n": float(f[inside].mean()) if inside.any() else 0.0,
            "spilled_volume_m3": self.dig.spilled_volume,
            "max_depth_m": float(L["depth"].max()) if f.size else 0.0,
            "fill_loose_volume_m3": self.dig.fill_loose_volume,
        }


@numba.njit(cache=True)
def _replay(h, x0, dx, width, capacity, spill_length, x, z, frames, out):
    fill = 0.0
    f = 0
    for k in range(x.shape[0]):
        if k > 0:
            fill += cut(h, x0, dx, x[k - 1], z[k - 1], x[k], z[k]) * width
            excess = fill - capacity
            if excess > 0.0:
                s = 1.0 if x[k] >= x[k - 1] else -1.0
                deposit(h, x0, dx, x[k] + s * dx, x[k] + s * spill_length, excess / width)
                fill -= excess
        while f < frames.shape[0] and frames[f] == k:
            out[f, :] = h
            f += 1
    return out


def replay_terrain(terrain: "Terrain", tip, frames, *, capacity: float = DEFAULTS["bucket_capacity"],
                   spill_length: float = DEFAULTS["spill_length"], swell_factor: float = 1.0) -> np.ndarray:
    """The terrain profile (len(frames), n_nodes) [m] at the samples ``frames`` (increasing
    indices into ``tip`` (N, 2) [m], the recorded tip path), replayed from the initial profile
    with the same cut and spill as the run (``dig_step``; the spill's direction from the path's
    own direction, the run's from the tip speed; ``capacity`` the heaped, loose volume, spilled
    beyond ``capacity / swell_factor`` of bank volume as in the run). Without spill it equals the
    run's terrain exactly (tests/test_dig.py)."""
    capacity = float(capacity) / float(swell_factor)
    tip = np.ascontiguousarray(tip, dtype=float)
    frames = np.ascontiguousarray(frames, dtype=np.int64)
    out = np.empty((frames.size, terrain.h_initial.size))
    h = terrain.h_initial.copy()
    return _replay(h, terrain.x0, terrain.dx, terrain.width, float(capacity), float(spill_length),
                   np.ascontiguousarray(tip[:, 0]), np.ascontiguousarray(tip[:, 1]), frames, out)


def check_reaches_soil(terrain: Terrain, tip, times, phases: dict, phase: str = "drag") -> float:
    """Check that the tip reference (``tip`` (n, 2) [m] at ``times`` [s]) cuts the soil during
    ``phase`` of ``phases`` (``dig_cycle``'s phase times); returns the deepest cut [m]. A drag
    that stays above the surface means the terrain is out of the bucket's reach: ``UserError``."""
    if phase not in phases:
        raise UserError(f"trajectory: no {phase!r} phase to check against the terrain")
    t0, t1 = phases[phase]
    times = np.asarray(times, dtype=float)
    m = (times >= t0 - 1e-12) & (times <= t1 + 1e-12)
    tip = np.asarray(tip, dtype=float)[m]
    depth = terrain.surface(tip[:, 0]) - tip[:, 1]
    if not depth.size or depth.max() <= 0:
        k = int(np.argmax(depth)) if depth.size else 0
        raise UserError(f"terrain.height: the {phase} phase never goes below the surface (deepest tip "
                        f"{depth[k] if depth.size else float('nan'):+.3f} m against it): the terrain is out of reach")
    return float(depth.max())


# ---------------------------------------------------------------------------------------------
# the filled bucket's inertial properties (a proposal for the simulator's mass update)

def filled_bucket_inertia(empty_mass: float, empty_com, empty_inertia, fill_mass: float, fill_com,
                          fill_size):
    """Mass [kg], centre of mass (3,) [m] and inertia (3, 3) [kg m^2] about that centre of the
    bucket with its fill, in the bucket body frame.

    ``empty_inertia``: (3,) principal moments with axes along the body frame (the MJCF
    ``diaginertia`` without ``quat``) or a (3, 3) tensor about ``empty_com``. The fill is a
    uniform box of full size ``fill_size`` (3,) [m] centred at ``fill_com`` (e.g. the model's
    ``payload`` site). Parallel-axis theorem for both parts. For MuJoCo, diagonalise the result
    (``principal_axes``) to get ``body_inertia`` and ``body_iquat``.
    """
    m1, m2 = float(empty_mass), float(fill_mass)
    if m1 <= 0 or m2 < 0:
        raise ValueError("masses must be > 0 (bucket) and >= 0 (fill)")
    c1, c2 = np.asarray(empty_com, dtype=float), np.asarray(fill_com, dtype=float)
    I1 = np.asarray(empty_inertia, dtype=float)
    I1 = np.diag(I1) if I1.shape == (3,) else I1
    a, b, c = (float(v) for v in fill_size)
    I2 = m2 / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    m = m1 + m2
    com = (m1 * c1 + m2 * c2) / m

    def shift(mass, r):
        return mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))

    inertia = I1 + shift(m1, c1 - com) + I2 + shift(m2, c2 - com)
    return m, com, inertia


def principal_axes(inertia):
    """(3,) principal moments and the (w, x, y, z) quaternion of their axes (MuJoCo's
    ``body_inertia`` and ``body_iquat``) of a symmetric (3, 3) inertia."""
    vals, vecs = np.linalg.eigh(np.asarray(inertia, dtype=float))
    if np.linalg.det(vecs) < 0:
        vecs[:, 0] = -vecs[:, 0]
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(vecs).reshape(-1))
    return vals, quat


def fill_box(volume: float, width: float, aspect: float = 1.2):
    """Full size (x, y, z) [m] of a box of ``volume`` [m^3] as wide as the bucket with length /
    height = ``aspect``: the fill's shape for ``filled_bucket_inertia``."""
    area = max(float(volume), 0.0) / float(width)
    hz = math.sqrt(area / aspect)
    return (aspect * hz, float(width), hz)


__all__ = ["Terrain", "Digging", "DigLoad", "empty_bucket", "set_filled_bucket", "dig_step_filled", "replay_terrain", "validate_config", "surface", "surface_slope", "cutting_depth", "cut", "deposit", "dig_step",
           "dig_step_batch", "dig_step_logged", "LOG_COLUMNS", "check_reaches_soil", "filled_bucket_inertia", "principal_axes", "fill_box", "STATE_SIZE", "SHAPES",
           "CONFIG_KEYS"]
