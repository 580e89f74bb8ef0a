"""The Gymnasium environments (issue 19 item 4; docs/rl.md) and the examples on them (item 5):
``excavator_mj/Track-v0`` through ``gymnasium.make`` passes ``check_env``; ``make_vec`` gives a
native VectorEnv on the batch engine that equals N single envs step for step (autoreset
included); an episode is deterministic under a seed; the residual mode with a zero action is our
p+ff+hinf-dob run bit for bit; an episode renders (where an OpenGL context exists) and writes a
Rerun log; bad settings are one-line errors naming the field."""

import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import excavator_mj.rl  # noqa: E402  (registers excavator_mj/Track-v0)
from excavator_mj.errors import UserError  # noqa: E402
from excavator_mj.rl import TRACK_ID, TrackVectorEnv  # noqa: E402
from excavator_mj.task.runner import run_task  # noqa: E402
from excavator_mj.task.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"trajectory.end": [7.2, -0.9], "trajectory.duration": 0.6, "trajectory.hold": 0.1}  # 0.32 m in 0.6 s
RANDOM = {"disturbance.amplitude": [0.0, 9000.0], "disturbance.frequency": [0.2, 1.5]}


def test_check_env_passes_on_the_registered_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(TRACK_ID, overrides=SHORT, randomize=RANDOM)
    # the render check needs an OpenGL context (test_an_episode_renders runs it where EGL exists)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs.shape == (12 + 3 * 5 + 1,)
    assert env.unwrapped.horizon == 35  # 0.7 s over 20 ms
    env.close()


def test_the_vector_env_equals_n_single_envs_step_for_step():
    n = 3
    venv = gym.make_vec(TRACK_ID, num_envs=n, vectorization_mode="vector_entry_point", overrides=SHORT,
                        randomize=RANDOM)
    assert isinstance(venv, TrackVectorEnv) and isinstance(venv, gym.vector.VectorEnv)
    assert venv.single_action_space.shape == (3,) and venv.observation_space.shape == (n, 28)
    singles = [gym.make(TRACK_ID, overrides=SHORT, randomize=RANDOM) for _ in range(n)]
    a0 = np.tile(np.array([0.4, -0.2, 0.1], dtype=np.float32), (n, 1))
    venv.reset(seed=[11, 12, 13])  # one seed per env, as gymnasium's vector envs take them: the same loads
    by_list = venv.step(a0)[0]
    venv.reset(seed=[13, 12, 11])
    assert not np.array_equal(venv.step(a0)[0], by_list)  # (the loads do show in one step's observation)
    venv.reset(seed=11)  # an int: env k gets seed 11 + k
    assert np.array_equal(venv.step(a0)[0], by_list)
    o, _ = venv.reset(seed=11)
    so = [s.reset(seed=11 + k)[0] for k, s in enumerate(singles)]
    assert np.array_equal(o, np.stack(so))
    rng = np.random.default_rng(5)
    done, ends, resets = [False] * n, 0, 0
    for step in range(45):  # past the horizon (35): terminations, truncations and autoresets
        a = (rng.uniform(-1, 1, (n, 3)) * np.array([0.3, 0.3, 0.3]) + [[0.4, -0.2, 0.1]]).astype(np.float32)
        o, r, te, tr, info = venv.step(a)
        for k, s in enumerate(singles):
            if done[k]:  # NEXT_STEP autoreset: this step resets env k, its action ignored
                sk, rk, tek, trk = s.reset()[0], 0.0, False, False
                resets += 1
            else:
                sk, rk, tek, trk, ik = s.step(a[k])
                assert info["tip_error"][k] == ik["tip_error"]
            done[k] = tek or trk
            ends += done[k]
            assert np.array_equal(o[k], sk) and r[k] == rk and te[k] == tek and tr[k] == trk, (step, k)
    assert ends >= n and resets >= 1
    venv.close()


def test_an_episode_is_deterministic_under_a_seed():
    env = gym.make(TRACK_ID, overrides=SHORT, randomize=RANDOM)
    a = np.array([0.2, -0.3, 0.1], dtype=np.float32)

    def run(seed):
        obs = [env.reset(seed=seed)[0]]
        for _ in range(10):
            obs.append(env.step(a)[0])
        return np.stack(obs)

    first = run(4)
    assert np.array_equal(first, run(4))
    assert not np.array_equal(first, run(5))  # another load drawn
    env.close()


