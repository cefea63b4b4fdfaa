"""The closed loop a robot program runs with ENS-LSR over Zenoh: observe, ask, act, repeat.

The environment stands in for the robot (its camera gives ``obs``, its arm executes a
pick-and-place); the ensemble runs elsewhere (``enslsr deploy up ...``) and answers on the
router at ``--connect``. The loop is the paper's: draw one of the selected plans at random,
execute its first action, observe again; stop when the plan has no action left (the scene
matches the goal) or when no plan comes back. ``enslsr execute`` runs the same loop with
records, retries and a minimum agreement (``enslsr.experiments.execute``).

    python examples/robot_loop.py --connect tcp/127.0.0.1:7447

(``examples/`` is part of a checkout and of the source distribution, not of the installed
package: run it with the Python that has ``enslsr`` installed.)
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np

import enslsr.tasks.env  # noqa: F401  (registers enslsr/BoxStacking-v0, enslsr/GrapeHarvesting-v0)
from enslsr.client.api import Client
from enslsr.defaults import RENDER_KEYS, preset
from enslsr.errors import ConfigError, EnslsrError


def main(
    connect: str,
    env_id: str = "enslsr/BoxStacking-v0",
    size: int = 64,
    seed: int = 0,
    render: dict | None = None,
) -> bool:
    """One episode; True when the true final state is the goal. ``size`` is the members'
    image size and ``render`` their dataset's render settings (a robot's camera needs
    neither; a simulation should look like what the members were trained on)."""
    env = gym.make(env_id, size=size, **(render or {}))
    obs, info = env.reset(seed=seed)
    goal, rng = info["goal_image"], np.random.default_rng(seed)
    with Client(connect) as client:
        # the members must plan this task at this image size, or every answer is noise
        members = client.status().members
        task = env.unwrapped.task.name
        if any(i.task != task for i in members):
            plans = sorted({i.task for i in members})
            raise ConfigError(f"the ensemble plans {', '.join(plans)}, not {task}", "env")
        if any(i.image_size != size for i in members):
            sizes = sorted({i.image_size for i in members})
            raise ConfigError(f"the members take {sizes} px images, not {size}", "size")
        for _ in range(20):  # a step limit, as every loop needs
            reply = client.plan(obs, goal, images=False)
            if not reply.plans:
                break  # no path from here
            plan = reply.plans[rng.integers(len(reply.plans))].plan
            if len(plan.actions) == 0:
                break  # the ensemble sees the goal
            action = env.unwrapped.task.discretize(plan.actions[0])  # grid cells
            obs, reward, terminated, truncated, info = env.step(np.array(action))
    env.close()
    return info["state"] == info["goal_state"]


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the ensemble's router")
    p.add_argument("--env", default="enslsr/BoxStacking-v0")
    p.add_argument("--size", type=int, default=64, help="the members' image size")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lighting", type=float, default=None, help="(default: the paper preset's)")
    p.add_argument("--contrast", type=float, default=None, help="(default: the paper preset's)")
    a = p.parse_args()
    task = "harvesting" if "Grape" in a.env else "stacking"
    render = {k: v for k, v in preset("paper", task).items() if k in RENDER_KEYS}  # enslsr data's
    render |= {k: getattr(a, k) for k in ("lighting", "contrast") if getattr(a, k) is not None}
    try:
        reached = main(a.connect, a.env, a.size, a.seed, render)
    except EnslsrError as e:  # no router or aggregator, another task: one line, exit 2
        print(f"robot_loop: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    print("goal reached" if reached else "goal not reached")
