"""The native vector env and its batched parts against the scalar simulator."""

from __future__ import annotations

import numpy as np
import pytest
from vector_views import assert_same_frame, gap, policy, row_info

from vpf_gym.config import PAPER_VIEW_WINDOW, CameraConfig, RobotConfig
from vpf_gym.envs.batch_truth import HorizonBatch
from vpf_gym.envs.batch_world import RobotBatch
from vpf_gym.envs.ground_truth import horizon_truth
from vpf_gym.envs.task import pose_on_path
from vpf_gym.envs.world import DiffDriveRobot
from vpf_gym.paths import make_path
from vpf_gym.vision.camera import Camera


@pytest.mark.parametrize(
    "robot",
    [{}, {"speed_window": 3}, {"encoder_resolution": 0.0}, {"friction": 0.1, "pid_kd": 0.002}],
)
def test_batched_tick_equals_scalar_tick_bit_for_bit(robot):
    """One model, two speeds of code: robot i of a RobotBatch and a DiffDriveRobot with
    the same references follow the same trajectory exactly, slipping tyres included."""
    cfg = RobotConfig(**robot)
    num, rng = 5, np.random.default_rng(1)
    batch = RobotBatch(num, cfg)
    singles = [DiffDriveRobot(cfg) for _ in range(num)]
    for i, single in enumerate(singles):
        pose = rng.uniform(-1.0, 1.0, 3)
        batch.reset(i, *pose)
        single.reset(*pose)
    for block in range(20):  # 20 ticks on each set of references
        refs = rng.uniform(-16.0, 16.0, (2, num))  # beyond the limit: clipped
        batch.set_wheel_refs(refs)
        for i, single in enumerate(singles):
            single.set_wheel_refs(*refs[:, i])
        for ticks in [20] if block % 2 else [1, 0, 4, 15]:  # one call, or several
            batch.advance_ticks(ticks)
        for single in singles:
            single.advance_ticks(20)
    poses = batch.poses()
    for i, single in enumerate(singles):
        assert tuple(poses[i]) == single.pose
        assert tuple(batch.wheel_speeds[:, i]) == single.wheel_speeds
        assert tuple(batch.tacho_counts[:, i]) == single.tacho_counts
        assert tuple(batch.measured_angles[:, i]) == single.measured_angles
        assert tuple(batch._integral[:, i]) == single._integral
    assert np.abs(batch.wheel_speeds).max() > 1.0  # the robots did move


def test_batched_ground_truth_matches_horizon_truth():
    """HorizonBatch finds the same P_r as the scalar ground truth on mixed paths,
    self-crossing and out-of-view poses included."""
    camera = Camera.from_config(CameraConfig())
    rng = np.random.default_rng(0)
    paths = [make_path("random", rng, {}) for _ in range(4)]
    paths += [make_path(name, rng, {}) for name in ("figure_eight", "paper", "circle")]
    num = 32
    batch = HorizonBatch(num, camera, PAPER_VIEW_WINDOW)
    visible = 0
    for _ in range(8):
        poses = []
        for i in range(num):
            path = paths[rng.integers(len(paths))]
            batch.set_path(i, path)
            s = rng.uniform(0.0, path.length)
            poses.append(
                pose_on_path(path, s, camera.H, rng.uniform(-0.15, 0.15), rng.uniform(-1, 1))
            )
        poses_arr = np.array(poses)
        out = batch.compute(poses_arr)
        for i in range(num):
            truth = horizon_truth(batch.paths[i], poses[i], camera, PAPER_VIEW_WINDOW)
            assert out["visible"][i] == truth["visible"]
            for key in ("Z", "theta_r", "curvature", "s"):
                assert out[key][i] == pytest.approx(truth[key], abs=1e-9)
            visible += int(truth["visible"])
    assert 0 < visible < 8 * num  # both cases were exercised


