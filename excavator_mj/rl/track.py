"""``excavator_mj/Track-v0``: the paper's straight-line task as a Gymnasium environment, one plant
(:class:`TrackEnv`) or N plants on the batch engine (:class:`TrackVectorEnv`, a native
``gymnasium.vector.VectorEnv``: one process, the compiled step loop between actions,
``plant.batch.BatchSession``). docs/rl.md describes the spaces, the reward and the config.

Per action (one control period, ``control_period`` s, default 20 ms): the valve commands in
[-1, 1]^3 are held over the period (``mode = "valves"``), or, with ``mode = "residual"``, our
``residual_kind`` controller (default p+ff+hinf-dob of ``control/tuned.toml``) runs at its own
rate inside the loop and the action, times ``residual_scale``, is added to its saturated
command (the observers see the command applied). The observation is what the sensors give at
the next control instant plus the reference ahead; the reward is minus the tip error there.
The single env is the vector env with one plant: the same kernels, so the vector env equals N
single envs step for step (tests/test_rl.py).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, fields
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..errors import UserError
from ..plant.batch import BatchSession, BatchSimulator
from ..plant.sim import Simulator
from ..synthesis.controllers import make_controller
from ..synthesis.design import load_design
from ..task.runner import USER_REFERENCE_PERIOD, build_load, build_reference
from ..task.scenario import load_scenario, scenario_params

TRACK_ID = "excavator_mj/Track-v0"
MODES = ("valves", "residual")
#: pressures in the observation are in MPa (the sensors give Pa)
PRESSURE_SCALE = 1e-6
#: the observation's bounds: angles [rad], rates [rad/s], pressures [MPa]
OBS_ANGLE, OBS_RATE, OBS_P_LO, OBS_P_HI = 2.0 * math.pi, 20.0, -1.0, 100.0


@dataclass(frozen=True)
class TrackConfig:
    """The environment's settings (keyword arguments of ``gymnasium.make``/``make_vec``).

    Task: ``scenario`` (a scenario file; None: scenarios/paper.toml), ``params`` (a preset or
    parameter file, ``load_scenario``'s), ``overrides`` (dotted scenario/plant keys, as ``--set``),
    ``randomize`` ({"disturbance.KEY": [lo, hi]}: drawn uniformly from the env's seeded generator
    at every reset; only the load's keys: the plant and path stay those of the config).
    Control: ``control_period`` [s] (a multiple of the physics step), ``mode`` (``valves`` or
    ``residual``), ``residual_kind`` / ``residual_design`` / ``residual_scale`` (command units per
    unit action). Observation: ``lookahead`` (control periods ahead of now whose reference angles
    are observed). Reward per step: ``-(tip_error_weight * e + action_weight * |a|^2)``, e the
    tip error [m] at the next control instant, and ``-termination_penalty`` once on termination.
    Termination: the plant left its physical envelope (hydraulics or MuJoCo) or e >
    ``max_tip_error`` [m]; truncation: the path's end (its duration + hold). ``record``: keep the
    run record (the Rerun log; default on for one plant, off for a vector env). ``nthread``:
    threads of the vector env's shards (0: the CPU count). ``render_width`` / ``render_height``:
    the rgb_array frame."""

    scenario: str | None = None
    params: str | None = None
    overrides: dict = field(default_factory=dict)
    randomize: dict = field(default_factory=dict)
    control_period: float = 0.02
    mode: str = "valves"
    residual_kind: str = "p+ff+hinf-dob"
    residual_design: str = "tuned.toml"
    residual_scale: float = 0.3
    lookahead: tuple = (0, 1, 2, 5, 10)
    tip_error_weight: float = 1.0
    action_weight: float = 0.0
    max_tip_error: float = 0.5
    termination_penalty: float = 0.0
    record: bool | None = None
    nthread: int = 0
    render_width: int = 480
    render_height: int = 360
    ENV: ClassVar[str] = "Track-v0"  # the id's name in messages

    @classmethod
    def of(cls, kwargs: dict) -> "TrackConfig":
        names = {f.name for f in fields(cls)}
        for k in kwargs:
            if k not in names:
                raise UserError(f"{cls.ENV}: unknown setting {k!r} (settings: {', '.join(sorted(names))})")
        cfg = cls(**kwargs)
        cfg.check()
        return cfg

    def check(self) -> None:
        def number(name, lo=0.0, strict=True):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or \
                    (v <= lo if strict else v < lo):
                raise UserError(f"{self.ENV}: {name} must be a finite number {'>' if strict else '>='} {lo}, got {v!r}")

        number("control_period")
        number("residual_scale", strict=False)
        number("tip_error_weight", strict=False)
        number("action_weight", strict=False)
        number("max_tip_error")
        number("termination_penalty", strict=False)
        if self.mode not in MODES:
            raise UserError(f"{self.ENV}: mode must be one of {MODES}, got {self.mode!r}")
        la = self.lookahead
        if not (isinstance(la, (list, tuple)) and la and all(isinstance(j, int) and not isinstance(j, bool)
                                                              and 0 <= j <= 10000 for j in la)):
            raise UserError(f"{self.ENV}: lookahead must be a list of control-period counts >= 0, got {la!r}")
        if not isinstance(self.overrides, dict):
            raise UserError(f"{self.ENV}: overrides must be a table of dotted keys")
        if not isinstance(self.randomize, dict):
            raise UserError(f"{self.ENV}: randomize must be a table {{\"disturbance.KEY\": [lo, hi]}}")
        for k, v in self.randomize.items():
            if not (isinstance(k, str) and k.startswith("disturbance.")):
                raise UserError(f"{self.ENV}: randomize.{k}: only the load's keys (disturbance.*) can be drawn per episode")
            try:
                lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                lo = hi = math.nan
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise UserError(f"{self.ENV}: randomize.{k}: expected [lo, hi] finite numbers, lo <= hi, got {v!r}")
        if isinstance(self.nthread, bool) or not isinstance(self.nthread, int) or self.nthread < 0:
            raise UserError(f"{self.ENV}: nthread must be an integer >= 0, got {self.nthread!r}")
        for name in ("render_width", "render_height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 16 <= v <= 4096:
                raise UserError(f"{self.ENV}: {name} must be an integer in [16, 4096], got {v!r}")


class _Core:
    """N plants of the task on sessions of the batch engine (its shards): spaces, reward,
    observation, per-member restarts."""

    KIND, OTHER = "line", "excavator_mj/Dig-v0"

    @staticmethod
    def scenario_path(cfg):
        return cfg.scenario

    def __init__(self, cfg: TrackConfig, n: int, record: bool):
        self.cfg, self.n = cfg, int(n)
        if self.n < 1:
            raise UserError(f"{cfg.ENV}: num_envs must be >= 1, got {n!r}")
        self.scn = load_scenario(self.scenario_path(cfg), dict(cfg.overrides), params=cfg.params)
        if self.scn["trajectory"].get("kind", "line") != self.KIND:
            raise UserError(f"{cfg.ENV}: trajectory.kind must be {self.KIND!r} ({self.OTHER} is the other task)")
        self.sim = Simulator(scenario_params(self.scn))
        dt = self.dt = self.sim.dt
        ratio = int(round(cfg.control_period / dt))
        if ratio < 1 or abs(ratio * dt - cfg.control_period) > 1e-9:
            raise UserError(f"{self.cfg.ENV}: control_period {cfg.control_period} s must be a multiple of the step {dt} s")
        self.ratio, self.period = ratio, ratio * dt
        ctls = None
        if cfg.mode == "residual":
            des = load_design(cfg.residual_design)
            if ratio % int(round(des.period / dt)):
                raise UserError(f"{self.cfg.ENV}: control_period {cfg.control_period} s must be a multiple of the "
                                f"design's period {des.period} s (mode residual)")
            self.reference = build_reference(self.scn, self.sim, des.period)
            ctl = make_controller(cfg.residual_kind, des, reference=self.reference, period=des.period)
            ctls = [ctl] * self.n  # the session reads its matrices only
        else:
            self.reference = build_reference(self.scn, self.sim, USER_REFERENCE_PERIOD)
        ref = self.reference
        self.horizon = int(round(ref.duration / dt)) // ratio  # actions per episode
        if self.horizon < 1:
            raise UserError(f"{self.cfg.ENV}: the path ({ref.duration} s) is shorter than one control period")
        times = np.minimum(np.arange(self.horizon + 1 + max(cfg.lookahead)) * self.period, ref.duration)
        self.theta_ctl = ref.at(times)
        self.tip_ctl = ref.tip_at(times[: self.horizon + 1])
        self.lookahead = np.asarray(cfg.lookahead, dtype=np.int64)
        for k, (lo, hi) in cfg.randomize.items():  # the drawn values' range is checked once, at both ends
            for v in (lo, hi):
                load_scenario(self.scenario_path(cfg), {**cfg.overrides, k: float(v)}, params=cfg.params)
        self.batch = BatchSimulator.of(self.sim, self.n, nthread=cfg.nthread)
        shards = self.batch.shards()
        fields_ = None if record else ()
        q0 = ref.theta[0]
        self.sessions = [BatchSession(self.batch, self.period, self.horizon * self.period, ids=ids,
                                      q0=[q0] * len(ids), loads=[None] * len(ids),
                                      controllers=None if ctls is None else [ctls[i] for i in ids], fields=fields_)
                         for ids in shards]
        self.where = [(j, k) for j, ids in enumerate(shards) for k in range(len(ids))]  # member -> (session, index)
        self.k = np.zeros(self.n, dtype=np.int64)  # actions taken in the episode
        self.sensed = np.zeros((self.n, 12))
        self.tip = np.zeros((self.n, 2))
        self.status = np.zeros(self.n, dtype=np.int64)
        self.started = False
        workers = min(cfg.nthread or os.cpu_count() or 1, len(self.sessions))
        self.pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None
        # the observation's bounds (docs/rl.md; values beyond them, e.g. of a diverged plant, are clipped)
        la = len(self.lookahead)
        lo = np.concatenate([[-OBS_ANGLE] * 3, [-OBS_RATE] * 3, [OBS_P_LO] * 6, [-OBS_ANGLE] * 3 * la, [0.0]])
        self.obs_lo, self.obs_hi = lo.astype(np.float32), (-lo).astype(np.float32)
        self.obs_lo[6:12], self.obs_hi[6:12] = OBS_P_LO, OBS_P_HI
        self.obs_hi[-1] = 1.0
        xlo, xhi = self.extra_bounds()  # the task's own observations, after the progress
        self.obs_lo = np.concatenate([self.obs_lo, np.asarray(xlo, dtype=np.float32)])
        self.obs_hi = np.concatenate([self.obs_hi, np.asarray(xhi, dtype=np.float32)])
        self.observation_space = spaces.Box(self.obs_lo, self.obs_hi, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)

    # -- episodes -----------------------------------------------------------------------------
    def load(self, rng: np.random.Generator):
        """The harmonic load of an episode (``randomize`` drawn from ``rng``)."""
        return build_load(self.drawn(self.scn, rng), self.reference, self.dt)

    def drawn(self, scn: dict, rng: np.random.Generator) -> dict:
        """``scn`` with the ``randomize`` keys drawn from ``rng`` (in the keys' sorted order)."""
        if self.cfg.randomize:
            d = dict(scn["disturbance"])
            for k, (lo, hi) in sorted(self.cfg.randomize.items()):
                d[k.split(".", 1)[1]] = float(rng.uniform(float(lo), float(hi)))
            scn = {**scn, "disturbance": d}
        return scn

    def restart(self, members, loads) -> None:
        """Members (indices) from t = 0 with their loads; the others stay where they are."""
        by: dict[int, tuple[list, list]] = {}
        for m, ld in zip(members, loads):
            j, k = self.where[m]
            by.setdefault(j, ([], []))[0].append(k)
            by[j][1].append(ld)
        for j, (ks, lds) in by.items():
            ses = self.sessions[j]
            if not self.started:
                for k, ld in zip(ks, lds):
                    ses.loads[k] = ld
            elif len(ks) == ses.n:
                for k, ld in zip(ks, lds):
                    ses.loads[k] = ld
                ses.start()
                continue
            else:
                ses.restart(ks, loads=lds)
        if not self.started:
            for ses in self.sessions:
                ses.start()
            self.started = True
        for m in members:
            self.k[m] = 0
        self._gather()

    def _gather(self) -> None:
        ofs = 0
        for ses in self.sessions:
            sl = slice(ofs, ofs + ses.n)
            self.sensed[sl] = ses.sensed
            self.tip[sl] = ses.tip
            self.status[sl] = ses.status
            ofs += ses.n

    def advance(self, actions) -> None:
        """One control period of every running member with actions (n, 3) (clipped to [-1, 1])."""
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.n, 3), -1.0, 1.0)
        u = a * self.cfg.residual_scale if self.cfg.mode == "residual" else a
        jobs, ofs = [], 0
        for ses in self.sessions:
            jobs.append((ses, u[ofs:ofs + ses.n]))
            ofs += ses.n
        if self.pool is None:
            for ses, uu in jobs:
                ses.advance(uu)
        else:
            for f in [self.pool.submit(ses.advance, uu) for ses, uu in jobs]:
                f.result()
        running = self.status == 0
        self.k[running] += 1
        self._gather()
        return a

    def stop(self, members, message: str) -> None:
        for m in members:
            j, k = self.where[m]
            self.sessions[j].stop([k], message)
        self._gather()

    # -- what the agent sees and gets ---------------------------------------------------------
    def observation(self) -> np.ndarray:
        s = self.sensed
        idx = np.minimum(self.k[:, None] + self.lookahead[None, :], len(self.theta_ctl) - 1)
        ahead = self.theta_ctl[idx].reshape(self.n, -1)
        obs = np.concatenate([s[:, 0:6], s[:, 6:12] * PRESSURE_SCALE, ahead,
                              (self.k / self.horizon)[:, None], self.extra_observation()], axis=1)
        obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
        return np.clip(obs, self.obs_lo, self.obs_hi, out=obs)

    def extra_bounds(self):
        """The bounds (lo, hi) of the task's own observations (none for the line)."""
        return np.zeros(0), np.zeros(0)

    def extra_observation(self) -> np.ndarray:
        """(n, m) the task's own observations (none for the line)."""
        return np.zeros((self.n, 0))

    def tip_error(self) -> np.ndarray:
        ref = self.tip_ctl[np.minimum(self.k, self.horizon)]
        return np.hypot(*(self.tip - ref).T)

    def outcome(self, a):
        """(reward, terminated, truncated, tip error) after an action ``a`` (n, 3)."""
        cfg = self.cfg
        e = self.tip_error()
        diverged = (self.status != 0) & (self.status != 1)
        e = np.where(np.isfinite(e), e, cfg.max_tip_error)
        terminated = diverged | (e > cfg.max_tip_error)
        truncated = (self.k >= self.horizon) & ~terminated
        reward = -(cfg.tip_error_weight * e + cfg.action_weight * np.sum(a * a, axis=1))
        reward = reward - cfg.termination_penalty * terminated
        return reward, terminated, truncated, e

    def extra_info(self) -> dict:
        """Per-member numbers the task adds to ``info`` (name -> (n,) array; none for the line)."""
        return {}

    def error(self, m: int):
        j, k = self.where[m]
        return self.sessions[j].error(k)

    def record(self, m: int):
        j, k = self.where[m]
        ses = self.sessions[j]
        if not ses.recording:
            raise UserError(f"{self.cfg.ENV}: this env keeps no record (record=True to keep one)")
        return ses.record(k, copy=True)

    def data(self, m: int):
        j, k = self.where[m]
        return self.sessions[j].datas[k]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True)
            self.pool = None


