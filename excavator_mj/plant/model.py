"""Build the MuJoCo model of the attachment with the parameters applied.

``plant.model`` picks the MJCF: ``excavator`` (models/scene.xml: the paper's attachment, base
welded) or ``machine`` (models/scene_machine.xml: the 20 t machine with the bucket four-bar and a
rocking base; its extra coordinates: ``excavator_mj.plant.linkage``).
``models/excavator.xml`` holds the geometry and paper Table 1's inertial numbers; the link
masses, inertias, centres of mass, the stroke limits, the cylinder friction, gravity, the time
step and the payload are written into the spec from ``Params`` so an override reaches the
physics. Link lengths and pins are the model's geometry: change them in the XML.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .. import JOINTS
from ..errors import UserError
from .linkage import CONTINUATION_STEP, Linkage, chain_map, close_loop
from .mjc import mujoco_library
from .params import Params, default_params
from ..paths import models_dir

PAYLOAD_BODY = "payload_mass"
#: the scene of each ``plant.model``
SCENES = {"excavator": "scene.xml", "machine": "scene_machine.xml", "machine_swing": "scene_machine_swing.xml"}
#: the swing joint of a model that has one (``machine_swing``), its motor's fixed tendon and actuator
SWING_JOINT, SWING_TENDON = "swing", "swing_motor"
#: the base joints of a model with a rocking base, and their [base] stiffness/damping fields
BASE_JOINTS = {"base_heave": ("heave_stiffness", "heave_damping"), "base_pitch": ("pitch_stiffness", "pitch_damping"),
               "base_roll": ("roll_stiffness", "roll_damping")}  # roll: the swing model only


def scene_path(model: str = "excavator") -> Path:
    return models_dir() / SCENES[model]


@dataclass(frozen=True)
class ModelInfo:
    """Indices and geometry the simulator needs, read once from the compiled model."""

    joint_qpos: tuple[int, int, int]
    joint_dof: tuple[int, int, int]
    tendon: tuple[int, int, int]
    actuator: tuple[int, int, int]
    tip_site: int
    bucket_body: int
    joint_range: np.ndarray  # (3, 2) rad
    home_q: np.ndarray  # (3,) rad
    joint_id: tuple[int, int, int] = (0, 1, 2)
    base_dof: tuple[int, ...] = ()  # the rocking base's dofs (none: welded to the world)
    base_id: tuple[int, ...] = ()  # their joints' ids (consecutive, as their dofs)
    base_slide_mask: int = 0  # bit k set: base joint k is a slide (heave), else a hinge (pitch)
    linkage: Linkage | None = None  # the bucket four-bar (none: the cylinder drives the bucket)
    swing_qpos: int = -1  # the swing joint's qpos, dof, tendon and actuator (-1: no swing)
    swing_dof: int = -1
    swing_tendon: int = -1
    swing_actuator: int = -1

    @property
    def swing(self) -> bool:
        """Whether the model has the swing joint and motor (``plant.model = "machine_swing"``)."""
        return self.swing_dof >= 0


def payload_inertia(mass: float) -> float:
    """Principal inertia [kg m^2] of the payload: a compact lump of soil, a 0.6 m cube about its
    own centre (each of the three axes)."""
    return mass * 0.6**2 / 6


def build_spec(params: Params, path: str | Path | None = None) -> mujoco.MjSpec:
    path = Path(path) if path is not None else scene_path(params.plant.model)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser message
        raise UserError(f"{path}: cannot load the model ({exc})") from None
    pl = params.plant
    spec.option.timestep = pl.timestep
    spec.option.gravity = [0.0, 0.0, -pl.gravity]
    for name in JOINTS:
        jp = params.joint(name)
        body = spec.body(name)
        body.mass = jp.mass
        body.inertia = [0.1 * jp.inertia, jp.inertia, jp.inertia]
        body.ipos = [jp.com_distance * math.cos(jp.com_angle), 0.0, jp.com_distance * math.sin(jp.com_angle)]
        ten = spec.tendon(f"{name}_cyl")
        ten.range = [jp.closed_length, jp.closed_length + jp.stroke]
        ten.damping = [pl.viscous_friction, 0.0, 0.0]  # linear term only
        ten.frictionloss = jp.seal_friction
    for jname, (k_field, c_field) in BASE_JOINTS.items():
        joint = spec.joint(jname)
        if joint is not None:
            joint.stiffness = [getattr(params.base, k_field), 0.0, 0.0]  # linear terms only
            joint.damping = [getattr(params.base, c_field), 0.0, 0.0]
    joint = spec.joint(SWING_JOINT)
    if joint is not None:  # the swing motor's and bearing's losses; the parking brake is the Simulator's
        joint.damping = [params.swing.viscous_damping, 0.0, 0.0]
        joint.frictionloss = params.swing.friction_torque
    if pl.payload_kg > 0:
        site = spec.site("payload")
        i0 = payload_inertia(pl.payload_kg)
        spec.body("bucket").add_body(name=PAYLOAD_BODY, pos=list(site.pos), mass=pl.payload_kg, inertia=[i0, i0, i0])
    return spec


def link_length(m: mujoco.MjModel, name: str) -> float:
    """A link line's length [m] in the compiled model: joint to next joint (bucket: pin to tip)."""
    child = {"boom": "arm", "arm": "bucket"}.get(name)
    if child is not None:
        return float(np.linalg.norm(m.body_pos[m.body(child).id]))
    return float(np.linalg.norm(m.site_pos[m.site("tip").id]))


