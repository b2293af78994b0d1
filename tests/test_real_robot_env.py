"""RealRobotEnv against both simulated devices over a pty, with a synthetic camera."""

from __future__ import annotations

import math
import signal
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

import gymnasium as gym
import numpy as np
import pytest

from vpf_gym.envs.ground import Floor
from vpf_gym.paths import make_path
from vpf_gym.real.camera_source import CameraError, SyntheticSource
from vpf_gym.real.robot_env import RealRobotEnv, ResetError, SimReset
from vpf_gym.real.sim_robot import SimDrive
from vpf_gym.real.testing import SimBridgeFirmware, SimDevice, SimEV3Brick
from vpf_gym.vision.camera import Camera

CAMERA = Camera.from_config()
PATH = make_path("line")
FLOOR = Floor(PATH, 0.019, np.random.default_rng(0))


@contextmanager
def rig(
    backend: str = "bridge", offset: float = 0.02, **env_kwargs: object
) -> Iterator[tuple[RealRobotEnv, SimDevice, SyntheticSource]]:
    drive = SimDrive(t0=time.monotonic())
    cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with cls(drive=drive) as dev:
        src = SyntheticSource(drive, CAMERA, FLOOR, fps=30)
        kwargs = {
            "obs_type": "features",
            "dt": 0.1,
            "handle_sigint": False,
            "reset_routine": SimReset.on_path(drive, PATH, CAMERA, 0.05, offset),
        }
        kwargs.update(env_kwargs)
        try:
            env = RealRobotEnv(
                link=f"{backend}:{dev.url}",
                source=src,
                calibration=CAMERA,
                **kwargs,  # type: ignore[arg-type]
            )
        except BaseException:
            # the env owns the camera only once built: a grabber thread left running
            # is killed at interpreter exit inside OpenCV ("terminate called ...")
            src.close()
            raise
        try:
            yield env, dev, src
        finally:
            env.close()


@pytest.mark.parametrize("obs_type", ["rgb", "gray", "features", "dict"])
@pytest.mark.parametrize("action_type", ["omega", "unicycle", "wheels"])
def test_same_spaces_as_the_simulated_env(obs_type: str, action_type: str) -> None:
    sim = gym.make("VisualPathFollow-v1", obs_type=obs_type, action_type=action_type)
    with rig(obs_type=obs_type, action_type=action_type) as (env, _, _):
        assert env.observation_space == sim.observation_space
        assert env.action_space == sim.action_space
        obs, _ = env.reset()
        assert obs in env.observation_space
    sim.close()


@pytest.mark.parametrize("backend", ["bridge", "ev3"])
def test_check_env_passes(backend: str) -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with rig(backend, obs_type="rgb") as (env, _, _):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            # render/close re-creation checks need gym.make; the robot is one of a kind
            check_env(env, skip_render_check=True, skip_close_check=True)
            sb3_check_env(env, warn=True)


