"""``excavator_mj/Dig-v0``: the dig cycle (approach, penetrate, drag, curl, lift, hold through the
soil, docs/soil.md) as a Gymnasium environment, one plant (:class:`DigEnv`) or N plants on the
batch engine (:class:`DigVectorEnv`), built as ``Track-v0`` (``rl/track.py``): the same spaces,
control modes, reward, termination and autoreset, on ``BatchSession``s whose compiled loop
steps each member's soil force (``plant.batch.DigMembers``, the kernel of ``Simulator.run``'s
``DigLoad``), so a zero-residual episode is our DOB's ``run_task`` of the scenario bit for bit.

The observation is Track-v0's plus what a real machine's machine-control system knows without
seeing the soil: the phase of the cycle (one-hot, from the plan), the tip x, z from the sensed
joint angles (forward kinematics) and that tip's depth below the surveyed ground (the terrain
before the dig). The soil parameters are never observed; ``soils`` lists presets of which one
is drawn from the env's seeded generator at every reset. docs/rl.md has the table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import gymnasium as gym
import numpy as np

from ..errors import UserError
from ..plant.soil import PRESETS
from ..task.kinds import add_dig_fields, build_dig_load, build_digging, soil_model
from ..task.kinematics import Kinematics
from ..paths import scenarios_dir
from ..task.scenario import load_scenario
from .track import TrackConfig, TrackEnv, TrackVectorEnv, _Core

DIG_ID = "excavator_mj/Dig-v0"
#: the bounds of the dig observations: tip x, z and depth [m]
OBS_TIP = 20.0


@dataclass(frozen=True)
class DigConfig(TrackConfig):
    """Track-v0's settings (``TrackConfig``; ``scenario`` None: scenarios/dig.toml, whose
    ``trajectory.kind`` must be ``dig``) plus ``soils``: soil presets (names of
    ``plant.soil.PRESETS``) of which one is drawn uniformly at every reset (empty: the
    scenario's ``[soil]`` every episode). ``overrides`` of ``soil.*`` fields apply to each."""

    soils: tuple = ()
    ENV: ClassVar[str] = "Dig-v0"

    def check(self) -> None:
        super().check()
        s = self.soils
        if not isinstance(s, (list, tuple)) or not all(isinstance(x, str) for x in s):
            raise UserError(f"Dig-v0: soils must be a list of soil presets ({', '.join(PRESETS)}), got {s!r}")
        for x in s:
            if x not in PRESETS:
                raise UserError(f"Dig-v0: soils: unknown preset {x!r} (choose {', '.join(PRESETS)})")


class _DigCore(_Core):
    """Track-v0's core on the dig cycle: the dig load per episode (a soil drawn from ``soils``),
    the dig observations, the fill in ``info``, the dig fields in the record."""

    KIND, OTHER = "dig", "excavator_mj/Track-v0"

    @staticmethod
    def scenario_path(cfg):
        return scenarios_dir() / "dig.toml" if cfg.scenario is None else cfg.scenario

    def __init__(self, cfg: DigConfig, n: int, record: bool):
        super().__init__(cfg, n, record)
        path = self.scenario_path(cfg)
        self.soil_scns = [self.scn] if not cfg.soils else [
            load_scenario(path, {**cfg.overrides, "soil.preset": name}, params=cfg.params) for name in cfg.soils]
        for scn in self.soil_scns:
            soil_model(scn.get("soil"))  # its tables built once, here (not at a reset)
        self.soil_names = [scn["soil"].get("preset", "") for scn in self.soil_scns]
        self.loads = [None] * self.n
        self.soil = np.array([self.soil_names[0]] * self.n)
        # the plan's phases and the surveyed ground (the terrain before the dig)
        phases = self.reference.phases
        self.phase_names = tuple(phases) + ("hold",)
        self.phase_ends = np.array([t1 for _, t1 in phases.values()])
        ground = build_digging(self.scn).terrain
        self.survey_x, self.survey_h = ground.x.copy(), ground.h_initial.copy()
        self.kin = Kinematics.from_params(self.sim.params, self.sim.info.joint_range)

    def extra_bounds(self):
        nph = len(self.reference.phases) + 1
        lo = np.concatenate([np.zeros(nph), [-OBS_TIP] * 3])
        hi = np.concatenate([np.ones(nph), [OBS_TIP] * 3])
        return lo, hi

    # -- episodes -----------------------------------------------------------------------------
    def load(self, rng: np.random.Generator):
        """The dig load of an episode: a fresh terrain and an empty bucket in a soil drawn from
        ``soils`` (then the ``randomize`` keys), both from ``rng``."""
        j = int(rng.integers(len(self.soil_scns))) if len(self.soil_scns) > 1 else 0
        load = build_dig_load(self.drawn(self.soil_scns[j], rng), self.reference, self.sim)
        load.soil_name = self.soil_names[j]
        return load

    def restart(self, members, loads) -> None:
        for m, ld in zip(members, loads):
            self.loads[m] = ld
            self.soil[m] = ld.soil_name
        super().restart(members, loads)

    # -- what the agent sees and gets ---------------------------------------------------------
    def extra_observation(self) -> np.ndarray:
        """(n, 6 + 3): the phase (one-hot: approach, penetrate, drag, curl, lift, hold) at the
        control instant, the tip x, z [m] of the sensed angles and its depth [m] below the
        surveyed ground (positive in the soil)."""
        t = self.k * self.period
        phase = np.searchsorted(self.phase_ends, t, side="right")
        onehot = np.zeros((self.n, len(self.phase_names)))
        onehot[np.arange(self.n), np.minimum(phase, len(self.phase_names) - 1)] = 1.0
        x, z, _ = self.kin.fk(self.sensed[:, 0:3])
        depth = np.interp(x, self.survey_x, self.survey_h) - z
        return np.column_stack([onehot, x, z, depth])

    def extra_info(self) -> dict:
        """``fill_volume`` [m^3, bank] in the bucket and ``soil`` (the preset: for evaluation
        and logging; it is not in the observation)."""
        fill = np.array([ld.dig.fill_volume if ld is not None else 0.0 for ld in self.loads])
        return {"fill_volume": fill, "soil": self.soil.copy()}

    def record(self, m: int):
        record = super().record(m)
        add_dig_fields(record, self.loads[m])  # f_soil, depth, fill from the load's log
        return record


class DigEnv(TrackEnv):
    """One plant on the dig cycle (module docstring; ``DigConfig`` for the settings)."""

    _config_cls, _core_cls = DigConfig, _DigCore

    @property
    def horizon(self) -> int:
        """Actions per episode (the cycle's duration + hold over the control period)."""
        return self._core.horizon


class DigVectorEnv(TrackVectorEnv):
    """N plants on the dig cycle on the batch engine (``TrackVectorEnv``'s autoreset); env i's
    episodes equal those of a :class:`DigEnv` reset with ``seed + i`` step for step."""

    _config_cls, _core_cls = DigConfig, _DigCore


def register_dig() -> None:
    """Register ``excavator_mj/Dig-v0`` (once)."""
    if DIG_ID in gym.registry:
        return
    gym.register(DIG_ID, entry_point="excavator_mj.rl.dig:DigEnv",
                 vector_entry_point="excavator_mj.rl.dig:DigVectorEnv")
