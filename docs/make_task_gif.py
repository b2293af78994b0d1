"""Make ``docs/_static/task.gif``: FC following the ``paper`` path, as the env renders it.

Usage::

    python docs/make_task_gif.py [--speed 0.1] [--every 4] [--width 640] [--out FILE.gif]

One episode of FC (camera images through the vision module) on ``VisualPathFollow-v1``
with ``render_mode="rgb_array"``: the env's own top-down view with the camera image
inset, every ``--every``-th step (played at 1 / Ts fps, so ``--every 4`` is 4x faster
than simulated time), scaled to ``--width`` px and written as a GIF with an adaptive
palette of 32 colours (Pillow, which matplotlib installs), small enough to commit.
"""

from __future__ import annotations

import argparse
import os

import gymnasium as gym
import numpy as np
from PIL import Image

import vpf_gym  # noqa: F401  (registers the ids)
from vpf_gym.agents.registry import make_agent


def frames(speed: float, every: int) -> tuple[list[np.ndarray], float]:
    """Every ``every``-th render of one FC episode on the paper path, and Ts [s]."""
    env = gym.make("VisualPathFollow-v1", speed=speed, path="paper", render_mode="rgb_array")
    agent = make_agent("fc", env)
    obs, _ = env.reset(seed=0)
    shots, k, done = [env.render()], 0, False
    while not done:
        action, _ = agent.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
        k += 1
        if k % every == 0 or done:
            shots.append(env.render())
    dt = env.get_wrapper_attr("task_spec").dt
    env.close()
    return shots, dt


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=0.1, help="forward speed [m/s]")
    p.add_argument("--every", type=int, default=4, help="keep every n-th step")
    p.add_argument("--width", type=int, default=640, help="GIF width [px] (renders: 640)")
    p.add_argument(
        "--out",
        default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "_static", "task.gif"),
        help="GIF file to write",
    )
    args = p.parse_args()

    shots, dt = frames(args.speed, args.every)
    h, w = shots[0].shape[:2]
    size = (args.width, round(h * args.width / w))
    images = [
        Image.fromarray(f).resize(size, Image.Resampling.LANCZOS).quantize(colors=32) for f in shots
    ]
    duration = round(1000 * dt)  # [ms] per frame: one Ts per kept step
    images[0].save(
        args.out,
        save_all=True,
        append_images=images[1:],
        duration=duration,
        loop=0,
        optimize=True,
    )
    kib = os.path.getsize(args.out) / 1024
    print(f"wrote {args.out}: {len(images)} frames of {size[0]} x {size[1]} px, {kib:.0f} KiB")


if __name__ == "__main__":
    main()