@pytest.mark.parametrize("backend", ["bridge", "ev3"])
def test_nmpc_rollout_converges_and_reports(backend: str) -> None:
    from vpf_gym.mpc_agents.agent import NominalNMPC

    with rig(backend, offset=0.03) as (env, dev, _):
        agent = NominalNMPC.from_env(env, compile=False)
        obs, info = env.reset()
        z0 = info["Z"]
        assert z0 == pytest.approx(0.03, abs=0.005)  # the vision measures the set offset
        for _ in range(30):
            action, _ = agent.predict(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            assert not (terminated or truncated), {
                k: info[k]
                for k in ("fault", "overruns", "max_period", "link_timeouts", "frame_timeouts")
            }
            assert np.isfinite(reward)
        assert abs(info["Z"]) < 0.6 * abs(z0)  # ~0.42 z0 after 3 s in both set-ups
        assert info["v"] == pytest.approx(env.task.speed, rel=0.15)
        # Timing depends on the machine's load: a reply later than reply_timeout is a
        # counted, recovered link timeout (a transient fault, by design), and a step may
        # overrun its deadline. What must hold under any load: no fault ended the run,
        # no corrupted frame, and every answered request came back within the timeout.
        assert info["fault"] == "" and info["crc_errors"] == 0
        assert 0.0 < info["rtt"] < env.link.reply_timeout and info["frame_age"] >= 0.0
        assert dev.wait_until(lambda: dev.drive.snapshot().ref1 != 0.0)
    assert dev.drive.snapshot().ref1 == 0.0  # close() sent STOP


def test_path_lost_terminates_and_stops() -> None:
    with rig(offset=0.06, lost_frames=2) as (env, dev, _):
        env.reset()
        for k in range(40):
            # turn left hard: the path (already on the right) leaves the view
            _, reward, terminated, truncated, info = env.step(np.array([1.0], np.float32))
            if terminated:
                break
        assert terminated and not truncated and k < 30
        assert info["lost_count"] == 2 and info["reward_terms"]["path_lost"] < 0
        # the I/O thread sends the STOP at once; the step does not wait for its reply
        assert dev.wait_until(lambda: dev.drive.snapshot().ref1 == 0.0, timeout=2.0)
        assert env.backend.io.stop()  # reset() / close() confirm it: acknowledged


def test_a_link_silent_from_the_start_is_a_fault_only_after_link_timeout() -> None:
    # no wheel state at all since the reset (a slow first reply on a loaded machine):
    # that is not yet a dead link; the episode is cut after link_timeout, not at step 1
    with rig(link_timeout=0.6) as (env, dev, _):
        dev.faults.mute_until = math.inf  # the device ignores the host from now on
        env.reset()
        start = time.monotonic()
        for k in range(40):
            _, _, terminated, truncated, info = env.step(np.array([0.0], np.float32))
            if terminated or truncated:
                break
        elapsed = time.monotonic() - start
        assert truncated and info["fault"] == "link", info["fault"]
        assert k >= 2 and elapsed >= 0.5, (k, elapsed)  # link_timeout, from the reset
        dev.faults.mute_until = -math.inf


def test_sigint_and_atexit_send_stop() -> None:
    # Python's own SIGINT handler for the env to chain to: a shell that starts the tests
    # in the background hands them SIGINT ignored (and the env honours that).
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _sigint_and_atexit_send_stop()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, inherited)


def _sigint_and_atexit_send_stop() -> None:
    # a long lease and reply timeout: the wheels turn until the STOP, and the STOP's
    # acknowledgement (the device applies it before replying) is waited for
    options = {"lease": 2.0, "reply_timeout": 1.0}
    with rig(handle_sigint=True, link_options=options) as (env, dev, _):
        env.reset()
        env.step(np.array([0.0], np.float32))
        # the I/O thread has sent the command (synchronised on the device, not on time)
        assert dev.wait_until(lambda: dev.drive.snapshot().ref1 != 0.0)
        acks = env.link.stats.stop_acks
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)  # the handler has run when this returns
        assert env.link.stats.stop_acks == acks + 1
        assert dev.drive.snapshot().ref1 == 0.0
        env.step(np.array([0.0], np.float32))
        # the I/O thread has sent the command (synchronised on the device, not on time)
        assert dev.wait_until(lambda: dev.drive.snapshot().ref1 != 0.0)
        env._guard._at_exit()  # what the interpreter runs at exit
        assert env.link.stats.stop_acks == acks + 2
        assert dev.drive.snapshot().ref1 == 0.0


_TERMINATING = [getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n)]


@pytest.mark.parametrize("signum", _TERMINATING, ids=lambda s: signal.Signals(s).name)
def test_sigterm_and_sighup_send_stop_then_chain(signum: int) -> None:
    # A known previous handler: a shell that starts the tests in the background may hand
    # them some signals ignored, and the env must chain to whatever was there.
    calls: list[int] = []

    def previous(sig: int, frame: object) -> None:
        calls.append(sig)

    inherited = signal.signal(signum, previous)
    try:
        options = {"lease": 2.0, "reply_timeout": 1.0}
        with rig("ev3", handle_sigint=True, link_options=options) as (env, dev, _):
            env.reset()
            env.step(np.array([0.0], np.float32))
            # the I/O thread has sent the command (synchronised on the device)
            assert dev.wait_until(lambda: dev.drive.snapshot().ref1 != 0.0)
            acks = env.link.stats.stop_acks
            signal.raise_signal(signum)  # the handlers have run when this returns
            assert env.link.stats.stop_acks == acks + 1  # acknowledged by the brick
            assert dev.drive.snapshot().ref1 == 0.0
            assert calls == [signum]  # then the previous handler ran
        assert signal.getsignal(signum) is previous  # close() restored it
    finally:
        signal.signal(signum, inherited)


