"""The closed-loop trajectory task (paper section 5): build reference, load, controller and
plant from a resolved scenario, run it, and measure it (``task/metrics.py``). What differs
between the line and the dig cycle is the scenario's task kind (``task/kinds.py``)."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from ..errors import SimulationDiverged, UserError
from ..plant.batch import BatchSimulator, dig_part, member_sim
from ..plant.record import Record
from ..plant.sim import Simulator
from ..synthesis.controllers import JointController, make_controller
from ..synthesis.design import load_design
from .disturbance import HarmonicLoad
from .kinds import harmonic_load, task_kind
from .metrics import metrics
from .scenario import default_design, scenario_params
from .trajectory import JointReference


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
    """The scenario's joint reference on the controller grid of ``period`` [s] (its task kind's)."""
    return task_kind(scn).reference(scn, sim, period)


def build_load(scn: dict, reference: JointReference, dt: float) -> HarmonicLoad:
    """The scenario's harmonic load (``[disturbance]``) at the physics step ``dt`` [s]."""
    return harmonic_load(scn, reference, dt)


#: the reference grid of a user's controller factory [s] (our designs' 1 kHz)
USER_REFERENCE_PERIOD = 1e-3
#: the kind recorded for a user's controller (metrics ``controller``)
USER_KIND = "user"


class UserController:
    """A user's controller behind the simulator's protocol (``period``, ``reset(t, q, qd, p1, p2)``,
    ``step(t, q, qd, p1, p2) -> 3 valve commands``; docs/interfaces.md), checked at every step: a
    command that is not three finite numbers stops the run as diverged (the partial record kept),
    saying at which step and time. Its ``ref`` / ``dhat`` attributes are recorded if it has them."""

    def __init__(self, inner, name: str):
        for method in ("reset", "step"):
            if not callable(getattr(inner, method, None)):
                raise UserError(f"controller {name}: has no {method}() method (the protocol: period, reset, step; "
                                "docs/interfaces.md)")
        period = getattr(inner, "period", None)
        if isinstance(period, bool) or not isinstance(period, (int, float)) or not (math.isfinite(period) and period > 0):
            raise UserError(f"controller {name}: period must be a positive number of seconds, got {period!r}")
        self.inner, self.name, self.period = inner, name, float(period)
        self._k = 0

    def reset(self, t, q, qd=None, p1=None, p2=None):
        self._k = 0
        try:
            return self.inner.reset(t, q, qd, p1, p2)
        except Exception as exc:  # noqa: BLE001 - the user's reset (called before the run's loop): one line
            raise UserError(f"controller {self.name}: reset raised {type(exc).__name__}: {exc}") from None

    def step(self, t, q, qd=None, p1=None, p2=None):
        out = self.inner.step(t, q, qd, p1, p2)
        self._k += 1
        try:
            u = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            u = None
        if u is None or u.shape != (3,) or not np.all(np.isfinite(u)):
            raise ValueError(f"controller {self.name} step {self._k} (t = {t:.4f} s) returned {out!r}: "
                             "expected 3 finite valve commands")
        return u

    @property
    def ref(self):
        return _three(getattr(self.inner, "ref", None))

    @property
    def dhat(self):
        return _three(getattr(self.inner, "dhat", None))


_NAN3 = (math.nan,) * 3


def _three(value):
    """A user controller's optional ``ref`` / ``dhat``: three numbers, else NaN (recorded as such)."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return _NAN3
    return tuple(v.tolist()) if v.shape == (3,) else _NAN3


def user_controller(controller, reference: JointReference, name: str | None = None) -> UserController:
    """``controller``: an object with the protocol, or a factory ``factory(reference)`` returning
    one for this scenario's ``reference`` (a :class:`JointReference`: ``reference.at(times)``)."""
    name = name or getattr(controller, "__name__", None) or type(controller).__name__
    if isinstance(controller, type) or (not callable(getattr(controller, "step", None)) and callable(controller)):
        try:
            controller = controller(reference)
        except UserError:
            raise
        except Exception as exc:  # noqa: BLE001 - the user's factory: one line, not a traceback
            raise UserError(f"controller {name}: the factory raised {type(exc).__name__}: {exc}") from None
    return UserController(controller, name)


def _vectorized_factory(factory, reference: JointReference, name: str):
    """``BatchSimulator.run_vectorized``'s ``factory(ids)`` for one plant: the user's
    ``factory([reference])``, its failure one line."""

    def make(ids):
        try:
            return factory([reference] * len(ids))
        except UserError:
            raise
        except Exception as exc:  # noqa: BLE001 - the user's factory: one line, not a traceback
            raise UserError(f"controller {name}: the factory raised {type(exc).__name__}: {exc}") from None

    return make


#: set to 1 to run every single task on Simulator.run's Python loop (the reference for the compiled one)
PYTHON_LOOP_ENV = "EXCAVATOR_MJ_PYTHON_LOOP"