class _Renderer:
    """rgb_array frames of a member's MjData through ``mujoco.Renderer`` (an OpenGL context:
    a display, EGL or OSMesa, chosen by MUJOCO_GL)."""

    def __init__(self, model, width: int, height: int):
        import mujoco

        try:
            self.r = mujoco.Renderer(model, height, width)
        except Exception as exc:  # noqa: BLE001 - no GL context: one clear line
            raise RuntimeError(f"render_mode='rgb_array' needs an OpenGL context (a display, or MUJOCO_GL=egl / "
                               f"MUJOCO_GL=osmesa with that library installed): {type(exc).__name__}: {exc}") from None
        self.camera = "side" if any(model.camera(i).name == "side" for i in range(model.ncam)) else -1

    def frame(self, data) -> np.ndarray:
        self.r.update_scene(data, camera=self.camera)
        return self.r.render().copy()

    def close(self) -> None:
        self.r.close()


def _write_rrd(core: _Core, m: int, path, label: str):
    from ..review.recording import write_rrd

    return write_rrd(path, [(label, core.record(m))], model=core.sim.model, info=core.sim.info,
                     scenario_text=repr(asdict(core.cfg)))


def _renderer_of(env):
    """An env's frame renderer, made at its first frame (single or vector env: ``render_mode``,
    ``config``, ``_core``, ``_renderer``), or None when it does not render ``rgb_array``."""
    if env.render_mode != "rgb_array":
        return None
    if env._renderer is None:
        env._renderer = _Renderer(env._core.sim.model, env.config.render_width, env.config.render_height)
    return env._renderer