def test_the_residual_mode_with_zero_action_is_our_dob_bit_for_bit():
    env = gym.make(TRACK_ID, overrides=SHORT, mode="residual")
    env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        _, r, te, tr, info = env.step(np.zeros(3, dtype=np.float32))
        total += r
        done = te or tr
    assert tr and not te and info["step"] == 35
    rec = env.unwrapped.episode_record()
    ours = run_task(load_scenario(None, SHORT), kind="p+ff+hinf-dob").record
    rows = rec.n_samples
    assert rows == 35 * 40
    for f in ("q", "qd", "p1", "p2", "command", "dhat", "tip", "f_ext"):
        assert np.array_equal(rec[f], ours[f][:rows]), f
    assert -total / 35 < 0.025  # the tuned DOB's mean tip error, m, on this fast piece (2.00 cm with tuned.toml as re-tuned on the paper line's train split)
    env.close()


def test_an_episode_writes_a_rerun_log(tmp_path):
    env = gym.make(TRACK_ID, overrides=SHORT)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.5, -0.5, 0.2], dtype=np.float32))
    path = env.unwrapped.save_rrd(tmp_path / "episode.rrd")
    assert Path(path).stat().st_size > 10_000
    assert env.unwrapped.episode_record().n_samples == 5 * 40
    env.close()


RENDER = """
import gymnasium as gym, excavator_mj.rl
env = gym.make("excavator_mj/Track-v0", render_mode="rgb_array", render_width=160, render_height=120,
               overrides={"trajectory.duration": 0.6, "trajectory.hold": 0.1, "trajectory.end": [7.2, -0.9]})
env.reset(seed=0)
try:
    f = env.render()
except RuntimeError as exc:
    print("NO-GL", exc)
else:
    from gymnasium.utils.env_checker import check_env
    check_env(env.unwrapped)
    print("FRAME", f.shape, f.dtype, int(f.std() > 5))
"""


def test_an_episode_renders_where_an_opengl_context_exists():
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out = subprocess.run([sys.executable, "-c", RENDER], capture_output=True, text=True, env=env, timeout=120)
    if "NO-GL" in out.stdout:  # a clear error, not a crash: no display, EGL or OSMesa here
        assert "needs an OpenGL context" in out.stdout
        pytest.skip(out.stdout.strip())
    if out.returncode != 0 and any(w in out.stderr for w in ("EGL", "OpenGL", "OSMesa", "MUJOCO_GL")):
        pytest.skip(f"no OpenGL backend for MUJOCO_GL={env['MUJOCO_GL']}: {out.stderr.strip().splitlines()[-1]}")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "FRAME (120, 160, 3) uint8 1" in out.stdout


@pytest.mark.parametrize("kwargs, field", [({"control_period": 0.0123}, "control_period"),
                                           ({"mode": "torque"}, "mode"),
                                           ({"speed": 1}, "speed"),
                                           ({"randomize": {"plant.payload_kg": [0, 500]}}, "randomize.plant.payload_kg"),
                                           ({"lookahead": [-1]}, "lookahead")])
def test_bad_settings_are_one_line_errors_naming_the_field(kwargs, field):
    with pytest.raises(UserError, match=field.replace(".", r"\.")):
        gym.make(TRACK_ID, overrides=SHORT, **kwargs)


def _example(name, *args):
    return runpy.run_path(str(ROOT / "examples" / name), run_name="example")["main"](list(args))


def test_the_random_and_scripted_agents_run(capsys):
    returns = _example("random_agent.py", "--episodes", "2", "--quick")
    assert len(returns) == 2 and all(r < 0 for r in returns)
    out = _example("scripted_agent.py", "--quick")
    # our DOB (the residual agent sends zero) tracks this fast piece within 5 cm, the P agent within 30
    assert out["residual"][1] < 0.05 and not out["residual"][2]
    assert out["residual"][1] < out["valves"][1] < 0.3 and not out["valves"][2]
    assert "max tip error" in capsys.readouterr().out
