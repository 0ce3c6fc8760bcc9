"""A Gymnasium loop: drive ``roadpred/RuralNight-v0`` with a simple lane-keeping controller.

The environment (``roadpred.env``) gives per step the odometry, GPS and radar (and the NIR image with
``camera=True``); the action is ``(steering offset [rad], acceleration offset [m/s^2])`` added to the
built-in lane follower. The policy here leaves the steering to it and pulls the speed toward 20 m/s
from the odometry alone; replace ``policy`` by your agent. The reward is ``-|lane offset| * dt``.

    python examples/gym_loop.py --steps 50 [--scene D_snow] [--seed 3]
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np

import roadpred  # noqa: F401  (registers roadpred/RuralNight-v0)


def policy(obs: dict, target_mps: float = 20.0) -> np.ndarray:
    """``(steering offset [rad], acceleration offset [m/s^2])``: no steering offset, speed toward ``target_mps``."""
    odometry = obs["odometry"]  # (substeps, 6): t_s, four wheel speeds [m/s], yaw rate [rad/s]
    speed_mps = float(np.mean(odometry[:, 1:5])) if len(odometry) else target_mps
    return np.array([0.0, np.clip(0.3 * (target_mps - speed_mps), -3.0, 2.0)], np.float32)


def run(steps: int, scene: str = "A_regular", seed: int = 0, camera: bool = False) -> dict:
    """Run ``steps`` steps (resetting when an episode ends); returns a summary."""
    env = gym.make("roadpred/RuralNight-v0", scene=scene, camera=camera)
    obs, info = env.reset(seed=seed)
    total, episodes, radar = 0.0, 1, 0
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        radar += int(obs["radar_count"])
        if terminated or truncated:
            obs, info = env.reset()  # unseeded: the next world, drawn from the first seed
            episodes += 1
    env.close()
    return {"steps": steps, "episodes": episodes, "return": round(total, 3), "radar_detections": radar}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--scene", default="A_regular")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--camera", action="store_true", help="render the NIR image each step (slower)")
    args = p.parse_args(argv)
    summary = run(args.steps, args.scene, args.seed, args.camera)
    sys.stdout.write(f"{summary}\n")
    return summary


if __name__ == "__main__":
    main()
