"""A fixed, seeded set of camera frames from the env for the vision equality test.

``frames()`` drives ``VisualPathFollow-v1`` (rgb) with a noisy P-controller on the true
errors (so the robot wanders over the whole view, loses the path sometimes and resets)
on the paper path and on random paths, clean and with image randomization, and returns
the frames with the settings that made them. ``python tests/vision_frames.py`` rewrites
``tests/data/vision_reference.npz``: the extractor's outputs on those frames, to be run
only with a vision pipeline known good (the reference is the one before an optimisation).
"""

from __future__ import annotations

import hashlib
import pathlib
import sys

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401 - registers the env
from vpf_gym.vision.features import extract

REFERENCE = pathlib.Path(__file__).parent / "data" / "vision_reference.npz"
NOISY = {"image_noise": 8.0, "blur": 1.5, "brightness": 0.3, "contrast": 0.3}
# Starts beyond the calibrated window and heavy noise: frames where the path is not seen.
WILD = {
    "image_noise": 40.0,
    "blur": 3.0,
    "brightness": 0.6,
    "contrast": 0.8,
    "floor_texture": 20.0,
    "start_offset": 0.2,
    "start_heading": 1.0,
}
# (path, randomization, seed, frames); 1,200 frames in all
CASES = (
    ("paper", None, 0, 300),
    ("random", None, 1, 300),
    ("paper", NOISY, 2, 250),
    ("random", NOISY, 3, 250),
    ("random", WILD, 4, 100),
)
# (lookahead, method, window): the option sets checked on every frame
OPTIONS = ((0, "lsq", "paper"), (2, "lsq", "paper"), (0, "three_point", "paper"), (0, "lsq", None))


def frames() -> tuple[list[np.ndarray], object]:
    """The frames (uint8 96x128x3) and the env's camera."""
    out: list[np.ndarray] = []
    camera = None
    for path, rnd, seed, n in CASES:
        env = gym.make("VisualPathFollow-v1", path=path, randomization=rnd)
        rng = np.random.default_rng(seed)
        obs, info = env.reset(seed=seed)
        camera = env.unwrapped.camera
        for _ in range(n):
            out.append(obs)
            z, th = info["Z"], info["theta_r"]
            a = -6.0 * np.nan_to_num(z) - 1.5 * np.nan_to_num(th) + rng.uniform(-1.0, 1.0)
            obs, _, term, trunc, info = env.step(np.array([np.clip(a, -1, 1)], np.float32))
            if term or trunc:
                out.append(obs)  # the frame that ended the episode (often path lost)
                obs, info = env.reset()
        env.close()
    return out[:1200], camera


def digest(images: list[np.ndarray]) -> str:
    h = hashlib.sha256()
    for im in images:
        h.update(im.tobytes())
    return h.hexdigest()


def outputs(images: list[np.ndarray], camera) -> dict[str, np.ndarray]:
    """Per option set: (n, 5) [Z, theta_r, c, confidence, la_c last] , visible, n points."""
    res: dict[str, np.ndarray] = {}
    for k, (la, method, window) in enumerate(OPTIONS):
        kw = {} if window == "paper" else {"window": None}
        vals, vis, npts = [], [], []
        for im in images:
            f = extract(im, camera, lookahead=la, method=method, **kw)
            last = float(f.lookahead_curvature[-1]) if la else 0.0
            vals.append((f.Z, f.theta_r, f.curvature, f.confidence, last))
            vis.append(f.visible)
            npts.append(len(f.points))
        res[f"values{k}"] = np.array(vals)
        res[f"visible{k}"] = np.array(vis)
        res[f"points{k}"] = np.array(npts)
    return res


if __name__ == "__main__":
    images, cam = frames()
    out = outputs(images, cam)
    np.savez_compressed(REFERENCE, digest=np.array(digest(images)), **out)
    vis = out["visible0"]
    print(f"{len(images)} frames, {vis.sum()} visible (default options) -> {REFERENCE}")
    sys.exit(0)