def test_batched_truth_out_of_view_is_the_scalar_nearest_point_bit_for_bit():
    """Where the horizon line meets no path, HorizonBatch searches only the blocks that
    can hold the nearest path point, in bulk, and reports what horizon_truth reports
    (Path.project's point) bit for bit, path ends included (the recorded rollouts of
    tests/test_step_reference.py hash these values); rows left out are not searched."""
    camera = Camera.from_config(CameraConfig())
    rng = np.random.default_rng(5)
    paths = [make_path("random", rng, {}) for _ in range(3)]
    paths += [make_path(name, rng, {}) for name in ("figure_eight", "paper", "line")]
    num, lost = 24, 0
    batch = HorizonBatch(num, camera, PAPER_VIEW_WINDOW)
    for _ in range(10):
        poses = []
        for i in range(num):
            path = paths[rng.integers(len(paths))]
            batch.set_path(i, path)
            if i % 5 == 0:  # behind one end, looking away from the path
                end = path.xy[-1] if i % 2 else path.xy[0]
                poses.append((end[0] + rng.uniform(0.3, 0.6), end[1], rng.uniform(-0.5, 0.5)))
            else:
                lo, hi = path.bounds
                poses.append((*rng.uniform(lo - 0.5, hi + 0.5), rng.uniform(-np.pi, np.pi)))
        out = batch.compute(np.array(poses))
        for i in range(num):
            truth = horizon_truth(batch.paths[i], poses[i], camera, PAPER_VIEW_WINDOW)
            assert out["visible"][i] == truth["visible"]
            if not truth["visible"] and not batch.paths[i].line_crossings(
                np.array(poses[i][:2])
                + camera.H * np.array([np.cos(poses[i][2]), np.sin(poses[i][2])]),
                np.array([-np.sin(poses[i][2]), np.cos(poses[i][2])]),
                max(abs(v) for v in camera.horizon_y_range),
            ):
                lost += 1
                for key in ("Z", "theta_r", "curvature", "s"):
                    assert out[key][i] == truth[key], (key, i)
        rows = np.zeros(num, dtype=bool)
        part = batch.compute(np.array(poses), rows)
        assert not part["visible"][~out["visible"]].any()
    assert lost > 50


def test_batched_placement_equals_pose_on_path_and_robot_reset_bit_for_bit():
    """poses_on_paths places M robots on mixed paths exactly where pose_on_path puts
    each, and RobotBatch.reset_rows leaves them as per-robot resets do (same ticks)."""
    from vpf_gym.envs.task import poses_on_paths

    rng = np.random.default_rng(2)
    paths = [make_path("random", rng, {}) for _ in range(3)]
    paths += [make_path("paper", rng, {}), make_path([[0, 0], [1, 0.3], [2, -0.2]], rng)]
    m = 60
    chosen = [paths[j] for j in rng.integers(len(paths), size=m)]
    s = np.array([rng.uniform(-0.2, p.length + 0.2) for p in chosen])
    s[::9] = 0.0
    z, theta_r = rng.uniform(-0.1, 0.1, m), rng.uniform(-1.0, 1.0, m)
    poses = poses_on_paths(chosen, s, 0.25, z, theta_r)
    for k, path in enumerate(chosen):
        assert tuple(poses[k]) == pose_on_path(path, float(s[k]), 0.25, z[k], theta_r[k])
    num = 6
    batch, singles = RobotBatch(num), [DiffDriveRobot() for _ in range(num)]
    refs = rng.uniform(-10.0, 10.0, (2, num))
    for sign in (1.0, -1.0):  # a mid-run reset of every other robot, then ticks
        batch.set_wheel_refs(sign * refs)
        for i, single in enumerate(singles):
            single.set_wheel_refs(*(sign * refs[:, i]))
        batch.advance_ticks(30)
        for single in singles:
            single.advance_ticks(30)
        if sign > 0:
            rows = np.arange(0, num, 2)
            batch.reset_rows(rows, poses[rows])
            for k in rows:
                singles[k].reset(*poses[k])
    for i, single in enumerate(singles):
        assert tuple(batch.poses()[i]) == single.pose
        assert tuple(batch.tacho_counts[:, i]) == single.tacho_counts
        assert tuple(batch.wheel_speeds[:, i]) == single.wheel_speeds


