"""The closed-loop trajectory task (paper section 5): build reference, load, controller and
plant from a resolved scenario, run it, and measure it (``metrics``).

A dig scenario (``trajectory.kind = "dig"``, docs/soil.md) runs the dig cycle through the
soil: the load is a ``DigLoad`` (the FEE on the terrain, the cut into the bucket, the fill's
mass written into the bucket body of the simulator's model, one physics step late: MuJoCo reads
it at the next step's position stage), the record gains ``f_soil``, ``depth`` and ``fill``,
and the metrics the digging numbers (``dig_metrics``)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import JOINTS
from ..synthesis.controllers import make_controller
from ..synthesis.design import load_design
from .disturbance import HarmonicLoad
from ..errors import SimulationDiverged
from .kinematics import Kinematics
from ..plant.record import Record
from .scenario import default_design, scenario_params
from ..plant.sim import Simulator
from .trajectory import JointReference, dig_cycle_from_config, from_csv, phase_mask, straight_line


@dataclass
class TaskRun:
    label: str
    kind: str
    design: str
    record: Record
    reference: JointReference
    metrics: dict
    error: str | None = None  # set when the run stopped early (record holds what came before)
    dig: object | None = None  # a dig run: its ``Digging`` (terrain before/after, fill) after the run


def build_reference(scn: dict, sim: Simulator, period: float) -> JointReference:
    tr = scn["trajectory"]
    kin = Kinematics.from_params(sim.params, sim.info.joint_range)
    if is_dig(scn):
        reference, _ = dig_cycle_from_config(kin, tr, period=period)  # reference.phases, .bucket_angle
        return reference
    if tr.get("reference_csv"):
        return from_csv(tr["reference_csv"], kin, period=period, hold=tr["hold"])
    return straight_line(kin, tr["start"], tr["end"], tr["duration"], math.radians(tr["bucket_angle_deg"]),
                         period=period, hold=tr["hold"], elbow=tr["elbow"])


def build_load(scn: dict, reference: JointReference, dt: float) -> HarmonicLoad:
    d = scn["disturbance"]
    direction = reference.tip[-1] - reference.tip[0]
    if not np.hypot(*direction) > 0:
        direction = np.array([1.0, 0.0])  # a joint-space reference that returns: load along x
    return HarmonicLoad(direction, d["bias"], d["amplitude"], d["frequency"], d["noise_std"], d["seed"],
                        dt=dt, duration=reference.duration)


def is_dig(scn: dict) -> bool:
    return scn.get("trajectory", {}).get("kind", "line") == "dig"


_SOIL_MODELS: dict = {}  # soil table key -> SoilModel (its FEE tables take ~0.5 s to build; a few kept)


def soil_model(soil_cfg: dict | None):
    """The ``SoilModel`` of a scenario's ``[soil]`` table, built once per distinct table."""
    from .soil import soil_model_from_config

    key = tuple(sorted((k, repr(v)) for k, v in (soil_cfg or {}).items()))
    if key not in _SOIL_MODELS:
        while len(_SOIL_MODELS) >= 8:
            _SOIL_MODELS.pop(next(iter(_SOIL_MODELS)))
        _SOIL_MODELS[key] = soil_model_from_config(soil_cfg)
    return _SOIL_MODELS[key]


def build_digging(scn: dict):
    """A fresh ``Digging`` (soil model, the initial terrain, an empty bucket) for the scenario."""
    from .terrain import Digging, Terrain, validate_config

    soil = soil_model(scn.get("soil"))
    c = validate_config(scn.get("terrain"))
    return Digging(soil, Terrain.from_config(c, soil.width), capacity=c["bucket_capacity"],
                   spill_length=c["spill_length"])


def build_dig_load(scn: dict, reference: JointReference, sim: Simulator, *, fill_mass: bool = True):
    """The dig cycle's load for ``sim``: the soil force of a fresh ``Digging`` plus the
    scenario's harmonic load (tabulated; zero in scenarios/dig.toml), with the fill's mass written
    into ``sim.model``'s bucket body each step (``fill_mass``; docs/soil.md: one step late)."""
    from .terrain import DigLoad

    dig = build_digging(scn)
    d = scn["disturbance"]
    extra = None
    if d["bias"] or d["amplitude"] or d["noise_std"]:
        n = int(round(reference.duration / sim.dt)) + 1
        extra = build_load(scn, reference, sim.dt).tabulate(np.arange(n) * sim.dt)
    kw = dict(model=sim.model, body=sim.info.bucket_body) if fill_mass else {}
    return DigLoad.from_reference(dig, reference, sim.dt, extra=extra, extra_period=sim.dt, **kw)