def compiled_loop(controller, f_ext, swing=None) -> bool:
    """Whether a single run can go to the batch engine's compiled loop (issue 21 item 2): our
    stacked controller (not a user's callable); no load, one tabulated in time, or our dig
    cycle's or truck-loading cycle's soil (``terrain.DigLoad``, ``truck_loading.TruckLoad``:
    stepped inside the loop, ``plant.batch.DigMembers``) without ``soil.estimate``; no swing or
    our swing controller. The Python loop stays for the rest (a user's controller or load, a
    wrapped load, an open-loop swing command, the soil estimate that replays the run on its
    simulator) and when ``EXCAVATOR_MJ_PYTHON_LOOP=1``."""
    if not isinstance(controller, JointController) or os.environ.get(PYTHON_LOOP_ENV) == "1":
        return False
    if swing is not None and not hasattr(swing, "reference_at"):
        return False
    if f_ext is None or hasattr(f_ext, "tabulate"):
        return True
    dig = dig_part(f_ext)
    return dig is not None and getattr(f_ext, "estimate_sim", None) is None


def run_task(scn: dict, *, kind: str | None = None, design: str | None = None, label: str | None = None,
             params=None, wrap_load=None, controller=None) -> TaskRun:
    """Run one controller on the scenario. A run that diverges returns with ``error`` set and
    the partial record (nothing is lost). ``wrap_load(sim, load) -> f_ext`` (tests) may wrap
    the load the simulator calls. ``controller``: a user's controller instead of ``kind`` (an
    object with the protocol, or ``factory(reference)``: :func:`user_controller`); it sees only
    what the sensors give and the reference, and is recorded as kind ``"user"``."""
    params = params or scenario_params(scn)
    sim = Simulator(params)
    task = task_kind(scn)
    vectorized = controller is not None and bool(getattr(controller, "vectorized", False))
    if controller is not None:
        name = label or getattr(controller, "__name__", None) or type(controller).__name__
        reference = task.reference(scn, sim, USER_REFERENCE_PERIOD)
        if vectorized:  # the vectorised protocol on one plant: the batch engine's session (docs/interfaces.md)
            factory = controller
            controller = _vectorized_factory(factory, reference, name)
        else:
            controller = user_controller(controller, reference, name)
        kind, design, label = USER_KIND, name, label or f"{USER_KIND} ({name})"
    else:
        kind = kind or scn["controller"]["kind"]
        design = design or scn["controller"].get("design") or default_design(kind)
        label = label or f"{kind} ({design})"
        design_data = load_design(design)  # parsed once: its rate sets the reference grid
        reference = task.reference(scn, sim, design_data.period)
        controller = make_controller(kind, design_data, reference=reference, period=design_data.period)
    load = task.load(scn, reference, sim)
    f_ext = wrap_load(sim, load) if wrap_load is not None else load
    swing = task.swing(scn, reference, sim) if hasattr(task, "swing") else None  # the truck-loading cycle's
    scn_meta = {k: v for k, v in scn.items() if not k.startswith("_")}
    meta = {"scenario": scn_meta, "label": label, "design": design, "reference": reference.description}
    t0, c0 = time.perf_counter(), time.thread_time()  # this thread's CPU: other threads may be busy too
    error = None
    if vectorized:
        if f_ext is not None and not hasattr(f_ext, "tabulate"):
            raise UserError(f"controller {name}: a vectorised controller runs on the batch engine, which does not "
                            "run this task's state-dependent load (digging) yet")
        res = BatchSimulator.of(sim, 1, nthread=1).run_vectorized(controller, [reference.duration],
                                                                 q0=[reference.theta[0]], loads=[f_ext], meta=[meta],
                                                                 name=f"controller {name}")[0]
        record, error = res.record, res.error
        record.meta.pop("batch_index", None)
        record.meta["controller"] = name
    elif compiled_loop(controller, f_ext, swing):
        # our controller and a load tabulated in time or our soil (and swing): the batch engine's compiled
        # loop with one member, the same record bit for bit as Simulator.run's Python loop
        # (tests/test_single_compiled.py, tests/test_batch_dig.py, tests/test_batch_truck.py)
        res = BatchSimulator.of(sim, 1, nthread=1).run([reference.duration], q0=[reference.theta[0]],
                                                      controllers=[controller], loads=[f_ext], meta=[meta],
                                                      swings=[swing] if sim.info.swing else None)[0]
        record, error = res.record, res.error
        record.meta.pop("batch_index", None)
        sim = member_sim(sim, load)  # the member's own model: its bucket as the run left it
    else:
        try:
            record = sim.run(reference.duration, q0=reference.theta[0], controller=controller, f_ext=f_ext, meta=meta,
                             swing=swing)
        except SimulationDiverged as exc:
            record, error = exc.record, str(exc)
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    m = metrics(record, reference, kind=kind, design=design, wall_time=wall, scenario=scn_meta)
    task.tipping_margin(m, record, sim, load)
    if record.n_samples >= 2:  # a run stopped at its first step has nothing for the kind to measure
        m.update(task.finish(record, reference, load, cpu))
    if error:
        m["error"] = error
    return TaskRun(label, kind, design, record, reference, m, error, dig=task.outcome(load))
