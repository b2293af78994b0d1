"""Write your own agent from the task spec alone, and run it like the shipped ones.

Usage::

    python examples/custom_agent.py --speed 0.1 --path s_curve

An agent of this project is a :class:`vpf_gym.agents.FrameAgent`: it gets the
camera's horizon distance H, the speed, the robot and Ts from the env's public
``task_spec`` (``from_env``), reads each observation into (Z, theta_r, c) with the
vision module, and writes one method, ``decide``, which returns omega [rad/s]; the
base class saturates it and maps it to the env's action type. The agent here is the
curve's feed-forward (the omega that keeps a robot on a circle of curvature c,
``v c``) plus feedback on the two errors with gains set from H and v, and it runs
unchanged on the simulator and on the robot (``vpf_gym/RealRobot-v0``).
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import vpf_gym  # noqa: F401  (registers the ids)
from vpf_gym.agents import FrameAgent, Observation
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.metrics import episode_metrics


class CurvatureFeedForward(FrameAgent):
    """omega = v c + (v / H) (k_theta theta_r - k_z Z / H) [rad/s].

    ``k_z`` and ``k_theta`` [-] are dimensionless: Z is scaled by the horizon distance
    H [m] and the rate by v / H [1/s], so the same gains work at every speed. With the
    project's signs (Z > 0 when the path is on the robot's right, theta_r = robot heading
    minus path heading), turning right (omega < 0) reduces Z and theta_r.
    """

    def __init__(self, *args: object, k_z: float = 1.5, k_theta: float = 1.0, **kwargs: object):
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.k_z, self.k_theta = k_z, k_theta

    def decide(self, o: Observation) -> float:
        v, H = self.speed, self.H
        return v * o.curvature - (v / H) * (self.k_z * o.Z / H + self.k_theta * o.theta_r)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=0.1, help="forward speed [m/s]")
    p.add_argument("--path", default="s_curve", help="a path name of VisualPathFollow-v1")
    p.add_argument("--seed", type=int, default=0, help="reset seed")
    args = p.parse_args(argv)

    env = gym.make("VisualPathFollow-v1", speed=args.speed, path=args.path)  # rgb images
    agent = CurvatureFeedForward.from_env(env)  # everything it knows comes from task_spec
    trace = run_episode(env, agent, seed=args.seed)
    m = episode_metrics(trace)
    env.close()
    print(f"H = {agent.H:.3f} m, v = {agent.speed} m/s, Ts = {agent.dt} s")
    print(
        f"completed: {bool(m['completed'])}, Z_IAE {m['Z_IAE']:.4f} m s, "
        f"omega_TV {m['omega_TV']:.3f} rad/s, {int(m['steps'])} steps"
    )


if __name__ == "__main__":
    main()
