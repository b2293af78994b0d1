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

:class:`HorizonBatch` computes the same quantities for N robots on N paths, the
crossings in one compiled loop over the robots (:func:`_crossings`), searching the same
candidate segments as :meth:`Path.line_crossings` (its coarse pre-filter of 32-sample
blocks), so it finds the same crossings; the values agree
to rounding (~1e-15 m), not bit for bit, since NumPy may sum the dot products in a
different order. Where nothing is in view, the nearest path point is found the same way
in bulk: only the blocks that can hold it (a block's samples lie within 17 spacings of
its middle sample) are searched, and the same segment as :meth:`Path.project`'s wins.
:meth:`HorizonBatch.compute` takes the rows that need the truth (the others' values
are not computed where they see nothing).
"""

from __future__ import annotations

import math

import numpy as np

from vpf_gym.compiled import compiled_ieee
from vpf_gym.paths import Path
from vpf_gym.paths.geometry import BLOCK
from vpf_gym.vision.camera import Camera


@compiled_ieee
def _fill_slot(i, xy, s, psi, kappa, blocks, centres, tables) -> None:
    """Slot ``i`` of the block tables from a path's samples ``xy`` (n, 2), ``s``,
    ``psi``, ``kappa`` (n,): block b of ``blocks`` (slots, B, BLOCK + 2, 2) holds
    samples 32 b - 1 ... 32 b + 32 clipped to the path (zeros past its last block),
    ``centres`` (slots, B, 2) each block's middle sample (inf past the last: never
    near), ``tables`` (3, slots, >= n) the samples' (s, psi, kappa), zeros past n."""
    n = xy.shape[0]
    used = -(-n // BLOCK)
    for b in range(blocks.shape[1]):
        for r in range(BLOCK + 2):
            if b < used:
                j = min(max(b * BLOCK + r - 1, 0), n - 1)
                blocks[i, b, r, 0], blocks[i, b, r, 1] = xy[j, 0], xy[j, 1]
            else:
                blocks[i, b, r, 0], blocks[i, b, r, 1] = 0.0, 0.0
        middle = b * BLOCK + BLOCK // 2
        if middle < n:
            centres[i, b, 0], centres[i, b, 1] = xy[middle, 0], xy[middle, 1]
        else:
            centres[i, b, 0], centres[i, b, 1] = np.inf, np.inf
    for k in range(tables.shape[2]):
        inside = k < n
        tables[0, i, k] = s[k] if inside else 0.0
        tables[1, i, k] = psi[k] if inside else 0.0
        tables[2, i, k] = kappa[k] if inside else 0.0


@compiled_ieee
def _crossings(
    slots: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    centres: np.ndarray,
    xy: np.ndarray,
    s_tab: np.ndarray,
    block_reach2: np.ndarray,
    block_radius: np.ndarray,
    reach: float,
    y_min: float,
    y_max: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P_r of each robot k on the path of slot ``slots[k]``: where the horizon line
    through (``ox``, ``oy``) [m] along (``dx``, ``dy``) crosses it inside the image.

    Searches the segments :meth:`Path.line_crossings` searches (its coarse pre-filter:
    the blocks whose centre (``centres`` (num, blocks, 2) [m]) is within
    ``block_reach2`` [m^2] of the line's centre and within ``block_radius`` [m] of the
    line, the block's samples ``xy`` (num, blocks, 34, 2) [m]); of the crossings at
    |t| <= ``reach`` inside [``y_min``, ``y_max``] [m] along the line, the first in
    order of s of least |t|. Returns found (M,) bool, Z = -t [m] and s [m] (the
    sample arc lengths ``s_tab`` (num, n) interpolated), 0 where none is found.
    """
    num = slots.shape[0]
    found = np.zeros(num, dtype=np.bool_)
    z, s = np.zeros(num), np.zeros(num)
    for k in range(num):
        i, ex, ey, nx, ny = slots[k], ox[k], oy[k], -dy[k], dx[k]  # (nx, ny): the normal
        best = np.inf
        for b in range(centres.shape[1]):
            cx, cy = centres[i, b, 0] - ex, centres[i, b, 1] - ey
            if not (cx * cx + cy * cy <= block_reach2[i]):
                continue
            if not (abs(cx * nx + cy * ny) <= block_radius[i]):
                continue  # no sample of the block on the line's far side
            f1 = (xy[i, b, 0, 0] - ex) * nx + (xy[i, b, 0, 1] - ey) * ny
            for j in range(xy.shape[2] - 1):
                f0 = f1
                f1 = (xy[i, b, j + 1, 0] - ex) * nx + (xy[i, b, j + 1, 1] - ey) * ny
                if (f0 > 0) == (f1 > 0):
                    continue  # no sign change: no crossing on this segment
                alpha = f0 / (f0 - f1)
                x0, y0 = xy[i, b, j, 0], xy[i, b, j, 1]
                px = x0 + alpha * (xy[i, b, j + 1, 0] - x0)
                py = y0 + alpha * (xy[i, b, j + 1, 1] - y0)
                t = (px - ex) * dx[k] + (py - ey) * dy[k]
                if abs(t) <= reach and y_min <= t <= y_max and abs(t) < best:
                    best, found[k], z[k] = abs(t), True, -t
                    first = b * BLOCK - 1 + j  # the segment's first sample
                    s0 = s_tab[i, first]
                    s[k] = s0 + alpha * (s_tab[i, first + 1] - s0)
    return found, z, s


@compiled_ieee
def _nearest_points(
    rows: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    xy: np.ndarray,
    nblocks: np.ndarray,
    block_radius: np.ndarray,
    s_tab: np.ndarray,
    n: np.ndarray,
    length: np.ndarray,
    spacing: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`HorizonBatch._nearest` of each robot k on slot ``rows[k]``, compiled.

    The path point nearest to (``px``, ``py``) [m] as :meth:`Path.project` finds it (of
    the nearest segments the first), searched only in the blocks that can hold it: a
    block's samples lie within ``block_radius`` [m] of its middle sample (sample 17 of
    its 34), so a block whose middle is farther than the nearest middle plus that
    radius cannot. Returns its arc length s [m] (the sample arc lengths ``s_tab``
    interpolated) and Z [m], minus its coordinate along (``dx``, ``dy``) from (px,
    py), of the point :meth:`Path.position` gives at s (``np.interp``'s arithmetic:
    the slope of the segment [s_j, s_j+1) holding s times s - s_j, plus the sample;
    s_j itself and the path's end give the sample).
    """
    num, blocks, mid = rows.shape[0], xy.shape[1], BLOCK // 2 + 1
    s, z = np.zeros(num), np.zeros(num)
    d_mid = np.empty(blocks)
    for r in range(num):
        i, x, y = rows[r], px[r], py[r]
        for b in range(blocks):
            d_mid[b] = math.hypot(xy[i, b, mid, 0] - x, xy[i, b, mid, 1] - y)
            if b >= nblocks[i]:
                d_mid[b] = np.inf
        nearest = d_mid.min()
        best, best_k, best_t = np.inf, -1, 0.0
        for b in range(blocks):
            if not (d_mid[b] - block_radius[i] <= nearest):
                continue
            for j in range(BLOCK + 1):  # segments 32 b - 1 + j, in order of s
                ax, ay = xy[i, b, j, 0], xy[i, b, j, 1]
                ex, ey = xy[i, b, j + 1, 0] - ax, xy[i, b, j + 1, 1] - ay
                len2 = ex * ex + ey * ey
                t = ((x - ax) * ex + (y - ay) * ey) / len2
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)  # np.clip (NaN stays)
                near_x, near_y = ax + t * ex, ay + t * ey
                d2 = (x - near_x) * (x - near_x) + (y - near_y) * (y - near_y)
                if len2 == 0.0:
                    d2 = np.inf  # the padding's zero-length segments
                if best_k < 0 or d2 < best:  # the least, the first (lowest s) of equals
                    best, best_k, best_t = d2, b * BLOCK - 1 + j, t
        lo = s_tab[i, best_k]
        s[r] = lo + best_t * (s_tab[i, best_k + 1] - lo)
        # Path.position(s) in np.interp's arithmetic
        s_c = min(max(s[r], 0.0), length[i])
        j = min(max(np.int64(s_c / spacing[i]), 0), n[i] - 2)
        if s_tab[i, j] > s_c:
            j -= 1
        if s_tab[i, j + 1] <= s_c and j < n[i] - 2:
            j += 1
        s_j, s_j1 = s_tab[i, j], s_tab[i, j + 1]
        b, col = j // BLOCK, j % BLOCK + 1  # samples j, j + 1 both in block j // 32
        point = [0.0, 0.0]
        for c in range(2):
            p0, p1 = xy[i, b, col, c], xy[i, b, col + 1, c]
            point[c] = (p1 - p0) / (s_j1 - s_j) * (s_c - s_j) + p0
            if s_c == s_j:
                point[c] = p0
            elif s_c == s_j1 and j == n[i] - 2:
                point[c] = p1
        z[r] = -((point[0] - x) * dx[r] + (point[1] - y) * dy[r])
    return s, z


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
        self._nblocks = np.zeros(num, dtype=np.int64)  # blocks in use per slot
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
        self.paths[i] = path
        if n > self._tables.shape[2]:
            grown = np.zeros((3, self.num, n))
            grown[:, :, : self._tables.shape[2]] = self._tables
            self._tables = grown
        _fill_slot(i, path.xy, path.s, path.psi, path.kappa, self._xy, self._centres, self._tables)
        self._n[i], self._length[i], self._spacing[i] = n, path.length, path.spacing
        self._nblocks[i] = blocks
        reach = self._reach + 0.5 * BLOCK * path.spacing
        self._block_reach2[i] = reach * reach
        self._block_radius[i] = (BLOCK // 2 + 1) * path.spacing * (1.0 + 1e-9) + 1e-12

    def set_paths(self, rows: np.ndarray, paths: list[Path]) -> None:
        """:meth:`set_path` of each of ``rows`` (M,) int with ``paths`` (M,)."""
        for i, path in zip(rows.tolist(), paths, strict=True):
            self.set_path(i, path)

    def compute(self, poses: np.ndarray, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Truth of every slot for ``poses`` (N, 3) [m, m, rad]: arrays ``Z`` [m],
        ``theta_r`` [rad], ``curvature`` [1/m], ``s`` [m], ``visible`` (bool), (N,).

        ``rows`` (N,) bool: the slots whose values are used (None: all); the others are
        not computed (0, not visible): a reset measures only the robots it placed."""
        if rows is None or rows.all():
            return self._compute(poses, np.arange(self.num))
        slots = np.nonzero(rows)[0]
        part = self._compute(poses[slots], slots)
        out = {key: np.zeros(self.num, dtype=values.dtype) for key, values in part.items()}
        for key, values in part.items():
            out[key][slots] = values
        return out

    def _compute(self, poses: np.ndarray, slots: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`compute` of the slots ``slots`` (M,) int at ``poses`` (M, 3): (M,) arrays."""
        x, y, theta = poses[:, 0], poses[:, 1], poses[:, 2]
        cos, sin = np.cos(theta), np.sin(theta)
        H = self.camera.H
        ox, oy = x + H * cos, y + H * sin  # [m] horizon centre
        dx, dy = -sin, cos  # y_R, the line's direction; its normal is (-dy, dx)
        found, z, s = _crossings(
            slots,
            ox,
            oy,
            dx,
            dy,
            self._centres,
            self._xy,
            self._tables[0],
            self._block_reach2,
            self._block_radius,
            self._reach,
            *self._y_range,
        )
        if not found.all():  # nothing in view (it ends the episode): the nearest point
            lost = np.nonzero(~found)[0]
            assert all(self.paths[i] is not None for i in slots[lost]), "set_path() first"
            s[lost], z[lost] = self._nearest(slots[lost], ox[lost], oy[lost], dx[lost], dy[lost])
        heading = self._interp(1, s, slots)
        theta_r = np.arctan2(np.sin(theta - heading), np.cos(theta - heading))
        curvature = self._interp(2, s, slots)
        visible = found
        if self.window is not None:
            visible &= (np.abs(z) <= self.window[0]) & (np.abs(theta_r) <= self.window[1])
        return {"Z": z, "theta_r": theta_r, "curvature": curvature, "s": s, "visible": visible}

    def _nearest(
        self, rows: np.ndarray, px: np.ndarray, py: np.ndarray, dx: np.ndarray, dy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Arc length ``s`` [m] of the path point nearest to the horizon centre (px, py)
        [m] of each slot of ``rows`` (M,) int (as :meth:`Path.project`: the first of the
        nearest segments), and ``Z`` [m] of that point along the horizon line's
        direction (dx, dy) (M,)."""
        return _nearest_points(
            rows,
            px,
            py,
            dx,
            dy,
            self._xy,
            self._nblocks,
            self._block_radius,
            self._tables[0],
            self._n,
            self._length,
            self._spacing,
        )

    def _interp(self, table: int, s: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """``Path._interp`` on uniform samples of ``slots`` (M,) at ``s`` (M,): table 1
        heading, 2 curvature."""
        return _interp_slots(self._tables[table], s, slots, self._length, self._spacing, self._n)


@compiled_ieee
def _interp_slots(values, s, slots, length, spacing, n):
    """Row ``slots[k]`` of ``values`` (slots, samples) at ``s[k]`` [m], as
    ``Path._interp`` of one float: the sample interval from the spacing, clamped to
    the path, then linear (one pass; NumPy's version was ten array calls a step)."""
    out = np.empty(s.shape[0])
    for k in range(s.shape[0]):
        j = slots[k]
        x = min(max(s[k], 0.0), length[j]) / spacing[j]
        i = min(int(x), n[j] - 2)
        lo = values[j, i]
        out[k] = lo + (x - i) * (values[j, i + 1] - lo)
    return out
