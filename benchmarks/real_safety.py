"""What stops the robot, and how fast: the times of docs/real_robot.md's safety section.

Against the simulated devices (vpf_gym.real.testing: the bridge firmware's core and the
EV3 brick over a pty or a socket, driving the simulator's pymunk robot), repeated
``--repeats`` times, min / median / max:

* host crash: a child process drives the wheels over the link and is killed with
  SIGKILL; from its last command to the zero command (the device's lease) and to the
  wheels at rest (< 0.05 rad/s);
* e-stop: the bridge's e-stop pin pressed, and an ESTOP message, to the latch (the
  references zero) and to the wheels at rest;
* stalled agent: RealRobotEnv (dt = 0.1 s, lease 0.2 s) whose agent stops calling
  step() for 0.5 s; from its last command to the I/O thread's STOP and to rest, and
  whether the next steps run without a fault;
* reconnect: a bridge that resets on open (1 s and 2 s bootloader), cable pulled and
  put back; from the replug to the first valid state;
* fresh odometry: ``info["odometry_age"]`` of RealRobotEnv steps (the wheels are read at
  the end of the step), and the link's round-trip time.

Usage: python benchmarks/real_safety.py [--repeats 5] [--out benchmarks/results]
Writes real_safety.md there.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import statistics
import subprocess
import sys
import time

import numpy as np

from vpf_gym.envs.ground import Floor
from vpf_gym.paths import make_path
from vpf_gym.real.camera_source import SyntheticSource
from vpf_gym.real.links import BridgeLink
from vpf_gym.real.robot_env import RealRobotEnv, SimReset
from vpf_gym.real.sim_robot import SimDrive
from vpf_gym.real.testing import SimBridgeFirmware, SimDevice, SimEV3Brick
from vpf_gym.vision.camera import Camera

CHILD = """
import sys, time
from vpf_gym.real.links import open_link
link = open_link(sys.argv[1], lease=0.3)
print("ready", flush=True)
while True:
    link.send_wheel_refs(5.0, 5.0)
    time.sleep(0.1)
