"""Two scripted agents on ``excavator_mj/Track-v0`` (docs/rl.md), each one episode, and a Rerun log.

* ``valves``: a P controller written on the observation alone (the reference one control period
  ahead minus the sensed angle, gains 15/10/15 as the paper's), one valve command per 20 ms;
* ``residual``: the action is a correction on top of our p+ff+hinf-dob (``mode="residual"``);
  the agent sends zero, so it runs our DOB as it is (the baseline an RL agent starts from).

Run: python examples/scripted_agent.py [--quick] [--rrd episode.rrd]
"""

import argparse

import gymnasium as gym
import numpy as np

import excavator_mj.rl  # noqa: F401  (registers excavator_mj/Track-v0)

KP = np.array([15.0, 10.0, 15.0])

QUICK = {"trajectory.end": [7.2, -0.9], "trajectory.duration": 0.6, "trajectory.hold": 0.1}  # --quick: 0.32 m in 0.6 s


def episode(env, policy, seed=0):
    obs, info = env.reset(seed=seed)
    errors, total, done = [info["tip_error"]], 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        errors.append(info["tip_error"])
        total += reward
        done = terminated or truncated
    return total, max(errors), terminated


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 0.32 m piece of the path in 0.6 s (the tests)")
    ap.add_argument("--rrd", default=None, help="write the residual agent's episode as a Rerun recording")
    a = ap.parse_args(argv)
    over = QUICK if a.quick else {}
    out = {}
    # observation: q (0:3), qd (3:6), p1, p2 [MPa] (6:12), the reference at lookahead 0, 1, 2, 5, 10 periods (12:27)
    env = gym.make("excavator_mj/Track-v0", overrides=over)
    out["valves"] = episode(env, lambda o: np.clip(KP * (o[15:18] - o[0:3]), -1.0, 1.0))
    env.close()
    env = gym.make("excavator_mj/Track-v0", overrides=over, mode="residual")
    out["residual"] = episode(env, lambda o: np.zeros(3, dtype=np.float32))
    if a.rrd:
        env.unwrapped.save_rrd(a.rrd, label="p+ff+hinf-dob, zero residual")
        print(f"wrote {a.rrd}")
    env.close()
    for name, (ret, emax, term) in out.items():
        print(f"{name}: return {ret:.4f}, max tip error {emax * 100:.2f} cm{', terminated' if term else ''}")
    return out


if __name__ == "__main__":
    main()