@pytest.mark.parametrize("signum", _TERMINATING, ids=lambda s: signal.Signals(s).name)
def test_an_ignored_terminating_signal_stops_and_stays_ignored(signum: int) -> None:
    inherited = signal.signal(signum, signal.SIG_IGN)
    try:
        options = {"lease": 2.0, "reply_timeout": 1.0}
        with rig(handle_sigint=True, link_options=options) as (env, dev, _):
            env.reset()
            env.step(np.array([0.0], np.float32))
            acks = env.link.stats.stop_acks
            signal.raise_signal(signum)  # ignored: no exception, the process goes on
            assert env.link.stats.stop_acks == acks + 1
            assert dev.drive.snapshot().ref1 == 0.0
        assert signal.getsignal(signum) == signal.SIG_IGN
    finally:
        signal.signal(signum, inherited)


_CHILD = """
import signal, sys
import numpy as np
from vpf_gym.real.robot_env import RealRobotEnv

signum = int(sys.argv[1])
signal.signal(signum, signal.SIG_DFL)
env = RealRobotEnv(link="sim", source="sim", path="line", obs_type="features")
env.reset()
stop = env.link.stop

def traced():
    acked = stop()
    print("STOP", acked, flush=True)
    return acked

env.link.stop = traced
env.step(np.array([0.0], np.float32))
signal.raise_signal(signum)
print("still alive", flush=True)
"""


@pytest.mark.parametrize("signum", _TERMINATING, ids=lambda s: signal.Signals(s).name)
def test_a_default_terminating_signal_stops_then_terminates(signum: int) -> None:
    # SIG_DFL before the env: after the STOP the process dies by the signal, as it would
    # have without the env (in a child process: it must not take pytest down)
    import subprocess

    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(signum)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == -signum, proc.stderr
    assert proc.stdout.splitlines() == ["STOP True"], (proc.stdout, proc.stderr)


def test_close_is_idempotent_and_context_manager_stops() -> None:
    with rig() as (env, dev, src):
        with env:
            env.reset()
            env.step(np.array([0.0], np.float32))
        assert dev.drive.snapshot().ref1 == 0.0
        env.close()


def test_documented_errors() -> None:
    with rig() as (env, _, _):
        env.reset()
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match="lost_frames"):
        with rig(lost_frames=0):
            pass
    with pytest.raises(TypeError, match="source must be"):
        RealRobotEnv(link="sim", source=1.5, calibration=CAMERA)  # type: ignore[arg-type]


def test_reset_fails_when_the_path_is_not_in_view() -> None:
    drive = SimDrive(t0=time.monotonic())
    with SimBridgeFirmware(drive=drive) as dev:
        src = SyntheticSource(drive, CAMERA, FLOOR, fps=30)
        away = SimReset(drive, (1.0, 1.0, 0.0))  # 1 m beside the tape
        with RealRobotEnv(
            link=f"bridge:{dev.url}",
            source=src,
            calibration=CAMERA,
            reset_routine=away,
            reset_timeout=0.3,
            handle_sigint=False,
        ) as env:
            with pytest.raises(ResetError, match="not visible"):
                env.reset()


def test_sim_camera_dry_run_needs_no_hardware_nor_operator(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def no_operator(prompt: str = "") -> str:
        raise AssertionError("the dry run must not ask an operator")

    monkeypatch.setattr("builtins.input", no_operator)
    with caplog.at_level("WARNING", logger="vpf_gym.real.robot_env"):
        env = RealRobotEnv(
            link="sim",
            source="sim",
            path="line",
            start_offset=0.03,
            obs_type="features",
            dt=0.1,
            handle_sigint=False,
        )
    assert "no calibration" not in caplog.text  # the synthetic camera is the ideal one
    with env:
        assert isinstance(env.source, SyntheticSource) and env.sim_path is not None
        assert env.sim_path.length == pytest.approx(make_path("line").length)
        obs, info = env.reset()
        assert info["path_visible"] and info["Z"] == pytest.approx(0.03, abs=0.005)
        for _ in range(3):
            # turn right: the path (on the right) moves towards the image centre
            obs, _, terminated, truncated, info = env.step(np.array([-0.1], np.float32))
            assert not (terminated or truncated) and info["frame_fresh"]
        assert 0.0 < info["Z"] < 0.025
        # the observation is the vision estimate of the last frame, the info the dry
        # run's truth at the end of the step: they agree to the frame's age
        assert obs[0] == pytest.approx(info["Z"], abs=2e-3)
    assert env.link.drive.snapshot().ref1 == 0.0  # type: ignore[attr-defined]


def test_sim_camera_needs_the_sim_link() -> None:
    drive = SimDrive(t0=time.monotonic())
    with SimBridgeFirmware(drive=drive) as dev:
        with pytest.raises(ValueError, match=r'source="sim" renders the simulated robot'):
            RealRobotEnv(link=f"bridge:{dev.url}", source="sim", handle_sigint=False)


def test_serial_link_without_pyserial_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "serial", None)  # `import serial` now fails
    with pytest.raises(ModuleNotFoundError, match=r'pip install "vpf_gym\[real\]"'):
        RealRobotEnv(link="ev3:loop://", source="sim", handle_sigint=False)