EQUALITY_CASES = [
    *(
        (kwargs, tick)
        for kwargs in (
            {"obs_type": "state", "path": "random"},
            {"obs_type": "gray", "path": "random", "path_steps": 30},
            {"obs_type": "rgb", "path": "random"},
            {"obs_type": "state", "action_type": "unicycle"},
            {"obs_type": "rgb", "path": "random", "randomization": {"image_noise": 3.0}},
            {"obs_type": "features"},
            {"obs_type": "dict", "path": "random"},
            # a compute delay beyond Ts = 0.2 s: 1 dropped frame per step
            {"obs_type": "state", "path": "random", "compute_delay": 1.5 * 0.2},
        )
        for tick in ("batched", "scalar")
    ),
    # 2 dropped frames per step (an image case once: the ticks are tested above); the
    # time limit counts env steps, not the periods run
    ({"obs_type": "gray", "compute_delay": 2.3 * 0.2}, "batched"),
    ({"obs_type": "state", "compute_delay": 2.3 * 0.2, "max_episode_steps": 45}, "scalar"),
]


def _case_id(case):
    """e.g. ``gray-random-delay0.46-batched``: what the equality case varies."""
    kwargs, tick = case
    words = [str(v) for k, v in kwargs.items() if isinstance(v, str)]
    words += [f"{k.split('_')[-1]}{v:g}" for k, v in kwargs.items() if isinstance(v, (int, float))]
    words += [k for k, v in kwargs.items() if isinstance(v, dict)]
    return "-".join([*words, tick])


@pytest.mark.parametrize(("kwargs", "tick"), EQUALITY_CASES, ids=map(_case_id, EQUALITY_CASES))
def test_sub_env_i_equals_a_single_env_with_seed_plus_i(kwargs, tick, monkeypatch):
    """Sub-env i of the vector env and gym.make's single env reset with seed + i, given
    the same actions, see the same observations, rewards, episode ends and infos for
    200 steps, random paths and autoresets (next-step mode) included; with the batched
    tick (RobotBatch) and the per-robot scalar one (ScalarRobots, few sub-envs). With a
    compute delay > Ts frames are dropped (``skipped_frames`` equal too) and some
    episodes end among them (the sub-env stops there while the others run on)."""
    import gymnasium as gym

    import vpf_gym  # noqa: F401
    from vpf_gym.envs import sim_backend

    monkeypatch.setattr(sim_backend, "SCALAR_TICK_MAX", 0 if tick == "batched" else 3)

    num, seed = 3, 11
    delay = kwargs.get("compute_delay", 0.0)
    dropped = int(delay / 0.2)  # per step, unless the episode ends among them
    gains = (2.0, 0.5) if delay > 0.2 else (8.0, 2.0)
    vec = gym.make_vec("VisualPathFollow-v1", num_envs=num, **kwargs)
    singles = [gym.make("VisualPathFollow-v1", **kwargs) for _ in range(num)]
    obs, info = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        o, first = env.reset(seed=seed + i)
        assert gap(o, {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]) == 0
        assert_same_frame(first, row_info(info, i), ("reset", i))
    done = np.zeros(num, dtype=bool)
    resets, longest, length = 0, 0, np.zeros(num, dtype=int)
    ends = {"among dropped frames": 0, "there, others running on": 0, "truncated": 0}
    for k in range(200):
        action = policy(info, k, num, gains)
        if vec.unwrapped.action_type == "unicycle":
            action = np.hstack([np.full((num, 1), 0.3, np.float32), action])
        obs, reward, terminated, truncated, info = vec.step(action)
        if dropped:
            # (no "frames_dropped" when every sub-env was reset: none of them stepped)
            early = terminated & (info.get("frames_dropped", np.zeros(num)) < dropped)
            ran_on = ~done & ~terminated & ~truncated  # stepped to the step's end
            ends["there, others running on"] += int(early.any() and ran_on.any())
        for i, env in enumerate(singles):
            if done[i]:
                o, single_info = env.reset()
                r, term, trunc = 0.0, False, False
                resets += 1
                length[i] = 0
            else:
                o, r, term, trunc, single_info = env.step(action[i])
                length[i] += 1
                longest = max(longest, length[i])
                ends["among dropped frames"] += term and single_info["frames_dropped"] < dropped
                ends["truncated"] += trunc
            o_vec = {key: v[i] for key, v in obs.items()} if isinstance(obs, dict) else obs[i]
            if isinstance(o, dict) or o.dtype == np.uint8:
                assert gap(o, o_vec) <= 1, (k, i)  # within one grey level
            else:
                assert gap(o, o_vec) <= 1e-6, (k, i)
            assert reward[i] == pytest.approx(r, abs=1e-9)
            assert (terminated[i], truncated[i]) == (term, trunc), (k, i)
            assert_same_frame(single_info, row_info(info, i), (k, i))
            done[i] = term or trunc
    assert resets >= num and longest >= 45  # long episodes and autoresets were tested
    if dropped:
        assert ends["among dropped frames"] >= 2 and ends["there, others running on"] >= 1
    if "max_episode_steps" in kwargs:
        assert ends["truncated"] >= 1
    vec.close()


