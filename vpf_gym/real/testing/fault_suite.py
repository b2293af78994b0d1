"""Fault-injection suite: RealRobotEnv against the simulated devices, one fault at a time.

Each run builds a simulated device (EV3 brick or bridge firmware) on a pseudo-terminal
or a socket, a synthetic camera on the same simulated robot, and a
:class:`~vpf_gym.real.robot_env.RealRobotEnv` driven by the PID baseline along a
straight tape, injects one fault in the middle of the episode and checks that

* the env never blocks a step longer than its own timeouts allow (``step_bound``): the
  step's time less the time the operating system kept the stepping thread runnable
  but off the CPU (its run-queue wait, ``/proc/thread-self/schedstat``; 0 where that
  does not exist), which is the machine's load, not the env (both are reported),
* nothing but a documented error is raised (none is expected here),
* the fault shows up in ``info`` (counters or ``info["fault"]``),
* after the host stops commanding (silence, unplug, a hung agent) the simulated motors
  are commanded to zero within the lease and stand still within 0.5 s,
* after ``env.close()`` the wheels are at rest within 0.5 s (``rest_after_close``),
  whether the device acknowledged the STOP or the lease had to stop them.

The EV3 protocol has neither a delimiter nor a checksum: a corrupted length prefix
desynchronises the brick's parser (the stock firmware reassembles messages by that
length), which then swallows the host's next commands. The ``crc`` fault on the EV3
may therefore end the episode with ``fault="link"`` (the link timeout); the lease
stops the motors, which is what the check above verifies.

Faults: ``garbage`` (random bytes before replies), ``crc`` (corrupted reply bytes and
corrupted host bytes, on both backends), ``split`` (replies in 1-3 byte pieces), ``merge``
(replies held back and sent with the next), ``silence`` (the device ignores the host
for 1 s), ``unplug`` (the cable is pulled mid-episode), ``replug`` (socket only: pulled
and reconnected), ``camera`` (the camera stops delivering), ``host_silent`` (the agent
hangs for 1 s between steps).

Run ``python -m vpf_gym.real.testing.fault_suite`` for the table in ``docs/real_robot.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vpf_gym.real.camera_source import SyntheticSource
from vpf_gym.real.links import Link, SerialLink
from vpf_gym.real.robot_env import RealRobotEnv, RealRobotError, SimReset
from vpf_gym.real.sim_robot import SimDrive
from vpf_gym.real.testing.bridge_firmware import SimBridgeFirmware
from vpf_gym.real.testing.devices import Faults, SimDevice
from vpf_gym.real.testing.ev3_brick import SimEV3Brick
from vpf_gym.vision.camera import Camera

FAULTS = (
    "none",
    "garbage",
    "crc",
    "split",
    "merge",
    "silence",
    "unplug",
    "replug",
    "camera",
    "host_silent",
)
BACKENDS = ("bridge", "ev3")
INJECTED = {  # what each fault does, for the summary table
    "none": "—",
    "garbage": "1–8 random bytes before 50 % of the replies, for 12 steps",
    "crc": "one byte changed in 30 % of the replies and of the host's commands, for 12 steps",
    "split": "each reply written in 1–3 byte pieces, 1 ms apart",
    "merge": "a stale duplicate reply merged in front of each reply",
    "silence": "the device ignores the host for 1 s",
    "unplug": "the cable is pulled mid-episode (pty closed)",
    "replug": "the socket is dropped and the host reconnects",
    "camera": "the camera stops delivering",
    "host_silent": "the agent hangs 1 s between two steps",
}
STANDSTILL_LIMIT = 0.5  # [s] motors must be at rest this long after the host went silent


@dataclass
class FaultResult:
    """What one run measured."""

    fault: str
    backend: str
    transport: str
    steps: int = 0
    injected: int = 0  # fault events injected (bytes/replies/frames/unplugs)
    injected_kinds: dict[str, int] = field(default_factory=dict)  # device events by kind
    max_step_time: float = 0.0  # [s] wall time of the longest step
    max_env_time: float = 0.0  # [s] the longest step less its run-queue wait (the check)
    max_os_wait: float = 0.0  # [s] the longest run-queue wait of the thread in one step
    max_overrun: float = 0.0  # [s] largest info["overrun"]
    detected: int = 0  # corrupted replies the host noticed (counters in info / stats)
    step_bound: float = 0.0  # [s] the longest a step may take with these settings
    reported: bool = False  # the fault was visible in info
    error: str = ""  # an exception, if any was raised (documented or not)
    stop_latency: float = math.nan  # [s] host silent -> zero command
    standstill_latency: float = math.nan  # [s] host silent -> wheels at rest
    rest_after_close: float = math.nan  # [s] env.close() returned -> wheels at rest
    truncated_by: str = ""
    fault_at: float = -math.inf  # [s] monotonic time the fault was injected
    info_tail: dict[str, float] = field(default_factory=dict)

    @property
    def survived(self) -> bool:
        ok = not self.error and self.max_env_time <= self.step_bound and self.reported
        if not math.isnan(self.standstill_latency):
            ok = ok and self.standstill_latency <= STANDSTILL_LIMIT
        return ok and self.rest_after_close <= STANDSTILL_LIMIT


def run_queue_wait() -> float:
    """[s] how long the calling thread has been runnable but not running, in total
    (Linux: ``/proc/thread-self/schedstat``); 0.0 where the system does not say."""
    try:
        with open("/proc/thread-self/schedstat", encoding="ascii") as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return 0.0


def _device(backend: str, drive: SimDrive, transport: str, faults: Faults, seed: int) -> SimDevice:
    if backend == "bridge":
        return SimBridgeFirmware(drive=drive, transport=transport, faults=faults, seed=seed)
    return SimEV3Brick(drive=drive, transport=transport, faults=faults, seed=seed)


def run_fault(
    fault: str,
    backend: str = "bridge",
    transport: str = "pty",
    steps: int = 24,
    dt: float = 0.1,
    seed: int = 0,
) -> FaultResult:
    """Run one episode with one fault injected at step ``steps // 3``."""
    if fault not in FAULTS:
        raise ValueError(f"unknown fault {fault!r}; allowed: {', '.join(FAULTS)}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    if fault == "replug" and transport != "socket":
        raise ValueError(
            "the 'replug' fault needs transport='socket' (a pty path cannot come back)"
        )
    from vpf_gym.agents.baselines import PIDController
    from vpf_gym.envs.ground import Floor
    from vpf_gym.paths import make_path

    path = make_path("line")
    camera = Camera.from_config()
    floor = Floor(path, 0.019, np.random.default_rng(seed))
    drive = SimDrive(t0=time.monotonic())
    faults = Faults()
    result = FaultResult(fault, backend, transport)
    device = _device(backend, drive, transport, faults, seed)
    source = SyntheticSource(drive, camera, floor, fps=30)
    env = None
    try:
        env = RealRobotEnv(
            link=f"{backend}:{device.url}",
            source=source,
            calibration=camera,
            obs_type="features",
            dt=dt,
            handle_sigint=False,
            reset_routine=SimReset.on_path(drive, path, camera, 0.05, 0.01),
        )
        link = env.link
        assert isinstance(link, SerialLink)  # f"{backend}:{device.url}"
        # a step's deadline, one reply (maybe a timeout) and a scheduling margin of a
        # loaded 2-core machine
        result.step_bound = dt + env.frame_timeout + 2 * link.reply_timeout + 0.1
        agent = PIDController.from_env(env)
        obs, info = env.reset(seed=seed)
        at = steps // 3
        for k in range(steps):
            if k == at:
                result.fault_at = time.monotonic()
                _inject(fault, device, source, faults, result)
            if k == at and fault == "host_silent":
                time.sleep(1.0)  # the agent hangs: nobody calls step()
            action, _ = agent.predict(obs)
            t0, w0 = time.monotonic(), run_queue_wait()
            obs, _, terminated, truncated, info = env.step(action)
            took, waited = time.monotonic() - t0, run_queue_wait() - w0
            result.max_step_time = max(result.max_step_time, took)
            result.max_env_time = max(result.max_env_time, took - waited)
            result.max_os_wait = max(result.max_os_wait, waited)
            result.max_overrun = max(result.max_overrun, info["overrun"])
            result.steps += 1
            if k == at + 12 and fault in ("garbage", "crc", "split", "merge"):
                faults.garbage_prob = faults.corrupt_prob = faults.corrupt_input_prob = 0.0
                faults.split = faults.merge = False
            if terminated or truncated:
                result.truncated_by = info["fault"] or "path lost"
                break
        result.info_tail = {
            k: float(info[k])
            for k in (
                "crc_errors",
                "link_timeouts",
                "io_errors",
                "reconnects",
                "frame_timeouts",
                "overrun",
                "frame_age",
                "rtt",
            )
        }
        result.reported = _reported(fault, info, result, link)
    except RealRobotError as exc:  # documented, but none is expected in these runs
        result.error = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # an undocumented error: the run fails
        result.error = f"{type(exc).__name__}: {exc}"
    finally:
        if env is not None:
            env.close()  # returns once the device acknowledged STOP (or gave up: stats)
            closed = time.monotonic()
            # the device's tick time at which the wheels came to rest (0: already were)
            if device.wait_until(lambda: device.at_rest_since < math.inf, timeout=2.0):
                result.rest_after_close = max(0.0, device.at_rest_since - closed)
        else:
            source.close()
        device.close()
    result.injected_kinds = dict(device.injected)
    result.injected = sum(device.injected.values()) + (
        1 if fault in ("camera", "host_silent", "silence") else 0
    )
    # the first stop after the fault: the device's lease, or the host's I/O thread (which
    # stops the motors itself when the agent gives no new command within the lease)
    # (only stops after the injection: a loaded machine may starve the I/O thread past
    # a lease earlier in the episode, and that stop's standstill is never recorded when
    # the next command comes first)
    events = sorted(device.stop_events + device.host_stop_events, key=lambda e: e.commanded_stop)
    events = [e for e in events if e.commanded_stop >= result.fault_at]
    if fault in ("silence", "unplug", "host_silent") and events:
        ev = events[0]
        # host_silent: from the agent's stall (its last command), not the I/O thread's
        # last refresh of that command
        since = result.fault_at if fault == "host_silent" else ev.silent_since
        result.stop_latency = ev.commanded_stop - since
        result.standstill_latency = ev.standstill - since
    return result


def _inject(
    fault: str, device: SimDevice, source: SyntheticSource, faults: Faults, result: FaultResult
) -> None:
    if fault == "garbage":
        faults.garbage_prob = 0.5
    elif fault == "crc":
        faults.corrupt_prob = 0.3
        # device-bound too, on both backends: the bridge firmware drops a frame with a
        # bad CRC; the EV3 protocol has none, so the brick executes what it can parse
        # (a wrong speed or run time for one lease, see the docs) and answers the rest
        # with DIRECT_REPLY_ERROR or, with a corrupted counter, a reply the host drops
        faults.corrupt_input_prob = 0.3
    elif fault == "split":
        faults.split = True
    elif fault == "merge":
        faults.merge = True
    elif fault == "silence":
        faults.mute_until = time.monotonic() + 1.0
    elif fault == "unplug":
        device.unplug()
    elif fault == "replug":
        device.unplug(replug=True)
    elif fault == "camera":
        source.stall()


def _reported(fault: str, info: dict[str, Any], result: FaultResult, link: Link) -> bool:
    stats = link.stats
    result.detected = (
        stats.timeouts
        + stats.framing_errors
        + stats.crc_errors
        + stats.stale_replies
        + stats.device_crc_errors
    )
    if fault == "none":
        return True
    if fault == "split":
        return True  # handled transparently: nothing to report, correctness is the check
    if fault == "merge":
        return stats.stale_replies > 0  # the stale duplicate was recognised and dropped
    if fault in ("garbage", "crc"):
        return result.detected > 0
    if fault == "silence":
        return stats.timeouts > 0
    if fault == "unplug":
        return result.truncated_by == "link" and info["io_errors"] > 0
    if fault == "replug":
        return info["io_errors"] > 0 and info["reconnects"] > 0
    if fault == "camera":
        return result.truncated_by == "camera" and info["frame_timeouts"] > 0
    if fault == "host_silent":
        return result.max_overrun > 0.5  # the late step reports how late it was
    return False


def table(results: list[FaultResult]) -> str:
    """Markdown table of results."""
    lines = [
        "| fault | backend | transport | steps | injected | detected | max step [s] | "
        "OS wait [s] | env step [s] | bound [s] | reported | stop [s] | standstill [s] | "
        "rest after close [s] | ended by | survived |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:

        def f(x: float) -> str:
            return "" if math.isnan(x) else f"{x:.3f}"

        lines.append(
            f"| {r.fault} | {r.backend} | {r.transport} | {r.steps} | {r.injected} | "
            f"{r.detected} | "
            f"{r.max_step_time:.3f} | {r.max_os_wait:.3f} | {r.max_env_time:.3f} | "
            f"{r.step_bound:.3f} | {r.reported} | "
            f"{f(r.stop_latency)} | {f(r.standstill_latency)} | {f(r.rest_after_close)} | "
            f"{r.truncated_by or '-'} | {'yes' if r.survived else 'NO ' + r.error} |"
        )
    return "\n".join(lines)


def summary(results: list[FaultResult]) -> str:
    """Markdown table per fault kind (what is injected, runs, fault events injected,
    detected, the longest step, its OS wait and the env's part, survived), then one line
    with the totals."""
    lines = [
        "| fault | what is injected | runs | events injected | detected by the host | "
        "max step [s] | max OS wait [s] | max env step [s] | runs survived |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for fault in dict.fromkeys(r.fault for r in results):
        rs = [r for r in results if r.fault == fault]
        lines.append(
            f"| {fault} | {INJECTED[fault]} | {len(rs)} | {sum(r.injected for r in rs)} | "
            f"{sum(r.detected for r in rs)} | {max(r.max_step_time for r in rs):.3f} | "
            f"{max(r.max_os_wait for r in rs):.3f} | {max(r.max_env_time for r in rs):.3f} | "
            f"{sum(r.survived for r in rs)}/{len(rs)} |"
        )
    raw = sum(r.max_step_time <= r.step_bound for r in results)
    lines += [
        "",
        f"{sum(r.survived for r in results)}/{len(results)} runs survived; "
        f"{raw}/{len(results)} had every step within its bound counting the OS's "
        f"run-queue wait too; longest step {max(r.max_step_time for r in results):.3f} s, "
        f"longest OS wait in a step {max(r.max_os_wait for r in results):.3f} s.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faults", nargs="*", default=list(FAULTS), help="faults to run")
    parser.add_argument("--backends", nargs="*", default=list(BACKENDS), help="bridge, ev3")
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="*",
        default=[0],
        help="seeds of the fault injection (one run per seed)",
    )
    args = parser.parse_args(argv)
    results = []
    load0 = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    for seed in args.seeds:
        for backend in args.backends:
            for fault in args.faults:
                transport = "socket" if fault == "replug" else "pty"
                results.append(run_fault(fault, backend, transport, seed=seed))
    print(table(results))
    print()
    print(summary(results))
    load1 = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    print(
        f"\nseeds {' '.join(map(str, args.seeds))}; load average (1 min) "
        f"{load0[0]:.1f} at the start, {load1[0]:.1f} at the end, on {os.cpu_count()} cores"
    )
    return 0 if all(r.survived for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
