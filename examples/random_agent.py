"""A random agent on the Gymnasium environment ``excavator_mj/Track-v0`` (docs/rl.md).

Valve commands drawn uniformly in [-1, 1]^3 every 20 ms: the bucket tip wanders off the path and
the episode ends when its error passes ``max_tip_error`` (termination) or at the path's end
(truncation). Needs the ``[rl]`` extra (gymnasium).

Run: python examples/random_agent.py [--episodes 3] [--seed 0] [--quick]
"""

import argparse

import gymnasium as gym
import numpy as np

import excavator_mj.rl  # noqa: F401  (registers excavator_mj/Track-v0)

QUICK = {"trajectory.end": [7.2, -0.9], "trajectory.duration": 0.6, "trajectory.hold": 0.1}  # --quick: 0.32 m in 0.6 s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="a 0.32 m piece of the path in 0.6 s (the tests)")
    a = ap.parse_args(argv)
    over = QUICK if a.quick else {}
    env = gym.make("excavator_mj/Track-v0", overrides=over, randomize={"disturbance.amplitude": [0.0, 8000.0]})
    env.action_space.seed(a.seed)
    returns = []
    for ep in range(a.episodes):
        obs, info = env.reset(seed=a.seed + ep)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            total += reward
            done = terminated or truncated
        why = "terminated" if terminated else "truncated"
        print(f"episode {ep}: {info['step']} steps ({info['time']:.2f} s), return {total:.3f}, {why}, "
              f"tip error {info['tip_error'] * 100:.1f} cm")
        returns.append(total)
    env.close()
    print(f"mean return {np.mean(returns):.3f}")
    return returns


if __name__ == "__main__":
    main()
