"""MuJoCo's C functions called from compiled (numba) code: the library the Python bindings load,
resolved by name, so the compiled loops are cached like the other kernels.

``mj_step1`` / ``mj_step2`` (the batch engine's step loop, ``batch_loop.run_steps``),
``mj_kinematics``, ``mj_comPos`` and ``mj_jacSite`` (the linkage's loop closure,
``linkage.close_loop``, and the tipping margins, ``stability.tipping_margins``), each taking
the ``MjModel`` / ``MjData`` addresses (``model._address``, ``data._address``); :func:`f64`
turns an integer address into a float64 pointer inside compiled code.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
from llvmlite import binding as _llvm
from numba import types
from numba.extending import intrinsic


def mujoco_library() -> Path | None:
    """The MuJoCo shared library inside the installed ``mujoco`` package (the bindings' own),
    or None if it is not there (an unusual build)."""
    folder = Path(mujoco.__file__).parent
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(folder.glob(pattern))
        if found:
            return found[0]
    return None


LIBRARY = mujoco_library()
if LIBRARY is None:
    raise ImportError(f"the MuJoCo library is not in {Path(mujoco.__file__).parent}: the compiled kernels need it")
_llvm.load_library_permanently(str(LIBRARY))  # the compiled code links to it by name

mj_step1 = types.ExternalFunction("mj_step1", types.void(types.intp, types.intp))
mj_step2 = types.ExternalFunction("mj_step2", types.void(types.intp, types.intp))
mj_kinematics = types.ExternalFunction("mj_kinematics", types.void(types.intp, types.intp))
mj_comPos = types.ExternalFunction("mj_comPos", types.void(types.intp, types.intp))
#: (m, d, jacp, jacr, site): jacp / jacr the addresses of (3, nv) float64 arrays, 0 for none
mj_jacSite = types.ExternalFunction("mj_jacSite", types.void(types.intp, types.intp, types.intp, types.intp,
                                                             types.int32))


@intrinsic
def f64(typingctx, address):
    """The float64 array at ``address`` (an integer) as a pointer."""
    if not isinstance(address, types.Integer):
        return None
    ptr = types.CPointer(types.float64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(ptr))

    return ptr(address), codegen
