"""Gymnasium environments on the batch engine (issue 19 item 4; docs/rl.md).

``import excavator_mj.rl`` registers ``excavator_mj/Track-v0`` (the paper's straight-line task
under the harmonic load) and ``excavator_mj/Dig-v0`` (the dig cycle through the soil, its soil
force stepped inside the batch engine's loop): one valve command (or a residual on our DOB's)
per control period, ``gymnasium.make`` for one plant and ``gymnasium.make_vec`` for a native
``VectorEnv`` of N plants on the batch engine (one process, the compiled step loop between
actions). Needs the optional extra ``[rl]`` (gymnasium).
"""

from __future__ import annotations

from .dig import DIG_ID, DigConfig, DigEnv, DigVectorEnv, register_dig
from .track import TRACK_ID, TrackConfig, TrackEnv, TrackVectorEnv, register_envs

register_envs()
register_dig()

__all__ = ["DIG_ID", "DigConfig", "DigEnv", "DigVectorEnv", "TRACK_ID", "TrackConfig", "TrackEnv", "TrackVectorEnv",
           "register_dig", "register_envs"]