def add_dig_fields(record: Record, load) -> None:
    """``f_soil`` (N, 2) [N], ``depth`` (N,) [m] and ``fill`` (N,) [m^3] from the load's log,
    one row per record sample (a partial record: its rows)."""
    log = load.log
    n = record.n_samples
    for name in ("f_soil", "depth", "fill"):
        a = log[name][:n]
        if len(a) < n:  # a run that stopped between the load's call and the record row
            pad = np.full((n - len(a),) + a.shape[1:], np.nan)
            a = np.concatenate([a, pad])
        record[name] = a


def supply_energy(record: Record) -> tuple[float, str]:
    """Energy drawn from the supply [J] and how it was computed: ∫ p_supply q_pump dt when the
    record has both (the paper plant: q_pump is the flow drawn from the source), else
    ∫ P_s Σ (meter-in flow) dt from q1 / q2 and the spool sign."""
    t = record["t"]
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    if "p_supply" in record and "q_pump" in record:
        return float(np.sum(record["p_supply"] * record["q_pump"]) * dt), "sum(p_supply * q_pump) dt"
    ps = (record.meta.get("params") or {}).get("plant", {}).get("supply_pressure", 0.0)
    qin = np.where(record["spool"] >= 0, record["q1"], record["q2"])
    return float(ps * np.sum(qin) * dt), "P_s * sum(meter-in flow from q1/q2 by spool sign) dt"


def dig_metrics(record: Record, reference: JointReference, load) -> dict:
    """Issue 12's digging numbers (SI): ``fill_volume_m3``, ``fill_mass_kg``,
    ``soil_force_max_n``, ``soil_force_mean_n`` (|f_soil| over the steps in the soil),
    ``spilled_volume_m3``, ``max_depth_m``, ``drag_tip_error_max_m`` (|tip - reference| over the
    drag phase), ``supply_energy_j`` (+ ``supply_energy_method``), ``cycle_time_s`` (start of the
    approach to the end of the lift, without the hold)."""
    out = load.metrics()
    t = record["t"]
    err = np.linalg.norm(record["tip"] - reference.tip_at(t), axis=1)
    drag = phase_mask(reference.phases, t, "drag")
    out["drag_tip_error_max_m"] = float(err[drag].max()) if drag.any() else float("nan")
    out["supply_energy_j"], out["supply_energy_method"] = supply_energy(record)
    out["cycle_time_s"] = float(max(t1 for _, t1 in reference.phases.values()))
    return out


def pressure_warnings(record: Record) -> list[str]:
    """Relief valve open, cavitation (a chamber at vapour pressure): what a hopeless run shows."""
    pl = (record.meta.get("params") or {}).get("plant", {})
    out = []
    p = np.concatenate([record["p1"], record["p2"]], axis=1)
    relief, vapour = pl.get("relief_pressure"), pl.get("vapour_pressure")
    if relief is not None:
        at = np.any(p >= 0.995 * relief, axis=1)
        if at.any():
            out.append(f"relief valve open {np.mean(at) * 100:.1f} % of the run (pressure reached "
                       f"{p.max() / 1e6:.2f} MPa, relief {relief / 1e6:.2f} MPa)")
    if vapour is not None:
        at = np.any(p <= vapour + 1e3, axis=1)
        if at.any():
            out.append(f"cavitation: a chamber at vapour pressure {np.mean(at) * 100:.1f} % of the run")
    return out


#: a run is physically hopeless beyond these (metrics["warnings"])
SATURATION_WARN = 0.5  # fraction of the run with a valve fully open
TIP_ERROR_WARN_M = 0.5  # m


#: the record fields :func:`metrics` reads (a batch that keeps only the metrics records these)
METRIC_FIELDS = ("t", "q", "tip", "command", "p1", "p2", "f_ext")


