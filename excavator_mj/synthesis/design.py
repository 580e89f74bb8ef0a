"""Controller designs as data: load and validate ``control/*.toml`` into per-joint designs.

A design file holds, per joint (boom, arm, bucket), the nominal plant ``P_n`` (paper eqs. 9-11,
or the models of ``control/identified.toml``), the H∞ weights ``W1``, ``W2`` (eq. 23), the P
gain, and the classical-DOB settings; plus the controller rate and the γ margin. Every transfer
function is ``{num = [...], den = [...]}``, coefficients in descending powers of s.
See ``control/paper.toml`` for the annotated format and docs/control.md for the meaning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import control
import numpy as np

from .. import JOINTS
from ..errors import UserError
from ..fileio import read_toml
from ..paths import control_dir, resolve_control_file

__all__ = ["JointDesign", "Design", "load_design", "parse_design", "tf_from_table"]

MAX_RATE_HZ = 1e5  # controller rate [Hz]: the reference and the loop are tabulated at this rate
_TOP_KEYS = {"name", "description", "rate_hz", "gamma_margin", "plants", "deadband_compensation", "valve_compensation",
             "link_gain", "weights", "tuned_on",
             "classical_dob", *JOINTS}
_JOINT_KEYS = {"kp", "plant", "W1", "W2", "classical_dob"}
_WEIGHT_KEYS = {"W1", "W2"}
_CDOB_KEYS = {"bandwidth_rad_s", "order"}


@dataclass(frozen=True)
class JointDesign:
    """One joint's design. Units: angle rad, command normalised [-1, 1], s."""

    joint: str
    plant: control.TransferFunction  # P_n(s): valve command -> joint angle [rad per unit]
    W1: control.TransferFunction  # performance weight on the (disturbed) output, eq. 22-23
    W2: control.TransferFunction  # weight on the control effort, eq. 22-23
    kp: float  # P gain [unit command per rad]
    classical_bandwidth: float  # classical DOB J = 1/(s/bandwidth + 1)^order [rad/s]
    classical_order: int
    source: str = ""  # where the plant came from (file and table)


@dataclass(frozen=True)
class Design:
    name: str
    description: str
    path: str
    rate_hz: float
    gamma_margin: float
    plants: str  # "inline" or the file the nominal plants came from
    joints: dict = field(default_factory=dict)  # joint -> JointDesign
    #: the controllers' deadband (overlap) compensation (``make_controller``): False, True (the
    #: plant's overlaps) or three overlaps [-] (``deadband_compensation = "plants"`` in the file:
    #: the overlaps the plants file was identified through)
    deadband_compensation: object = False
    #: the inverse of each valve's whole opening curve instead (``valve_compensation = true``;
    #: a plants file identified through it must be used with it)
    valve_compensation: bool = False
    #: a link-gain schedule: None, or each joint's identified moment arm [m] (``link_gain =
    #: "plants"``: the plants file's ``moment_arm_m``, or three values)
    link_gain: tuple | None = None
    #: the scenarios the design was tuned on (``tuned_on`` in the file; docs/benchmark.md): benchmark
    #: train cases as ``"TASK:CASE"`` (suite/TASK.toml), or a description; () when the file says none
    tuned_on: tuple = ()

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def __getitem__(self, joint: str) -> JointDesign:
        return self.joints[joint]


def _fail(where: str, msg: str):
    raise UserError(f"{where}: {msg}")