def test_make_vec_returns_the_native_env_with_gymnasium_conventions():
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    import vpf_gym
    from vpf_gym.envs.vector import VisualPathFollowVectorEnv

    vec = gym.make_vec("VisualPathFollow-v1", num_envs=4, obs_type="state")
    assert isinstance(vec, VisualPathFollowVectorEnv)
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert vec.max_episode_steps == vpf_gym.MAX_EPISODE_STEPS
    obs, info = vec.reset(seed=0)
    assert obs in vec.observation_space and obs.shape == (4, 5)
    assert info["_Z"].all() and info["Z"].shape == (4,)
    again, _ = vec.reset(seed=0)
    assert np.array_equal(obs, again)  # seeded reset is deterministic


def _assert_same_infos(native, sync, where):
    """The native env's infos have SyncVectorEnv's keys and ``_key`` masks (nested dicts
    with their own), and the same values where the masks are set."""
    assert set(native) == set(sync), (where, set(native) ^ set(sync))
    for key, value in sync.items():
        if key.startswith("_"):
            assert np.array_equal(native[key], value), (where, key)
        elif isinstance(value, dict):
            _assert_same_infos(native[key], value, (*where, key))
        else:
            for i in np.nonzero(sync["_" + key])[0]:
                if key == "skipped_frames":
                    assert len(native[key][i]) == len(value[i]), (where, key, i)
                    for a, b in zip(native[key][i], value[i], strict=True):
                        assert_same_frame(b, a, (*where, key, i))
                else:
                    assert gap(native[key][i], value[i]) <= 1e-9, (where, key, i)


@pytest.mark.parametrize("delay", [0.0, 0.3])
def test_autoreset_truncation_and_infos_match_gymnasiums_sync_vector_env(delay):
    """Same obs, rewards, terminated, truncated and infos (keys, masks, values) as
    SyncVectorEnv of the single env (Gymnasium's reference for next-step autoreset and
    for batching infos), with a short time limit, and with a compute delay that drops
    a frame per step (the time limit counts env steps, ``info["time"]`` periods)."""
    import gymnasium as gym

    import vpf_gym  # noqa: F401

    kwargs = {"obs_type": "state", "max_episode_steps": 25, "compute_delay": delay}
    native = gym.make_vec("VisualPathFollow-v1", num_envs=3, **kwargs)
    sync = gym.make_vec("VisualPathFollow-v1", num_envs=3, vectorization_mode="sync", **kwargs)
    a_obs, info = native.reset(seed=4)
    b_obs, b_info = sync.reset(seed=4)
    _assert_same_infos(info, b_info, ("reset",))
    truncations = 0
    gains = (2.0, 0.5) if delay > 0.2 else (8.0, 2.0)
    for k in range(80):
        action = policy(info, k, 3, gains)
        a_obs, a_r, a_te, a_tr, info = native.step(action)
        b_obs, b_r, b_te, b_tr, b_info = sync.step(action)
        assert gap(a_obs, b_obs) <= 1e-6
        np.testing.assert_allclose(a_r, b_r, atol=1e-9)
        assert np.array_equal(a_te, b_te) and np.array_equal(a_tr, b_tr)
        _assert_same_infos(info, b_info, (k,))
        truncations += int(a_tr.sum())
    assert truncations >= 3


