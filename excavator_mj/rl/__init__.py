"""Gymnasium environments on the batch engine (issue 19 item 4; docs/rl.md).

``import excavator_mj.rl`` registers ``excavator_mj/Track-v0``: the paper's straight-line task
under the harmonic load, one valve command (or a residual on our DOB's) per control period,
``gymnasium.make`` for one plant and ``gymnasium.make_vec`` for a native ``VectorEnv`` of N plants
on the batch engine (one process, the compiled step loop between actions). Needs the optional
extra ``[rl]`` (gymnasium). ``excavator_mj/Dig-v0`` is not registered: the batch engine does not
dig yet (a state-dependent soil load runs on the single-run Python loop only).
"""

from __future__ import annotations

from .track import TRACK_ID, TrackConfig, TrackEnv, TrackVectorEnv, register_envs

register_envs()

__all__ = ["TRACK_ID", "TrackConfig", "TrackEnv", "TrackVectorEnv", "register_envs"]