def tendon_jacobian(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """Dense (ntendon, nv) tendon Jacobian dh/dq from MuJoCo's sparse ``ten_J``."""
    dense = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(dense, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    return dense


def pose(m: mujoco.MjModel, d: mujoco.MjData, info: "ModelInfo", q, qd=None, warm: bool = False) -> None:
    """Put ``d`` at rest (or at rates ``qd`` [rad/s]) at the driven angles ``q`` [rad]: the base at
    its reference, the linkage closed, qvel = N q̇; kinematics, constraint and forces current
    (``mj_forward``). ``warm``: ``d`` holds a closed pose (the last call's) and the linkage's
    Newton starts from it when the bucket moved less than a continuation step (the same branch,
    the same closure tolerance; for a sweep along a path: one solve a pose instead of a
    continuation from the reference pose)."""
    link = info.linkage
    keep = None
    if warm and link is not None and abs(float(q[2]) - float(d.qpos[link.bucket_qpos])) < CONTINUATION_STEP:
        keep = d.qpos[list(link.qpos)].copy()
    mujoco.mj_resetData(m, d)
    d.qpos[list(info.joint_qpos)] = q
    if keep is not None:
        d.qpos[list(link.qpos)] = keep
    close_loop(m, d, link, warm=keep is not None)
    if qd is not None:
        if info.linkage is None:
            d.qvel[list(info.joint_dof)] = qd
        else:
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            d.qvel[:] = chain_map(m, d, info.linkage, info.joint_dof) @ np.asarray(qd, dtype=float)
    mujoco.mj_forward(m, d)


def check_geometry(m: mujoco.MjModel, params: Params, info: "ModelInfo") -> None:
    """Every stroke must reach its joint's whole range; link lengths must match the model."""
    d = mujoco.MjData(m)
    for i, name in enumerate(JOINTS):
        jp = params.joint(name)
        L = link_length(m, name)
        if abs(L - jp.length) > 1e-6:
            raise UserError(
                f"{name}.length: {jp.length} m differs from the model's {L:.6f} m "
                "(link lengths are the model's geometry: edit models/excavator.xml)"
            )
        lo, hi = info.joint_range[i]
        lengths = []
        angles = np.linspace(lo, hi, 41)
        # the linkage closed along the sweep, each angle from the last (the same branch when the
        # grid's step is within a continuation step): one Newton solve an angle, not a continuation
        # from the reference pose each (0.1 s a machine model load before)
        warm = float(angles[1] - angles[0]) < CONTINUATION_STEP
        d.qpos[:] = m.qpos0
        for k, q in enumerate(angles):
            if name != "bucket" or info.linkage is None:
                d.qpos[:] = m.qpos0
            d.qpos[m.joint(name).qposadr[0]] = q
            if name == "bucket":
                close_loop(m, d, info.linkage, warm=warm and k > 0)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_tendon(m, d)
            lengths.append(d.ten_length[m.tendon(f"{name}_cyl").id])
        d.qpos[:] = m.qpos0
        hmin, hmax = min(lengths), max(lengths)
        tol = 1e-3  # m: pins are given to 1 um, the stroke to 1 mm
        if hmin < jp.closed_length - tol:
            raise UserError(
                f"{name}.closed_length: {jp.closed_length} m is longer than the cylinder at the end of the "
                f"joint range ({hmin:.4f} m); the joint could not reach its range"
            )
        if hmax > jp.closed_length + jp.stroke + tol:
            raise UserError(
                f"{name}.stroke: {jp.stroke} m cannot reach the joint range "
                f"(needs {hmax - jp.closed_length:.4f} m from the closed length {jp.closed_length} m)"
            )


def quiet_mujoco_warnings() -> None:
    """MuJoCo's warnings to a callback that drops them, unless the user installed one: not to
    MUJOCO_LOG.TXT in the working folder nor to stderr (the simulator reads ``MjData.warning``
    and reports an unstable run itself). Every model load installs it: the CLI and library use."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_drop_warning)


def _drop_warning(msg) -> None:
    return None


def mujoco_profiler_off() -> bool:
    """Turn off MuJoCo's built-in profiler (the ``mjData.timer`` statistics) unless the user
    installed a timer of their own; returns whether it is off.

    The Python bindings install a native ``mjcb_time`` when they load, so every ``mj_step``
    (and the batch engine's compiled loop) reads the clock twice per pipeline stage. On this 3-DOF model that is a
    quarter of the step (2.7 -> 2.05 us per ``mj_step``; docs/performance.md). The timers are
    diagnostics only: the physics and every record are the same bit for bit
    (tests/test_model.py). A timer installed with ``mujoco.set_mjcb_time`` is kept; without the
    library at hand (an unusual build) the profiler stays on."""
    if mujoco.get_mjcb_time() is not None:  # the user's own timer
        return False
    slot = _mjcb_time_slot()
    if slot is None:
        return False
    slot.value = None
    return True


@functools.lru_cache(maxsize=1)
def _mjcb_time_slot():
    """``mjcb_time`` (the C global of the MuJoCo library the bindings load) as a ctypes pointer,
    or None when the library cannot be found."""
    import ctypes

    lib = mujoco_library()
    if lib is None:
        return None
    try:
        return ctypes.c_void_p.in_dll(ctypes.CDLL(str(lib)), "mjcb_time")
    except (OSError, ValueError):
        return None


def load_model(params: Params | None = None, path: str | Path | None = None) -> tuple[mujoco.MjModel, ModelInfo]:
    """Compile the scene with ``params`` applied and return it with its indices (and MuJoCo's
    warnings quiet: :func:`quiet_mujoco_warnings`, its profiler off: :func:`mujoco_profiler_off`)."""
    quiet_mujoco_warnings()
    mujoco_profiler_off()
    params = params or default_params()
    spec = build_spec(params, path)
    try:
        m = spec.compile()
    except Exception as exc:
        raise UserError(f"model: cannot compile with these parameters ({exc})") from None
    key = m.key("home").id
    info = ModelInfo(
        joint_qpos=tuple(int(m.joint(n).qposadr[0]) for n in JOINTS),
        joint_dof=tuple(int(m.joint(n).dofadr[0]) for n in JOINTS),
        tendon=tuple(m.tendon(f"{n}_cyl").id for n in JOINTS),
        actuator=tuple(m.actuator(f"{n}_cyl").id for n in JOINTS),
        tip_site=m.site("tip").id,
        bucket_body=m.body("bucket").id,
        joint_range=np.array([m.jnt_range[m.joint(n).id] for n in JOINTS]),
        home_q=np.array(m.key_qpos[key][[int(m.joint(n).qposadr[0]) for n in JOINTS]]),
        joint_id=tuple(m.joint(n).id for n in JOINTS),
        base_dof=tuple(int(m.joint(n).dofadr[0]) for n in BASE_JOINTS if _has_joint(m, n)),
        base_id=tuple(int(m.joint(n).id) for n in BASE_JOINTS if _has_joint(m, n)),
        base_slide_mask=sum(1 << k for k, n in enumerate([n for n in BASE_JOINTS if _has_joint(m, n)])
                            if m.jnt_type[m.joint(n).id] == mujoco.mjtJoint.mjJNT_SLIDE),
        linkage=Linkage.find(m),
        **_swing_indices(m),
    )
    if info.base_id and (list(info.base_id) != list(range(info.base_id[0], info.base_id[0] + len(info.base_id)))
                         or list(info.base_dof) != list(range(info.base_dof[0], info.base_dof[0] + len(info.base_dof)))):
        raise ValueError(f"model: the base joints {list(BASE_JOINTS)} must be consecutive joints and dofs "
                         "(the tip velocity reads them as one block)")
    check_geometry(m, params, info)
    return m, info


def _swing_indices(m: mujoco.MjModel) -> dict:
    if not _has_joint(m, SWING_JOINT):
        return {}
    j = m.joint(SWING_JOINT)
    return dict(swing_qpos=int(j.qposadr[0]), swing_dof=int(j.dofadr[0]), swing_tendon=int(m.tendon(SWING_TENDON).id),
                swing_actuator=int(m.actuator(SWING_TENDON).id))


def _has_joint(m: mujoco.MjModel, name: str) -> bool:
    try:
        m.joint(name)
    except KeyError:
        return False
    return True