def test_shared_floor_and_reset_mask():
    import gymnasium as gym

    import vpf_gym  # noqa: F401

    vec = gym.make_vec("VisualPathFollow-v1", num_envs=3, obs_type="gray")
    obs, _ = vec.reset(seed=0)
    tapes = {id(scene.tape) for scene in vec.unwrapped.scenes}
    assert len(tapes) == 1  # one tape for a fixed path
    floors = {id(scene.floor) for scene in vec.unwrapped.scenes}
    assert len(floors) == 1  # and one raster for its human view
    stepped, *_ = vec.step(np.zeros((3, 1), np.float32))
    again, _ = vec.reset(options={"reset_mask": np.array([True, False, False])})
    assert np.array_equal(again[1:], stepped[1:])  # the others keep their observation


def test_bad_arguments_and_actions_raise_errors_naming_them():
    from vpf_gym.envs.vector import VisualPathFollowVectorEnv

    for bad in (0, -2, 2.5, "4", True):
        with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
            VisualPathFollowVectorEnv(num_envs=bad, obs_type="state")
    with pytest.raises(TypeError, match="unknown VisualPathFollowEnv argument"):
        VisualPathFollowVectorEnv(num_envs=2, obs_typo="state")
    with pytest.raises(ValueError, match=r"TaskConfig.compute_delay must be in \[0.0, 10.0\] s"):
        VisualPathFollowVectorEnv(num_envs=2, obs_type="state", compute_delay=-0.1)
    vec = VisualPathFollowVectorEnv(num_envs=2, obs_type="state", compute_delay=0.4)
    assert vec.compute_delay == 0.4  # beyond Ts: frames are dropped, as in the single env
    vec.compute_delay = np.float32(0.5)
    assert vec.compute_delay == 0.5 and type(vec.compute_delay) is float
    for bad in (-0.1, float("nan"), float("inf"), 10.5):
        with pytest.raises(
            ValueError,
            match=r"VisualPathFollowVectorEnv.compute_delay must be in \[0.0, 10.0\] s, got",
        ):
            vec.compute_delay = bad
    with pytest.raises(TypeError, match="compute_delay must be a number"):
        vec.compute_delay = "0.1"
    assert vec.compute_delay == 0.5
    vec = VisualPathFollowVectorEnv(num_envs=2, obs_type="state")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\]"):
        vec.step(np.array([[0.0], [np.nan]], np.float32))
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 1), np.float32))


def test_path_steps_keeps_a_random_path_and_its_floor_for_that_many_env_steps():
    import gymnasium as gym

    import vpf_gym  # noqa: F401

    env = gym.make("VisualPathFollow-v1", obs_type="gray", path="random", path_steps=5)
    base = env.unwrapped
    env.reset(seed=3)
    first, tape = base.path, base.scene.tape
    for _ in range(3):
        env.step(np.zeros(1, np.float32))
    env.reset()
    assert base.path is first and base.scene.tape is tape, "kept: 3 of 5 steps spent"
    for _ in range(2):
        env.step(np.zeros(1, np.float32))
    env.reset()
    assert base.path is not first and base.scene.tape is not tape
    second = base.path
    env.reset(seed=3)  # a seeded reset draws anew: the same path as the first reset
    assert base.path is not second and np.array_equal(base.path.xy, first.xy)
    with pytest.raises(ValueError, match="path_steps must be an integer >= 0"):
        gym.make("VisualPathFollow-v1", path="random", path_steps=-1)

    vec = gym.make_vec(
        "VisualPathFollow-v1",
        num_envs=2,
        obs_type="state",
        path="random",
        path_steps=4,
        max_episode_steps=3,
    )
    vec.reset(seed=0)
    paths = [e.path for e in vec.unwrapped.scenes]
    for _ in range(4):  # 3 steps, truncation, then the autoreset step
        vec.step(np.zeros((2, 1), np.float32))
    assert [e.path for e in vec.unwrapped.scenes] == paths, "3 of 4 steps spent"
    for _ in range(4):
        vec.step(np.zeros((2, 1), np.float32))
    assert all(e.path is not p for e, p in zip(vec.unwrapped.scenes, paths, strict=True))