class TrackEnv(gym.Env):
    """One plant on the paper's task (module docstring; ``TrackConfig`` for the settings)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
    _config_cls, _core_cls = TrackConfig, _Core

    def __init__(self, render_mode: str | None = None, **kwargs):
        if render_mode not in (None, "rgb_array"):
            raise UserError(f"{self._config_cls.ENV}: render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = self._config_cls.of(kwargs)
        self.render_mode = render_mode
        self._core = self._core_cls(self.config, 1, True if self.config.record is None else bool(self.config.record))
        self.observation_space = self._core.observation_space
        self.action_space = self._core.action_space
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._core.period)}
        self._renderer = None

    @property
    def horizon(self) -> int:
        """Actions per episode (the path's duration + hold over the control period)."""
        return self._core.horizon

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        core = self._core
        core.restart([0], [core.load(self.np_random)])
        return core.observation()[0], self._info(core.tip_error())

    def step(self, action):
        core = self._core
        if core.status[0] != 0:
            raise UserError(f"{self._config_cls.ENV}: step after the episode ended (call reset)")
        a = core.advance(np.asarray(action).reshape(1, 3))
        reward, term, trunc, e = core.outcome(a)
        if term[0] or trunc[0]:
            core.stop([0], "episode ended")  # a diverged plant is stopped already (its error kept)
        return core.observation()[0], float(reward[0]), bool(term[0]), bool(trunc[0]), self._info(e)

    def _info(self, e):
        core = self._core
        out = {"tip_error": float(e[0]), "time": float(core.k[0] * core.period), "step": int(core.k[0])}
        for key, v in core.extra_info().items():
            out[key] = v[0].item()
        err = core.error(0)
        if err and err != "episode ended":
            out["error"] = err
        return out

    def render(self):
        r = _renderer_of(self)
        return None if r is None else r.frame(self._core.data(0))

    def episode_record(self):
        """The episode's run record so far (a copy; ``docs/record.md``)."""
        return self._core.record(0)

    def save_rrd(self, path, label: str | None = None):
        """The episode so far as a Rerun recording (``review.recording.write_rrd``)."""
        return _write_rrd(self._core, 0, path, label or f"{self.config.ENV} episode")

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._core.close()


class TrackVectorEnv(VectorEnv):
    """N plants on the batch engine, stepped together (a native ``VectorEnv``; autoreset
    ``NEXT_STEP``: the step after an env's episode ended resets it, its action ignored, reward 0).
    Env i's episodes equal those of a :class:`TrackEnv` reset with ``seed + i`` step for step."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}
    _config_cls, _core_cls = TrackConfig, _Core

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs):
        if render_mode not in (None, "rgb_array"):
            raise UserError(f"{self._config_cls.ENV}: render_mode must be None or 'rgb_array', got {render_mode!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise UserError(f"{self._config_cls.ENV}: num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = self._config_cls.of(kwargs)
        self.render_mode = render_mode
        self.num_envs = num_envs
        self._core = self._core_cls(self.config, num_envs, bool(self.config.record))
        self.single_observation_space = self._core.observation_space
        self.single_action_space = self._core.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._core.period)}
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._renderer = None

    def reset(self, *, seed=None, options=None):
        per_env = isinstance(seed, (list, tuple))  # one seed per env (gymnasium's VectorEnv.reset takes an int only)
        super().reset(seed=None if per_env else seed)
        n = self.num_envs
        if seed is not None:
            seeds = list(seed) if per_env else [int(seed) + i for i in range(n)]
            if len(seeds) != n:
                raise UserError(f"{self._config_cls.ENV}: reset(seed=...) needs {n} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        core = self._core
        core.restart(list(range(n)), [core.load(g) for g in self._rngs])
        self._autoreset[:] = False
        return core.observation(), self._info(core.tip_error())

    def step(self, actions):
        core = self._core
        again = np.flatnonzero(self._autoreset)
        a = core.advance(actions)  # the ended members are stopped: they do not move
        reward, term, trunc, e = core.outcome(a)
        if len(again):
            core.restart(list(again), [core.load(self._rngs[m]) for m in again])
            reward[again], term[again], trunc[again] = 0.0, False, False
            e[again] = core.tip_error()[again]
        done = np.flatnonzero(term | trunc)
        if len(done):
            core.stop([m for m in done if core.status[m] == 0], "episode ended")
        self._autoreset[:] = False
        self._autoreset[done] = True
        return core.observation(), reward, term, trunc, self._info(e)

    def _info(self, e):
        core = self._core
        ones = np.ones(self.num_envs, dtype=bool)
        out = {"tip_error": e.copy(), "_tip_error": ones, "time": core.k * core.period, "_time": ones.copy(),
               "step": core.k.copy(), "_step": ones.copy()}
        for key, v in core.extra_info().items():
            out[key], out[f"_{key}"] = v, ones.copy()
        return out

    def render(self):
        r = _renderer_of(self)
        return None if r is None else tuple(r.frame(self._core.data(m)) for m in range(self.num_envs))

    def episode_record(self, i: int):
        """Env i's episode record so far (a copy; ``record=True``)."""
        return self._core.record(i)

    def save_rrd(self, path, i: int = 0, label: str | None = None):
        """Env i's episode so far as a Rerun recording (``record=True``)."""
        return _write_rrd(self._core, i, path, label or f"{self.config.ENV} env {i}")

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._core.close()


def register_envs() -> None:
    """Register ``excavator_mj/Track-v0`` (once)."""
    if TRACK_ID in gym.registry:
        return
    gym.register(TRACK_ID, entry_point="excavator_mj.rl.track:TrackEnv",
                 vector_entry_point="excavator_mj.rl.track:TrackVectorEnv")
