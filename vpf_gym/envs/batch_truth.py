"""Ground truth at the horizon line for N robots at once (:class:`HorizonBatch`).

The batched twin of :func:`vpf_gym.envs.ground_truth.horizon_truth` (read it for the
definitions): P_r is the point where the path crosses the horizon line (the ground line seen by the
image's centre row, at H ahead of the robot's axle along x_R), inside the image; when
the path crosses it more than once, the crossing nearest the robot's longitudinal axis
(section 2). ``Z = -t`` of that crossing along y_R (Z > 0 on the right), ``theta_r`` the
robot heading minus the path heading there, ``c`` the curvature, ``s`` its arc length.
The path counts as visible when it crosses the horizon inside the image and, with a
view window (|Z|, |theta_r|) [m, rad], P_r lies in it. When nothing is in view both
report the path point nearest the horizon line's centre instead.

:class:`HorizonBatch` computes the same quantities for N robots on N paths with array
operations, searching the same candidate segments as :meth:`Path.line_crossings` (its
coarse pre-filter of 32-sample blocks), so it finds the same crossings; the values agree
to rounding (~1e-15 m), not bit for bit, since NumPy may sum the dot products in a
different order.
"""

from __future__ import annotations

import numpy as np

from vpf_gym.envs.ground_truth import horizon_truth
from vpf_gym.paths import Path
from vpf_gym.paths.geometry import BLOCK
from vpf_gym.vision.camera import Camera


