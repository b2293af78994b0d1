"""A dry run of the robot env, recorded, then replayed frame for frame by another agent.

Usage::

    python examples/robot_dry_run.py --steps 15 --out dry.npz

``vpf_gym/RealRobot-v0`` with ``link="sim"`` drives the simulator's own pymunk robot in
real time (each step waits for Ts = 0.2 s, as on the EV3) and, by default with that
link, renders the robot's camera view of the simulator's floor: the whole robot stack
(link, image source, the same vision and action mapping as the simulator) without
hardware. :class:`vpf_gym.real.recording.Recorder` saves every camera frame with the state,
the action and the timings; the same env with ``source="dry.npz"`` replays the frames
one per step, so any agent can be re-evaluated offline on a robot's images. Here FC
drives and is recorded, then PID sees the recorded frames: its vision estimates equal
FC's, frame for frame, because both read the same images. On hardware, swap the link
and camera: ``link="ev3:/dev/rfcomm0", source=0, calibration="cam.yaml"``.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401  (registers the ids)
from vpf_gym.agents.registry import make_agent
from vpf_gym.real.recording import Recorder, Recording


def drive(env: gym.Env, agent_name: str, steps: int) -> list[float]:
    """``steps`` steps of a named agent from reset; the Z [m] the env reported."""
    agent = make_agent(agent_name, env)
    obs, info = env.reset()
    seen = [info["Z"]]
    for _ in range(steps):
        action, _ = agent.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        seen.append(info["Z"])
        if terminated or truncated:
            break
    return seen


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=15, help="steps of the dry run (Ts = 0.2 s each)")
    p.add_argument("--out", default="dry.npz", help="the recording to write and replay")
    args = p.parse_args(argv)

    with Recorder(gym.make("vpf_gym/RealRobot-v0", link="sim"), args.out) as env:
        live = drive(env, "fc", args.steps)
    recording = Recording(args.out)
    print(
        f"recorded {len(recording)} frames of {recording.images.shape[2]} x "
        f"{recording.images.shape[1]} px to {args.out}"
    )

    # the recording carries its camera model (its calibration), its odometry and timings
    replay = {"source": args.out}
    with gym.make("vpf_gym/RealRobot-v0", link="sim", **replay) as env:
        replayed = drive(env, "pid", len(recording) - 1)
    same = np.allclose(live[: len(replayed)], replayed, equal_nan=True)
    print(f"replayed {len(replayed)} frames to PID; vision estimates equal FC's: {same}")


if __name__ == "__main__":
    main()