"""


def _stats(values: list[float]) -> str:
    ms = [1e3 * v for v in values if math.isfinite(v)]
    if not ms:
        return "-"
    return f"{min(ms):.0f} / {statistics.median(ms):.0f} / {max(ms):.0f}"


def host_crash(backend: str) -> tuple[float, float]:
    cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with cls(transport="socket") as dev:
        child = subprocess.Popen(
            [sys.executable, "-c", CHILD, f"{backend}:{dev.url}"],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert child.stdout is not None and child.stdout.readline().strip() == "ready"
            dev.wait_ticks(50)  # 0.5 s of driving
            os.kill(child.pid, signal.SIGKILL)
            child.wait(5)
            assert dev.wait_until(lambda: bool(dev.stop_events), timeout=3.0)
            assert dev.wait_until(lambda: not math.isnan(dev.stop_events[0].standstill), 3.0)
        finally:
            if child.poll() is None:
                child.kill()
        ev = dev.stop_events[0]
        return ev.stop_latency, ev.standstill_latency


def estop(by_pin: bool) -> tuple[float, float]:
    with SimBridgeFirmware() as dev, BridgeLink(dev.url, lease=0.3) as link:
        for _ in range(10):
            link.send_wheel_refs(5.0, 5.0)
            dev.wait_ticks(2)
        t0 = time.monotonic()
        if by_pin:
            dev.set_estop_pin(True)
        else:
            link.estop()
        assert dev.wait_until(lambda: dev.at_rest_since < math.inf, timeout=2.0)
        return dev.estop_at - t0, dev.at_rest_since - t0


def _env(dev: SimDevice, drive: SimDrive, backend: str) -> RealRobotEnv:
    path, camera = make_path("line"), Camera.from_config()
    floor = Floor(path, 0.019, np.random.default_rng(0))
    return RealRobotEnv(
        link=f"{backend}:{dev.url}",
        source=SyntheticSource(drive, camera, floor, fps=30),
        calibration=camera,
        obs_type="features",
        dt=0.1,
        handle_sigint=False,
        reset_routine=SimReset.on_path(drive, path, camera, 0.05, 0.0),
    )


def stalled_agent(backend: str) -> tuple[float, float, bool]:
    drive = SimDrive(t0=time.monotonic())
    cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with cls(drive=drive) as dev:
        env = _env(dev, drive, backend)
        try:
            env.reset()
            for _ in range(5):
                t_command = time.monotonic()
                env.step(np.zeros(1))
            time.sleep(0.5)  # the stall
            events = [e for e in dev.host_stop_events if e.commanded_stop > t_command]
            dev.wait_until(lambda: not math.isnan(events[0].standstill), timeout=1.0)
            events = [e for e in dev.host_stop_events if e.commanded_stop > t_command]
            resumed = all(not env.step(np.zeros(1))[4]["fault"] for _ in range(5))
        finally:
            env.close()
        return events[0].commanded_stop - t_command, events[0].standstill - t_command, resumed


def reconnect(boot_time: float) -> float:
    with SimBridgeFirmware(transport="socket", boot_time=boot_time) as dev:
        with BridgeLink(dev.url, lease=0.3, hello_timeout=3.0) as link:
            link.send_wheel_refs(0.0, 0.0)
            dev.unplug(replug=True)
            t0 = time.monotonic()
            while link.send_wheel_refs(0.0, 0.0) is None and time.monotonic() - t0 < 10.0:
                pass
            return time.monotonic() - t0


def odometry(backend: str, steps: int = 50) -> tuple[list[float], list[float]]:
    drive = SimDrive(t0=time.monotonic())
    cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with cls(drive=drive) as dev:
        env = _env(dev, drive, backend)
        try:
            env.reset()
            ages = [env.step(np.zeros(1))[4]["odometry_age"] for _ in range(steps)]
            rtts = [env.link.rtt.percentile(50), env.link.rtt.percentile(99)]
        finally:
            env.close()
        return ages, rtts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs per measurement")
    parser.add_argument("--out", default="benchmarks/results", help="folder for real_safety.md")
    args = parser.parse_args(argv)
    n = args.repeats
    rows = [
        "| failure | what stops the robot | to zero command [ms] | to standstill [ms] |",
        "|---|---|---|---|",
    ]
    for backend, guard in (
        ("bridge", "the firmware's lease (ttl 0.3 s)"),
        ("ev3", "the brick's run time (opOUTPUT_TIME_SPEED, 0.3 s)"),
    ):
        runs = [host_crash(backend) for _ in range(n)]
        rows.append(
            f"| host crash (SIGKILL), {backend} | {guard} | "
            f"{_stats([r[0] for r in runs])} | {_stats([r[1] for r in runs])} |"
        )
    for by_pin, what in ((True, "e-stop pin"), (False, "ESTOP message")):
        runs = [estop(by_pin) for _ in range(n)]
        rows.append(
            f"| {what}, bridge | the firmware's latched e-stop | "
            f"{_stats([r[0] for r in runs])} | {_stats([r[1] for r in runs])} |"
        )
    resumed = []
    for backend in ("bridge", "ev3"):
        runs = [stalled_agent(backend) for _ in range(n)]
        resumed += [r[2] for r in runs]
        rows.append(
            f"| agent stalls 0.5 s (dt 0.1 s, lease 0.2 s), {backend} | the link "
            f"I/O thread's STOP | {_stats([r[0] for r in runs])} | "
            f"{_stats([r[1] for r in runs])} |"
        )
    lines = [
        "# What stops the robot, and how fast",
        "",
        f"`python benchmarks/real_safety.py --repeats {n}`: min / median / max over "
        f"{n} runs each, simulated devices (vpf_gym.real.testing), times from the "
        "last command (crash, stall) or the press (e-stop).",
        "",
        *rows,
        "",
        f"After the stall the next 5 steps ran without a fault in "
        f"{sum(resumed)}/{len(resumed)} runs.",
        "",
    ]
    lines += ["| board that resets on open | replug -> first valid state [ms] |", "|---|---|"]
    for boot in (1.0, 2.0):
        lines.append(f"| {boot:.0f} s bootloader | {_stats([reconnect(boot) for _ in range(n)])} |")
    lines += [
        "",
        "| link | odometry age at step return [ms] (min / median / max) | rtt median / p99 [ms] |",
        "|---|---|---|",
    ]
    for backend in ("bridge", "ev3"):
        ages, rtts = odometry(backend)
        lines.append(
            f"| {backend} (pty) | {_stats(ages)} | {1e3 * rtts[0]:.1f} / {1e3 * rtts[1]:.1f} |"
        )
    text = "\n".join(lines) + "\n"
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "real_safety.md"), "w", encoding="utf-8") as f:
        f.write(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
