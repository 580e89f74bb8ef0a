"""``excavator_mj/Dig-v0`` (docs/rl.md): the dig cycle as a Gymnasium env on the batch engine.
``check_env`` passes; the vector env equals N single envs step for step (autoreset and the
seeded soil draws included); the soil drawn per reset is seeded and never observed; the residual
mode with a zero action is our DOB's ``run_task`` of the scenario bit for bit; bad settings are
one-line errors naming the field. A 2 s piece of scenarios/dig.toml at 40 ms actions."""

from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import excavator_mj.rl  # noqa: E402,F401  (registers excavator_mj/Dig-v0)
from excavator_mj.errors import UserError  # noqa: E402
from excavator_mj.rl import DIG_ID, DigVectorEnv  # noqa: E402
from excavator_mj.task.runner import run_task  # noqa: E402
from excavator_mj.task.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"trajectory.durations": [0.2, 0.4, 0.8, 0.3, 0.3], "trajectory.hold": 0.0,
         "trajectory.waypoints": [[7.35, -1.85], [7.3, -1.95], [7.15, -2.15], [6.75, -2.15], [6.6, -2.05],
                                  [6.55, -1.9]],
         "trajectory.bucket_angles_deg": [-95.0, -100.0, -100.0, -100.0, -115.0, -115.0]}
SOILS = ["loam", "clay"]
KW = dict(overrides=SHORT, soils=SOILS, control_period=0.04)


def test_check_env_passes_and_the_observation_is_tracks_plus_the_dig_signals():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(DIG_ID, **KW)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    # Track-v0's 28 + the phase (6, one-hot) + the sensed tip x, z and its depth below the surveyed ground
    assert env.observation_space.contains(obs) and obs.shape == (28 + 6 + 3,)
    assert env.unwrapped.horizon == 50 and info["soil"] in SOILS and info["fill_volume"] == 0.0
    assert obs[28] == 1.0 and obs[29:34].sum() == 0.0  # approach
    assert obs[34] == pytest.approx(7.35, abs=1e-3) and obs[35] == pytest.approx(-1.85, abs=1e-3)
    assert obs[36] == pytest.approx(-0.10, abs=1e-3)  # 10 cm above the ground (z = -1.95)
    env.close()


def test_the_vector_env_equals_n_single_envs_step_for_step_with_seeded_soils():
    n = 3
    venv = gym.make_vec(DIG_ID, num_envs=n, vectorization_mode="vector_entry_point", **KW)
    assert isinstance(venv, DigVectorEnv) and venv.observation_space.shape == (n, 37)
    singles = [gym.make(DIG_ID, **KW) for _ in range(n)]
    o, info = venv.reset(seed=21)
    so = [s.reset(seed=21 + k) for k, s in enumerate(singles)]
    assert np.array_equal(o, np.stack([x[0] for x in so]))
    assert list(info["soil"]) == [x[1]["soil"] for x in so]
    rng = np.random.default_rng(2)
    done, ends, resets, soils = [False] * n, 0, 0, set(info["soil"])
    for step in range(56):  # past the horizon (50): truncations and autoresets
        a = (rng.uniform(-0.2, 0.2, (n, 3)) + [[0.1, 0.2, 0.0]]).astype(np.float32)
        o, r, te, tr, info = venv.step(a)
        for k, s in enumerate(singles):
            if done[k]:
                sk, ik = s.reset()
                rk, tek, trk = 0.0, False, False
                resets += 1
            else:
                sk, rk, tek, trk, ik = s.step(a[k])
            assert info["fill_volume"][k] == ik["fill_volume"] and info["soil"][k] == ik["soil"]
            done[k] = tek or trk
            ends += done[k]
            assert np.array_equal(o[k], sk) and r[k] == rk and te[k] == tek and tr[k] == trk, (step, k)
        soils |= set(info["soil"])
    assert ends >= n and resets >= 1 and soils == set(SOILS)
    venv.close()


def test_the_soil_draw_is_seeded_and_the_zero_residual_is_our_dob_bit_for_bit():
    env = gym.make(DIG_ID, **KW)
    draws = [env.reset(seed=s)[1]["soil"] for s in range(12)]
    assert draws == [env.reset(seed=s)[1]["soil"] for s in range(12)] and set(draws) == set(SOILS)
    env.close()
    env = gym.make(DIG_ID, overrides={**SHORT, "soil.preset": "clay"}, mode="residual")
    env.reset(seed=0)
    total, done, steps = 0.0, False, 0
    while not done:
        _, r, te, tr, info = env.step(np.zeros(3, dtype=np.float32))
        total, done, steps = total + r, te or tr, steps + 1
    assert tr and not te and steps == 100 and info["soil"] == "clay"
    rec = env.unwrapped.episode_record()
    one = run_task(load_scenario(ROOT / "scenarios" / "dig.toml", {**SHORT, "soil.preset": "clay"}),
                   kind="p+ff+hinf-dob", design="tuned.toml")
    rows = rec.n_samples
    assert rows == 100 * 40
    for f in ("q", "qd", "p1", "p2", "command", "dhat", "tip", "f_ext", "f_soil", "fill"):
        assert np.array_equal(rec[f], one.record[f][:rows]), f
    assert info["fill_volume"] > 0.05
    assert 0.0 < -total / steps < 0.05  # the reward is minus the tip error [m]
    env.close()


@pytest.mark.parametrize("kwargs, field", [({"soils": ["mud"]}, "soils"), ({"soils": "loam"}, "soils"),
                                           ({"scenario": str(ROOT / "scenarios" / "paper.toml")}, "trajectory.kind"),
                                           ({"control_period": 0.0123}, "control_period")])
def test_bad_settings_are_one_line_errors_naming_the_field(kwargs, field):
    with pytest.raises(UserError, match=field.replace(".", r"\.")) as exc:
        gym.make(DIG_ID, **{**KW, **kwargs})
    assert "\n" not in str(exc.value) and str(exc.value).startswith("Dig-v0: ")