class HorizonBatch:
    """Ground truth of ``num`` robots, each on its own path (paths may be shared objects).

    :meth:`set_path` puts a path in a slot (copied into padded per-slot tables only when
    the slot's path object changes); :meth:`compute` returns the truth of all slots for
    an (N, 3) array of poses. ``camera`` and ``window`` are as for
    :func:`~vpf_gym.envs.ground_truth.horizon_truth`.

    The path samples are stored by pre-filter block: block b holds samples
    32 b - 1 ... 32 b + 32 (the stretch ``Path.line_crossings`` searches for it), the
    ends padded with copies of the first and last sample (zero-length segments, which
    never cross), so one gather per near block brings all its segments.
    """

    def __init__(self, num: int, camera: Camera, window: tuple[float, float] | None) -> None:
        self.num, self.camera, self.window = num, camera, window
        self.paths: list[Path | None] = [None] * num
        y_min, y_max = camera.horizon_y_range
        self._y_range = (y_min, y_max)  # [m] the horizon line inside the image
        self._reach = max(abs(y_min), abs(y_max))  # [m]
        self._blocks = 0
        self._xy = np.zeros((num, 0, BLOCK + 2, 2))  # [m] samples by block
        self._centres = np.zeros((num, 0, 2))  # [m] block centres
        self._alloc(1)
        self._n = np.full(num, 2, dtype=np.int64)  # samples per slot
        self._length = np.ones(num)  # [m]
        self._spacing = np.ones(num)  # [m]
        self._block_reach2 = np.zeros(num)  # [m^2]
        self._block_radius = np.zeros(num)  # [m] bound on a sample's distance to its centre
        self._tables = np.zeros((3, num, 2))  # (s [m], psi [rad], kappa [1/m]) per slot

    def _alloc(self, blocks: int) -> None:
        """Grow the block tables to ``blocks`` blocks per slot, keeping their contents."""
        n, old = self.num, self._blocks
        xy = np.zeros((n, blocks, BLOCK + 2, 2))
        centres = np.full((n, blocks, 2), np.inf)  # never near: unused block slots
        if old:
            xy[:, :old], centres[:, :old] = self._xy, self._centres
        self._xy, self._centres, self._blocks = xy, centres, blocks

    def set_path(self, i: int, path: Path) -> None:
        """Use ``path`` in slot ``i`` (a no-op if it is already there)."""
        if self.paths[i] is path:
            return
        if not path._uniform:
            raise ValueError(
                "HorizonBatch needs paths sampled uniformly in arc length (every Path "
                "from from_curvature / from_waypoints / make_path is)"
            )
        n = len(path.s)
        blocks = -(-n // BLOCK)
        if blocks > self._blocks:
            self._alloc(blocks)
        index = np.clip(np.arange(blocks)[:, None] * BLOCK + np.arange(-1, BLOCK + 1), 0, n - 1)
        self._xy[i] = 0.0
        self._xy[i, :blocks] = path.xy[index]
        centres = path.xy[BLOCK // 2 :: BLOCK]
        self._centres[i] = np.inf
        self._centres[i, : len(centres)] = centres
        self.paths[i] = path
        if n > self._tables.shape[2]:
            grown = np.zeros((3, self.num, n))
            grown[:, :, : self._tables.shape[2]] = self._tables
            self._tables = grown
        self._tables[:, i] = 0.0
        self._tables[:, i, :n] = (path.s, path.psi, path.kappa)
        self._n[i], self._length[i], self._spacing[i] = n, path.length, path.spacing
        reach = self._reach + 0.5 * BLOCK * path.spacing
        self._block_reach2[i] = reach * reach
        self._block_radius[i] = (BLOCK // 2 + 1) * path.spacing * (1.0 + 1e-9) + 1e-12

    def compute(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        """Truth of every slot for ``poses`` (N, 3) [m, m, rad]: arrays ``Z`` [m],
        ``theta_r`` [rad], ``curvature`` [1/m], ``s`` [m], ``visible`` (bool), (N,)."""
        num = self.num
        x, y, theta = poses[:, 0], poses[:, 1], poses[:, 2]
        cos, sin = np.cos(theta), np.sin(theta)
        H = self.camera.H
        ox, oy = x + H * cos, y + H * sin  # [m] horizon centre
        dx, dy = -sin, cos  # y_R, the line's direction; its normal is (-dy, dx)
        # Coarse pre-filter: blocks whose centre is within reach (Path._near).
        cx = self._centres[..., 0] - ox[:, None]
        cy = self._centres[..., 1] - oy[:, None]
        env, block = np.nonzero(cx * cx + cy * cy <= self._block_reach2[:, None])
        # Of those, only blocks whose samples can lie on both sides of the line (as
        # Path._near with a normal: a centre farther than 17 spacings has none).
        fc = cx[env, block] * -dy[env] + cy[env, block] * dx[env]
        keep = np.abs(fc) <= self._block_radius[env]
        env, block = env[keep], block[keep]
        xy = self._xy[env, block]  # (M, 34, 2)
        ex, ey = ox[env][:, None], oy[env][:, None]
        f = (xy[..., 0] - ex) * -dy[env][:, None] + (xy[..., 1] - ey) * dx[env][:, None]
        pos = f > 0
        m, j = np.nonzero(pos[:, :-1] != pos[:, 1:])  # sign changes: crossings
        e = env[m]
        f0, f1 = f[m, j], f[m, j + 1]
        alpha = f0 / (f0 - f1)
        p0, p1 = xy[m, j], xy[m, j + 1]
        px = p0[:, 0] + alpha * (p1[:, 0] - p0[:, 0])
        py = p0[:, 1] + alpha * (p1[:, 1] - p0[:, 1])
        t = (px - ox[e]) * dx[e] + (py - oy[e]) * dy[e]
        y_min, y_max = self._y_range
        ok = (np.abs(t) <= self._reach) & (t >= y_min) & (t <= y_max)
        key = np.where(ok, np.abs(t), np.inf)
        # Per robot the first crossing (in order of s) of least |t|, as min() picks.
        order = np.lexsort((key, e))
        first = order[np.r_[True, e[order][1:] != e[order][:-1]]] if len(order) else order
        first = first[np.isfinite(key[first])]
        found = np.zeros(num, dtype=bool)
        found[e[first]] = True
        z = np.zeros(num)
        s = np.zeros(num)
        z[e[first]] = -t[first]
        k = block[m[first]] * BLOCK - 1 + j[first]  # the segment's first sample
        s_tab, robots = self._tables[0], e[first]
        s_k = s_tab[robots, k]
        s[robots] = s_k + alpha[first] * (s_tab[robots, k + 1] - s_k)
        heading = self._interp(1, s)
        theta_r = np.arctan2(np.sin(theta - heading), np.cos(theta - heading))
        curvature = self._interp(2, s)
        visible = found.copy()
        if self.window is not None:
            visible &= (np.abs(z) <= self.window[0]) & (np.abs(theta_r) <= self.window[1])
        out = {"Z": z, "theta_r": theta_r, "curvature": curvature, "s": s, "visible": visible}
        for i in np.nonzero(~found)[0]:  # nothing in view (rare: it ends the episode)
            path = self.paths[i]
            assert path is not None, "set_path() for every slot before compute()"
            truth = horizon_truth(path, tuple(poses[i]), self.camera, self.window)
            for name in out:
                out[name][i] = truth[name]
        return out

    def _interp(self, table: int, s: np.ndarray) -> np.ndarray:
        """``Path._interp`` on uniform samples, per slot: table 1 heading, 2 curvature."""
        x = np.clip(s, 0.0, self._length) / self._spacing
        i = np.minimum(x.astype(np.int64), self._n - 2)
        values, rows = self._tables[table], np.arange(self.num)
        lo = values[rows, i]
        return lo + (x - i) * (values[rows, i + 1] - lo)
