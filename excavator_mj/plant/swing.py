"""The swing in a single run (issue 20 item 1; docs/machine.md "Swing"): its valve command, the
parking brake and the swing's record fields, for ``Simulator.run`` on a plant with the swing
joint (``plant.model = "machine_swing"``).

The swing motor itself is the kernel's fourth hydraulic row (``kernel.swing_row``: a rotary row
on the machine circuit, so it shares the pumps, the load-sensing signal and the post-compensated
flow sharing with boom, arm and bucket). Here:

* the command: ``swing(t) -> u`` (open loop) or a swing controller sampled at its ``period``
  (``step(t, psi, psi_dot, p_a, p_b) -> u``), u in [-1, 1], +1 turns the upper structure
  counter-clockwise seen from above (+psi);
* the parking brake: spring-applied, released by the pilot pressure of a swing command; it
  engages once the swing valve has been in neutral (|u| < :data:`NEUTRAL`) for
  ``swing.brake_delay`` and releases as a command arrives. Engaged, it is a dry-friction
  torque of ``swing.brake_torque`` on the swing joint (MuJoCo's ``frictionloss`` constraint:
  it holds any torque up to that, and slips beyond). The run starts parked (brake on).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import UserError
from . import kernel as kn
from .callbacks import call_number
from .record import Record

#: |command| below this is the swing lever's neutral (the brake's release pilot stays off) [-]
NEUTRAL = 0.02
#: the swing's record fields: name -> (columns, unit, meaning)
SWING_FIELDS = {
    "swing_angle": (1, "rad", "swing angle psi of the upper structure, counter-clockwise from above, 0 = forward"),
    "swing_rate": (1, "rad/s", "swing angular velocity"),
    "swing_p": (2, "Pa", "swing motor port pressures A (drives +psi), B"),
    "swing_torque": (1, "N m", "swing motor torque D (p_A - p_B) on the upper structure"),
    "swing_command": (1, "1", "swing valve command as given, normalised [-1, 1]"),
    "swing_spool": (1, "1", "swing spool position, normalised"),
    "swing_ref": (1, "rad", "swing controller's reference angle (NaN in open loop)"),
    "swing_brake": (1, "1", "parking brake engaged (1) or released (0)"),
    "swing_flow": (1, "m^3/s", "valve flow into port A (negative: into port B)"),
    "tip_world": (3, "m", "bucket tip position x, y, z in the world (the record's tip is its x, z)"),
}
LAYOUT = [(name, n) for name, (n, _, _) in SWING_FIELDS.items()]
_WIDTH = sum(n for _, n in LAYOUT)


def swing_variant(params):
    """``params`` on the model with the swing: the 20 t machine's ``machine`` becomes
    ``machine_swing`` (the same machine, its upper structure on the swing joint); a
    ``machine_swing`` plant as it is; None for a model without a swing variant (the paper's)."""
    import dataclasses

    if params.plant.model == "machine_swing":
        return params
    if params.plant.model == "machine":
        return dataclasses.replace(params, plant=dataclasses.replace(params.plant, model="machine_swing"))
    return None


class SwingDrive:
    """One run's swing: command, brake and record rows (see the module docstring)."""

    def __init__(self, sim, swing, steps: int):
        m, d, info, hyd = sim.model, sim.data, sim.info, sim.hydraulics
        sp = sim.params.swing
        self.model, self.dof = m, info.swing_dof
        self.friction = float(m.dof_frictionloss[self.dof])
        self.brake_torque = sp.brake_torque
        self.delay_steps = int(round(sp.brake_delay / sim.dt))
        self.controller = swing if hasattr(swing, "step") else None
        self.open_loop = swing if self.controller is None and swing is not None else None
        if self.open_loop is not None and not callable(self.open_loop):
            raise UserError("swing: must be a callable swing(t) -> u or a swing controller with step()")
        self.ratio = 1
        if self.controller is not None:
            self.ratio = int(round(self.controller.period / sim.dt))
            if self.ratio < 1 or abs(self.ratio * sim.dt - self.controller.period) > 1e-9:
                raise UserError(f"swing.period: {self.controller.period} s must be a multiple of the step {sim.dt} s")
        self.psi = d.qpos[info.swing_qpos:info.swing_qpos + 1]
        self.psid = d.qvel[self.dof:self.dof + 1]
        st = hyd.state[0]
        self.p1, self.p2, self.force, self.spool, self.q1 = st[kn.P1], st[kn.P2], st[kn.FORCE], st[kn.SPOOL], st[kn.Q1]
        self.tip = d.site_xpos[info.tip_site]
        self.table = np.empty((steps, _WIDTH))
        self.u = 0.0
        self.neutral = self.delay_steps  # parked: the lever has been in neutral long enough
        self.engaged = True
        m.dof_frictionloss[self.dof] = self.friction + self.brake_torque
        if self.controller is not None:
            self.controller.reset(0.0, float(self.psi[0]))

    def command(self, i: int, t: float, cmd) -> None:
        """Step ``i``'s swing valve command into ``cmd[0, 3]`` and the brake's state."""
        if self.controller is not None:
            if i % self.ratio == 0:
                self.u = call_number("swing", self.controller.step, t, float(self.psi[0]), float(self.psid[0]),
                                     float(self.p1[3]), float(self.p2[3]))
        elif self.open_loop is not None:
            self.u = call_number("swing", self.open_loop, t)
        cmd[0, 3] = self.u
        self.neutral = self.neutral + 1 if abs(self.u) < NEUTRAL else 0
        engaged = self.neutral >= self.delay_steps
        if engaged != self.engaged:
            self.engaged = engaged
            self.model.dof_frictionloss[self.dof] = self.friction + (self.brake_torque if engaged else 0.0)

    def record(self, i: int, t: float) -> None:
        ref = getattr(self.controller, "ref", math.nan) if self.controller is not None else math.nan
        self.table[i] = (self.psi[0], self.psid[0], self.p1[3], self.p2[3], self.force[3], self.u, self.spool[3],
                         ref, 1.0 if self.engaged else 0.0, self.q1[3], self.tip[0], self.tip[1], self.tip[2])

    def release(self) -> None:
        """The model's swing friction back to its own (the next run starts from the model)."""
        self.model.dof_frictionloss[self.dof] = self.friction

    def fields(self, rows: int) -> dict:
        """The swing fields of the first ``rows`` steps (views of the run's table)."""
        return Record.from_block(self.table[:rows], LAYOUT)

    def meta(self) -> dict:
        return {"controller": getattr(self.controller, "name", None), "brake_torque_nm": self.brake_torque,
                "brake_delay_steps": self.delay_steps}