def test_public_import_is_lazy_and_the_registered_id_matches_the_spec() -> None:
    import subprocess

    import vpf_gym
    from vpf_gym import real

    assert real.RealRobotEnv is RealRobotEnv and "RealRobotEnv" in dir(real)
    code = (
        "import sys, vpf_gym.real; "
        "assert 'serial' not in sys.modules and 'vpf_gym.real.robot_env' not in sys.modules; "
        "from vpf_gym.real import RealRobotEnv"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    registered = gym.spec(vpf_gym.REAL_ROBOT_ID)
    assert registered.max_episode_steps == vpf_gym.MAX_EPISODE_STEPS == 2000
    with rig() as (env, _, _):
        assert env.spec is not None
        for field in ("id", "entry_point", "nondeterministic"):
            assert getattr(env.spec, field) == getattr(registered, field), field
    with pytest.raises(AttributeError, match="RealRobotEnvv"):
        real.RealRobotEnvv  # noqa: B018


@contextmanager
def made(**kwargs: object) -> Iterator[gym.Env]:
    """``gym.make("vpf_gym/RealRobot-v0", link="sim", source="sim")``, closed after."""
    env = gym.make("vpf_gym/RealRobot-v0", link="sim", source="sim", **kwargs)
    try:
        yield env
    finally:
        env.close()


def test_gym_make_dry_run_resets_and_steps() -> None:
    sigint = signal.getsignal(signal.SIGINT)
    with made(dt=0.1) as env:
        assert isinstance(env, gym.wrappers.TimeLimit) and env.spec is not None
        assert env.spec.max_episode_steps == 2000 and env.spec.nondeterministic
        assert isinstance(env.unwrapped, RealRobotEnv)
        sim = gym.make("VisualPathFollow-v1")
        assert env.observation_space == sim.observation_space
        assert env.action_space == sim.action_space
        obs, info = env.reset(seed=0)
        assert obs in env.observation_space and info["path_visible"]
        assert info["Z"] == pytest.approx(0.0, abs=0.005)  # task.start_offset
        for _ in range(3):
            obs, reward, terminated, truncated, info = env.step(np.array([0.0], np.float32))
            assert obs in env.observation_space and np.isfinite(reward)
            assert not (terminated or truncated) and info["frame_fresh"]
    assert signal.getsignal(signal.SIGINT) is sigint  # close() gave SIGINT back


def test_gym_make_dry_run_passes_both_checkers_without_warnings() -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with made() as env:
            # with a spec from gym.make, the render and close checks re-create the env
            check_env(env.unwrapped)
            sb3_check_env(env.unwrapped, warn=True)


def test_webcam_mode_other_than_the_calibration_fails_at_construction(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cv2

    class Capture:  # the driver's nearest mode to 128x96 is 16:9
        def isOpened(self) -> bool:  # the cv2 API
            return True

        def set(self, prop: int, value: float) -> bool:
            return True

        def get(self, prop: int) -> float:
            return 1.0

        def grab(self) -> bool:
            time.sleep(0.005)  # the device's frame rate
            return True

        def retrieve(self) -> tuple[bool, np.ndarray]:
            return True, np.zeros((720, 1280, 3), np.uint8)

        def release(self) -> None:
            pass

    monkeypatch.setattr(cv2, "VideoCapture", lambda device: Capture())
    with SimBridgeFirmware() as dev:
        with pytest.raises(CameraError, match=r"1280x720.*128x96"):
            RealRobotEnv(
                link=f"bridge:{dev.url}", source=0, calibration=CAMERA, handle_sigint=False
            )
        assert dev.drive.snapshot().ref1 == 0.0