def metrics(record: Record, reference: JointReference, *, kind: str, design: str, wall_time: float,
            scenario: dict | None = None) -> dict:
    """The task's numbers: tip and joint errors, saturation, pressures, times (SI units), and
    ``warnings``: what makes the run physically hopeless (saturated valves, relief open,
    cavitation, metres of tip error, a load the cylinders cannot hold); empty when none."""
    t = record["t"]
    tip_err = np.linalg.norm(record["tip"] - reference.tip_at(t), axis=1)
    q_err = reference.at(t) - record["q"]
    sat = np.abs(record["command"]) >= 1.0 - 1e-12
    out = {
        "controller": kind,
        "design": design,
        "tip_error_max_m": float(tip_err.max()),
        "tip_error_rms_m": float(np.sqrt(np.mean(tip_err**2))),
        "tip_error_final_m": float(tip_err[-1]),
        "joint_error_max_rad": {j: float(np.abs(q_err[:, i]).max()) for i, j in enumerate(JOINTS)},
        "joint_error_rms_rad": {j: float(np.sqrt(np.mean(q_err[:, i] ** 2))) for i, j in enumerate(JOINTS)},
        "valve_saturation_fraction": float(np.mean(np.any(sat, axis=1))),
        "valve_saturation_fraction_per_joint": {j: float(np.mean(sat[:, i])) for i, j in enumerate(JOINTS)},
        "max_pressure_pa": float(max(record["p1"].max(), record["p2"].max())),
        "min_pressure_pa": float(min(record["p1"].min(), record["p2"].min())),
        "load_max_n": float(np.linalg.norm(record["f_ext"], axis=1).max()),
        "sim_time_s": float(t[-1]),
        "wall_time_s": float(wall_time),
    }
    warnings = []
    if out["valve_saturation_fraction"] > SATURATION_WARN:
        warnings.append(f"valves saturated {out['valve_saturation_fraction'] * 100:.0f} % of the run")
    pressure = pressure_warnings(record)
    warnings += pressure
    if not math.isfinite(out["tip_error_max_m"]) or out["tip_error_max_m"] > TIP_ERROR_WARN_M:
        warnings.append(f"tip error {out['tip_error_max_m']:.2f} m: the machine did not follow the reference")
    if any(w.startswith("relief") for w in pressure) and out["tip_error_max_m"] > 0.1 and out["load_max_n"] > 0:
        warnings.append(f"the load ({out['load_max_n'] / 1e3:.1f} kN max) is more than the cylinders can hold "
                        "at relief pressure")
    out["warnings"] = warnings
    if scenario is not None:
        scn = {k: v for k, v in scenario.items() if not k.startswith("_")}
        scn["controller"] = {**scn.get("controller", {}), "kind": kind, "design": design}  # what actually ran
        out["scenario"] = scn
    return out


def run_task(scn: dict, *, kind: str | None = None, design: str | None = None, label: str | None = None,
             params=None, wrap_load=None) -> TaskRun:
    """Run one controller on the scenario. A run that diverges returns with ``error`` set and
    the partial record (nothing is lost). ``wrap_load(sim, load) -> f_ext`` (tests) may wrap
    the load the simulator calls."""
    kind = kind or scn["controller"]["kind"]
    design = design or scn["controller"].get("design") or default_design(kind)
    label = label or f"{kind} ({design})"
    params = params or scenario_params(scn)
    sim = Simulator(params)
    design_data = load_design(design)  # parsed once: its rate sets the reference grid
    reference = build_reference(scn, sim, design_data.period)
    controller = make_controller(kind, design_data, reference=reference, period=design_data.period)
    dig = is_dig(scn)
    load = build_dig_load(scn, reference, sim) if dig else build_load(scn, reference, sim.dt)
    f_ext = wrap_load(sim, load) if wrap_load is not None else load
    scn_meta = {k: v for k, v in scn.items() if not k.startswith("_")}
    t0, c0 = time.perf_counter(), time.thread_time()  # this thread's CPU: other threads may be busy too
    error = None
    try:
        record = sim.run(reference.duration, q0=reference.theta[0], controller=controller, f_ext=f_ext,
                         meta={"scenario": scn_meta, "label": label, "design": design, "reference": reference.description})
    except SimulationDiverged as exc:
        record, error = exc.record, str(exc)
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    if dig:
        add_dig_fields(record, load)
    m = metrics(record, reference, kind=kind, design=design, wall_time=wall, scenario=scn_meta)
    if dig:
        m.update(dig_metrics(record, reference, load))
        m["cpu_time_s"] = float(cpu)  # the run's CPU time over sim.run (a shared machine's wall time varies)
        m["real_time_factor_cpu"] = float(record["t"][-1] / cpu) if cpu > 0 else float("nan")
        load.restore()  # the simulator's model back to the empty bucket
    if error:
        m["error"] = error
    return TaskRun(label, kind, design, record, reference, m, error, dig=load.dig if dig else None)