def _number(value, where: str, *, positive=False, integer=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(where, f"expected a number, got {type(value).__name__} {value!r}")
    if isinstance(value, int) and abs(value) > 2**53:
        _fail(where, "integer too large (at most 2^53; write a float such as 1e20)")
    if not math.isfinite(value):
        _fail(where, f"must be finite, got {value!r}")
    if integer and (not float(value).is_integer()):
        _fail(where, f"must be an integer, got {value!r}")
    if positive and value <= 0:
        _fail(where, f"must be > 0, got {value!r}")
    return float(value)


def _coeffs(value, where: str) -> np.ndarray:
    if not isinstance(value, list) or not value:
        _fail(where, "expected a non-empty list of numbers (descending powers of s)")
    out = [_number(v, f"{where}[{i}]") for i, v in enumerate(value)]
    return np.array(out, dtype=float)


def tf_from_table(table, where: str, *, strictly_proper=False, biproper=False, stable=True,
                  allow_origin_pole=False) -> control.TransferFunction:
    """``{num = [...], den = [...]}`` -> SISO TransferFunction, validated (errors name ``where``)."""
    if not isinstance(table, dict):
        _fail(where, "expected a table {num = [...], den = [...]}")
    unknown = set(table) - {"num", "den"}
    if unknown:
        _fail(where, f"unknown key(s) {sorted(unknown)}; expected num, den")
    for k in ("num", "den"):
        if k not in table:
            _fail(where, f"missing '{k}'")
    num = _coeffs(table["num"], f"{where}.num")
    den = _coeffs(table["den"], f"{where}.den")
    nz = np.flatnonzero(num)
    if nz.size == 0:
        _fail(f"{where}.num", "all coefficients are zero")
    num = num[nz[0]:]
    if den[0] == 0:
        _fail(f"{where}.den", "leading coefficient is zero (drop it or fix the polynomial)")
    dn, dd = num.size - 1, den.size - 1
    if dn > dd:
        _fail(where, f"improper: numerator degree {dn} > denominator degree {dd}")
    if strictly_proper and dn == dd:
        _fail(where, "must be strictly proper (numerator degree < denominator degree)")
    if biproper and dn != dd:
        _fail(where, f"must be biproper (numerator degree = denominator degree), got {dn} < {dd}")
    if dd > 0:
        poles = np.roots(den)
        scale = max(1.0, float(np.max(np.abs(poles))))
        origin = np.abs(poles) <= 1e-12 * scale
        unstable = poles.real >= -1e-12 * scale
        if allow_origin_pole and np.count_nonzero(origin) == 1:
            unstable &= ~origin
        if stable and np.any(unstable):
            p = poles[np.argmax(poles.real)]
            what = "nominal plant" if allow_origin_pole else "transfer function"
            hint = (
                " (the stable-plant Youla form of the DOB, K = -J P_n^-1/(1-J), needs a stable P_n;"
                " a single pole at s = 0 is accepted)"
                if allow_origin_pole
                else " (weights must be stable, W in RH-infinity)"
            )
            _fail(where, f"unstable {what}: pole at s = {p:.6g}{hint}")
    return control.tf(num.tolist(), den.tolist(), 0)


def _classical(table, where, default):
    bw, order = default
    if table is None:
        return bw, order
    if not isinstance(table, dict):
        _fail(where, "expected a table {bandwidth_rad_s = ..., order = ...}")
    unknown = set(table) - _CDOB_KEYS
    if unknown:
        _fail(where, f"unknown key(s) {sorted(unknown)}; expected {sorted(_CDOB_KEYS)}")
    if "bandwidth_rad_s" in table:
        bw = _number(table["bandwidth_rad_s"], f"{where}.bandwidth_rad_s", positive=True)
    if "order" in table:
        order = int(_number(table["order"], f"{where}.order", positive=True, integer=True))
    return bw, order


def plants_path(ref: str, origin: str) -> Path:
    """The file a design's ``plants = "..."`` names. A shipped design (``control/identified_paper.toml``)
    reads the identification made in the working directory (``./control/identified.toml``) when
    there is one, else the shipped file beside it; a design of the user's reads beside itself first."""
    if Path(ref).is_absolute():
        return Path(ref)
    beside = Path(origin).parent / ref
    local = Path.cwd() / "control" / ref
    try:
        shipped = Path(origin).resolve().parent == control_dir().resolve()
    except (OSError, FileNotFoundError):
        shipped = False
    if shipped and local.is_file():
        return local
    if beside.is_file():
        return beside
    return resolve_control_file(ref)


def _load_plants(ref: str, origin: str, where: str) -> tuple[dict, tuple[Path, dict]]:
    """Nominal plants from e.g. ``identified.toml``: per joint ``[boom] num = [...] den = [...]``
    (other keys in those tables are ignored here; the design's compensation keys read them from
    the returned (path, parsed file)). ``ref`` is looked up beside the design file ``origin``
    first, then as given, in ``./control/`` and in the shipped ``control/``."""
    path = plants_path(ref, origin)
    if not path.is_file():
        _fail(where, f"plant file '{ref}' not found (looked beside the design, in ./control/ and the shipped control/)")
    data = read_toml(path, "plant file")
    out = {}
    for j in JOINTS:
        t = data.get(j)
        if not isinstance(t, dict):
            _fail(f"{path.name}: {j}", "missing joint table [" + j + "] with num, den")
        out[j] = (
            tf_from_table({"num": t.get("num"), "den": t.get("den")}, f"{path.name}: {j}",
                          strictly_proper=True, allow_origin_pole=True),
            f"{path.name}:[{j}]",
        )
    return out, (path, data)


def parse_design(data: dict, source: str = "<design>") -> Design:
    """Validate a parsed design TOML (a dict) into a :class:`Design`."""
    src = Path(source).name
    if not isinstance(data, dict):
        _fail(src, "expected a TOML table at top level")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        _fail(f"{src}: {sorted(unknown)[0]}", f"unknown key; expected one of {sorted(_TOP_KEYS)}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        _fail(f"{src}: name", "expected a string")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        _fail(f"{src}: description", "expected a string")
    tuned_on = data.get("tuned_on", [])
    if not isinstance(tuned_on, list) or not all(isinstance(x, str) for x in tuned_on):
        _fail(f"{src}: tuned_on", "expected a list of strings (the scenarios the design was tuned on)")
    rate = _number(data.get("rate_hz", 1000.0), f"{src}: rate_hz", positive=True)
    if rate > MAX_RATE_HZ:
        _fail(f"{src}: rate_hz", f"{rate:g} Hz is above {MAX_RATE_HZ:g} Hz (a valve controller's period is >= 10 us)")
    margin = _number(data.get("gamma_margin", 1.05), f"{src}: gamma_margin")
    if margin <= 1.0:
        _fail(f"{src}: gamma_margin", f"must be > 1 (γ used = margin × γ_opt; γ_opt itself is not attainable), got {margin}")
    plants = data.get("plants", "inline")
    if not isinstance(plants, str):
        _fail(f"{src}: plants", "expected \"inline\" or a file name such as \"identified.toml\"")
    weights = data.get("weights", {})
    if not isinstance(weights, dict):
        _fail(f"{src}: weights", "expected a table with W1, W2")
    unknown = set(weights) - _WEIGHT_KEYS
    if unknown:
        _fail(f"{src}: weights.{sorted(unknown)[0]}", "unknown key; expected W1, W2")
    cdob_default = _classical(data.get("classical_dob"), f"{src}: classical_dob", (None, None))
    external, plant_file = _load_plants(plants, source, f"{src}: plants") if plants != "inline" else (None, None)
    joints = {}
    for j in JOINTS:
        t = data.get(j)
        where = f"{src}: {j}"
        if not isinstance(t, dict):
            _fail(where, f"missing joint table [{j}]")
        unknown = set(t) - _JOINT_KEYS
        if unknown:
            _fail(f"{where}.{sorted(unknown)[0]}", f"unknown key; expected one of {sorted(_JOINT_KEYS)}")
        if "kp" not in t:
            _fail(f"{where}.kp", "missing P gain [command per rad]")
        kp = _number(t["kp"], f"{where}.kp", positive=True)
        if external is not None:
            if "plant" in t:
                _fail(f"{where}.plant", f"given inline but plants = \"{plants}\"; remove one")
            plant, psrc = external[j]
        else:
            if "plant" not in t:
                _fail(f"{where}.plant", "missing nominal plant {num = [...], den = [...]} (or set plants = \"identified.toml\")")
            plant = tf_from_table(t["plant"], f"{where}.plant", strictly_proper=True, allow_origin_pole=True)
            psrc = f"{src}:[{j}.plant]"
        w = {}
        for wname in ("W1", "W2"):
            if wname in t:
                tab, wwhere = t[wname], f"{where}.{wname}"
            elif wname in weights:
                tab, wwhere = weights[wname], f"{src}: weights.{wname}"
            else:
                _fail(f"{where}.{wname}", f"missing weight (give [{j}.{wname}] or weights.{wname})")
            w[wname] = tf_from_table(tab, wwhere, biproper=(wname == "W2"))
        bw, order = _classical(t.get("classical_dob"), f"{where}.classical_dob", cdob_default)
        if bw is None or order is None:
            _fail(f"{where}.classical_dob", "missing bandwidth_rad_s / order (give classical_dob at top level or per joint)")
        num = np.trim_zeros(np.atleast_1d(np.squeeze(plant.num[0][0])), "f")
        reldeg = len(np.atleast_1d(np.squeeze(plant.den[0][0]))) - len(num)
        if order < reldeg:
            _fail(f"{where}.classical_dob.order", f"{order} < relative degree {reldeg} of P_n: Q = J/P_n would be improper")
        zeros = np.roots(num) if num.size > 1 else np.zeros(0)
        if zeros.size and np.any(zeros.real >= 0):
            _fail(f"{where}.plant", f"non-minimum-phase nominal plant (zero at {zeros[np.argmax(zeros.real)]:.4g}): "
                  "P_n^-1 (classical DOB, feed-forward) would be unstable")
        joints[j] = JointDesign(joint=j, plant=plant, W1=w["W1"], W2=w["W2"], kp=kp,
                                classical_bandwidth=bw, classical_order=order, source=psrc)
    dbc = _deadband_setting(data.get("deadband_compensation", False), plant_file, src)
    vc = _valve_setting(data.get("valve_compensation", False), dbc, plant_file, src)
    lg = _link_setting(data.get("link_gain", False), plant_file, src)
    return Design(name=name, description=desc, path=str(source), rate_hz=rate, gamma_margin=margin,
                  plants=plants, joints=joints, deadband_compensation=dbc, valve_compensation=vc, link_gain=lg,
                  tuned_on=tuple(tuned_on))


def _link_setting(value, plant_file, src: str):
    """``link_gain``: false, "plants" (each joint's ``moment_arm_m`` in the plants file, written
    by ``identify``: the moment arm the model's gain belongs to) or three moment arms > 0 [m]."""
    where = f"{src}: link_gain"
    if value is False:
        return None
    if value == "plants":
        value = _from_plants("moment_arm_m", plant_file, where, "identified before the link-gain schedule; re-identify")
    if isinstance(value, list) and len(value) == 3:
        m = tuple(_number(v, f"{where}[{k}]") for k, v in enumerate(value))
        if all(v > 0.0 for v in m):
            return m
    _fail(where, f"expected false, \"plants\" or three moment arms > 0 [m], got {value!r}")


def _valve_setting(value, dbc, plant_file, src: str) -> bool:
    """``valve_compensation``: true or false; refused beside a deadband compensation, and
    required (both ways) when the plants file says its models were identified through it
    (their input is then the compensated command)."""
    where = f"{src}: valve_compensation"
    if not isinstance(value, bool):
        _fail(where, f"expected true or false, got {value!r}")
    if value and dbc is not False:
        _fail(where, "true beside deadband_compensation: the valve compensation includes the overlap; give one")
    if plant_file is not None:
        path, data = plant_file
        through = any(isinstance(data.get(j), dict) and data[j].get("valve_compensation") for j in JOINTS)
        if through != value:
            _fail(where, f"{value!r}, but the models in {path.name} were identified "
                  + ("through the valve compensation: set valve_compensation = true" if through
                     else "without it: identify with --compensation valve-curve, or leave it false"))
    return value


def _from_plants(key: str, plant_file, where: str, why_missing: str) -> list:
    """Each joint's ``key`` in the plants file (``plant_file``: (path, parsed file) or None for
    inline plants; a design key given as ``"plants"``)."""
    if plant_file is None:
        _fail(where, "\"plants\" needs a plants file (plants = \"identified_machine.toml\")")
    path, data = plant_file
    try:
        return [data[j][key] for j in JOINTS]
    except (KeyError, TypeError):
        _fail(where, f"{path.name} has no per-joint {key} ({why_missing})")


def _deadband_setting(value, plant_file, src: str):
    """``deadband_compensation``: false, true, three overlaps in [0, 0.6), or "plants" (each
    joint's ``deadband_compensation`` in the plants file, written by an identification made
    through the compensation: the models' input is then the compensated command)."""
    where = f"{src}: deadband_compensation"
    if isinstance(value, bool):
        return value
    if value == "plants":
        value = _from_plants("deadband_compensation", plant_file, where, "identified without compensation")
    if isinstance(value, list) and len(value) == 3:
        o = tuple(_number(v, f"{where}[{k}]") for k, v in enumerate(value))
        if all(0.0 <= v < 0.6 for v in o):
            return o
    _fail(where, f"expected true, false, \"plants\" or three overlaps in [0, 0.6), got {value!r}")


def load_design(name="paper.toml") -> Design:
    """Load ``name`` (a path, or a file in ``control/``) into a validated :class:`Design`."""
    if isinstance(name, Design):
        return name
    path = resolve_control_file(name)
    if not path.exists():
        raise UserError(f"design file '{name}' not found (looked in the working directory and control/)")
    return parse_design(read_toml(path, "design file"), str(path))