def test_single_env_checkers_pass_on_every_sub_env(monkeypatch):
    """Gymnasium 1.4 has no checker for vector envs (gymnasium.utils.env_checker and
    SB3's env_checker take a single env): each sub-env of a 3-env vector env, seen as a
    single env (tests/vector_views.py), passes both, with warnings as errors (every
    observation and action type on sub-env 1: tests/test_env.py)."""
    import warnings

    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from vector_views import SubEnvView

    from vpf_gym.envs import sim_backend

    monkeypatch.setattr(sim_backend, "SCALAR_TICK_MAX", 0)  # the batched tick
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for i in range(3):
            view = SubEnvView(3, i, obs_type="state", render_mode="rgb_array")
            check_env(view)
            sb3_check_env(view, warn=True)
            view.close()


def test_vector_env_pickles_mid_episode_with_the_batched_tick(monkeypatch):
    """The batched tick's C-side views are rebuilt after unpickling: a clone continues
    bit for bit (tests/test_env.py pickles the scalar tick's, N <= SCALAR_TICK_MAX)."""
    import pickle

    import gymnasium as gym

    import vpf_gym  # noqa: F401
    from vpf_gym.envs import sim_backend

    monkeypatch.setattr(sim_backend, "SCALAR_TICK_MAX", 0)
    vec = gym.make_vec("VisualPathFollow-v1", num_envs=3, path="s_curve", compute_delay=0.25)
    vec.reset(seed=3)
    vec.step(np.full((3, 1), 0.3, np.float32))
    clone = pickle.loads(pickle.dumps(vec))
    for k in range(4):
        action = np.linspace(-0.3, 0.3, 3, dtype=np.float32)[:, None] * (k - 1)
        a, b = vec.step(action), clone.step(action)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[4]["pose"], b[4]["pose"])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"obs_type": "rgb", "path": "random"},
        {"obs_type": "features", "path": "random", "render_mode": "rgb_array"},
        {"obs_type": "dict"},
        {"obs_type": "gray", "path": "random", "randomization": {"image_noise": 3.0}},
        {"obs_type": "gray", "path": "random", "task": {"compute_delay": 0.3}},
    ],
    ids=["rgb-random", "features-random-pictures", "dict", "gray-noise", "gray-dropped-frames"],
)
@pytest.mark.parametrize("worker", ["all", "none", "adaptive"])
def test_one_thread_equals_many_with_the_worker_drawing_from_the_move(kwargs, worker, monkeypatch):
    """num_threads = 2 and 3 give num_threads = 1's observations, rewards, ends and infos
    bit for bit, over random actions (an episode every few steps): with the worker
    drawing all, none or the adaptive share of the stepped rows from their move while
    the main thread closes the period and resets the others (vpf_gym.envs.overlap),
    also with frames dropped (episodes that end among them), and without the worker
    where images draw from the streams."""
    import gymnasium as gym

    import vpf_gym  # noqa: F401
    from vpf_gym.envs import overlap

    if worker != "adaptive":
        share = (lambda self, pending, total: pending) if worker == "all" else (lambda *a: 0)
        monkeypatch.setattr(overlap.StepOverlap, "worker_rows", share)
    runs = []
    for threads in (1, 2, 3):
        vec = gym.make_vec("VisualPathFollow-v1", num_envs=6, num_threads=threads, **kwargs)
        vec.action_space.seed(5)
        obs, info = vec.reset(seed=3)
        steps = [(obs, info)]
        for _ in range(40):
            steps.append(vec.step(vec.action_space.sample()))
        if "render_mode" in kwargs:
            steps.append(vec.render())
        runs.append(steps)
        vec.close()
    resets = sum(int((s[2] | s[3]).sum()) for s in runs[0][1:41])
    assert resets >= 20  # random actions: the overlapped resets ran many times
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            _assert_same(a, b)


def _assert_same(a, b) -> None:
    """``np.testing.assert_equal`` into object arrays (the lists of skipped frames'
    infos), which it cannot compare itself."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            _assert_same(a[key], b[key])
    elif isinstance(a, (list, tuple)) or (isinstance(a, np.ndarray) and a.dtype == object):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    else:
        np.testing.assert_equal(a, b)


def test_the_workers_share_ends_with_the_other_threads():
    from vpf_gym.envs.overlap import MIN_TIMED, MIN_WORK, StepOverlap

    share = StepOverlap(2)
    assert share.worker_rows(53, 64) == 53  # all stepped rows until a time per row is known
    share.record(0.00201, 53, 53 * 50e-6)  # 2.01 ms on the main thread, 50 us a row
    # W r = t + (64 - W) r on two threads: W = (40.2 + 64) / 2
    assert share.worker_rows(60, 64) == 52 and share.worker_rows(30, 64) == 30
    # the rest: on the main thread alone while the worker observes its share; on both
    # when the worker took none, or every stepped row (it may then end first)
    assert share.pending_threads(52, 60) == 1
    assert share.pending_threads(0, 60) == share.pending_threads(30, 30) == 2
    share.record(0.00201, MIN_TIMED - 1, 1.0)  # too few rows to time: the time per row kept
    assert share.row_time == pytest.approx(50e-6)
    four = StepOverlap(4)  # three threads after the main thread's time: (3 * 40.2 + 64) / 4
    four.record(0.00201, 53, 53 * 50e-6)
    assert four.worker_rows(60, 64) == 46 and four.pending_threads(46, 60) == 3
    for _ in range(40):  # a cheap rest of the step: not worth a hand-over
        share.record(0.0002, 0, 0.0)
    assert 0.0002 < MIN_WORK and share.worker_rows(53, 64) == 0


def test_a_step_that_fails_while_the_worker_draws_frees_the_worker(monkeypatch):
    import gymnasium as gym

    import vpf_gym  # noqa: F401
    from vpf_gym.envs import overlap
    from vpf_gym.vision import threads

    monkeypatch.setattr(overlap.StepOverlap, "worker_rows", lambda self, pending, total: pending)
    vec = gym.make_vec("VisualPathFollow-v1", num_envs=4, num_threads=2, obs_type="rgb")
    vec.reset(seed=0)
    started = []
    start_observing = vec._core.start_observing
    monkeypatch.setattr(
        vec._core,
        "start_observing",
        lambda *a: (start_observing(*a), started.append(True)),
    )

    def failing_measure(rows):
        raise RuntimeError("measurement failed")

    monkeypatch.setattr(vec.backend, "measure", failing_measure)
    with pytest.raises(RuntimeError, match="measurement failed"):
        vec.step(np.zeros(vec.action_space.shape, np.float32))
    assert started and vec._core._drawing is None  # the worker's drawing was collected
    assert not threads._start_group.lock.locked()  # and the worker is free again
    vec.close()


def test_a_step_whose_robots_did_not_move_leaves_the_share_as_it_was():
    from vpf_gym.envs.overlap import StepOverlap

    share = StepOverlap(2)
    share.record(0.00201, 40, 40 * 50e-6)
    share.record(float("nan"), 0, 0.0)  # every row ended among the dropped frames
    assert share.main_time == pytest.approx(0.00201) and share.worker_rows(64, 64) == 52
