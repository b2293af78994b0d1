"""Compiled pixel and run loops of the vision front end (numba, cached on disk).

The front end's per-frame work is thousands of tiny operations: a pixel pass, ~100 dark
runs of ~15 pixels, a few dozen candidates. Written as NumPy calls, their per-call
overhead (~1 us each) was most of a frame; as loops compiled by numba they cost what
their arithmetic costs. Each kernel keeps the exact arithmetic of the NumPy code it
replaces (the grey conversion and blur in OpenCV's fixed point, float32 coverage sums
in NumPy's pairwise order), so the results are the same to the last bit or to rounding
(``tests/test_vision_kernels.py``), and the whole front end gives the results of the
NumPy version (``tests/test_vision_reference.py``).

* :func:`blurred_gray` (:func:`blurred` for grey): RGB -> grey -> 3x3 Gaussian blur.
* :func:`threshold_and_sums`: Otsu's threshold (:func:`otsu_threshold`, OpenCV's
  algorithm) and the grey classes' integer sums.
* :func:`dark_runs`: the dark runs of every row, their components (8-connectivity),
  sub-pixel centres from the tape's coverage, plausibility, and ground points.
* :func:`main_point`: the run of the main point P_r and the band of its first fit.

The circle fit's loops are in :mod:`~vpf_gym.vision.circle`. All are compiled on first
use and cached on disk (:mod:`vpf_gym.compiled`).
"""

from __future__ import annotations

import numpy as np

from vpf_gym.compiled import compiled

__all__ = [
    "blurred",
    "blurred_gray",
    "dark_runs",
    "main_point",
    "otsu_threshold",
    "threshold_and_sums",
]


# Luma (ITU-R BT.601) in OpenCV's 15-bit fixed point: the same grey level as
# cv2.cvtColor(RGB2GRAY) for all 2^24 colours (checked exhaustively).
_R, _G, _B, _SHIFT = np.uint32(9798), np.uint32(19235), np.uint32(3735), 15
_FLT_EPSILON = 1.1920928955078125e-07


@compiled
def _reflect(i: int, n: int) -> int:
    """Index i in [-1, n] reflected into [0, n) without repeating the edge
    (OpenCV's BORDER_REFLECT_101)."""
    if i < 0:
        return min(1, n - 1)
    if i >= n:
        return max(n - 2, 0)
    return i


@compiled
def _blur_rows(hs: np.ndarray) -> np.ndarray:
    """The vertical [1 2 1] pass over row sums ``hs``, rounded: the blurred uint8 image.
    Every term is below 2^16 (16 x 255 + 8), so each step is kept in uint16: the
    compiler then runs the loop in 16-bit vector lanes. The rows are indexed in place
    (unsigned: no negative-index wrap-around), not taken as views: a view per row
    costs two atomic reference counts, a few per cent of a frame."""
    h, w = hs.shape
    out = np.empty((h, w), np.uint8)
    one, four, eight = np.uint16(1), np.uint16(4), np.uint16(8)
    for y in range(h):
        ya, yb, yc = np.uint64(_reflect(y - 1, h)), np.uint64(y), np.uint64(_reflect(y + 1, h))
        for x in range(np.uint64(w)):
            a, b, c = hs[ya, x], hs[yb, x], hs[yc, x]
            total = np.uint16(np.uint16(a + np.uint16(b << one)) + np.uint16(c + eight))
            out[yb, x] = np.uint8(total >> four)
    return out


@compiled
def _row_sum(g: np.ndarray, y: int, hs: np.ndarray) -> None:
    """The horizontal [1 2 1] pass over row ``y`` of the grey image ``g`` (uint8 or
    uint16 levels) into row ``y`` of ``hs`` uint16, in 16-bit lanes and in place as
    :func:`_blur_rows`."""
    w = g.shape[1]
    r, one, x1 = np.uint64(y), np.uint16(1), np.uint64(1)
    first = np.uint16(np.uint16(g[r, 0]) << one)
    hs[r, 0] = np.uint16(g[r, _reflect(-1, w)]) + first + g[r, _reflect(1, w)]
    for x in range(x1, np.uint64(max(w - 1, 1))):
        left, mid, right = np.uint16(g[r, x - x1]), np.uint16(g[r, x]), np.uint16(g[r, x + x1])
        hs[r, x] = np.uint16(np.uint16(left + np.uint16(mid << one)) + right)
    if w > 1:
        last = np.uint16(np.uint16(g[r, w - 1]) << one)
        hs[r, w - 1] = np.uint16(g[r, w - 2]) + last + g[r, _reflect(w, w)]


@compiled
def blurred_gray(image: np.ndarray) -> np.ndarray:
    """Grey uint8 (H, W) of an RGB (H, W, 3) uint8 image, blurred 3x3.

    cv2.GaussianBlur(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), (3, 3), 0) to the last
    bit: the kernel [1 2 1]^T [1 2 1] / 16 rounded half up, borders reflected without
    repeating the edge (BORDER_REFLECT_101).
    """
    h, w = image.shape[0], image.shape[1]
    # Grey of every pixel in one flat loop: indexing the (h, w, 3) image row by row
    # cost three times as much (per-access index checks that stop vectorisation).
    flat = image.reshape(h * w * 3)
    gray = np.empty(h * w, np.uint16)
    for i in range(h * w):
        gray[i] = (
            np.uint32(flat[3 * i]) * _R
            + np.uint32(flat[3 * i + 1]) * _G
            + np.uint32(flat[3 * i + 2]) * _B
            + np.uint32(1 << (_SHIFT - 1))
        ) >> np.uint32(_SHIFT)
    return blurred(gray.reshape(h, w))


@compiled
def blurred(gray: np.ndarray) -> np.ndarray:
    """A grey uint8 (or uint16 levels) (H, W) image blurred as in :func:`blurred_gray`."""
    h, w = gray.shape
    hs = np.empty((h, w), np.uint16)
    for y in range(h):
        _row_sum(gray, y, hs)
    return _blur_rows(hs)


_SUM_BLOCK = 32768  # [px] a block's grey sums fit int32: 32768 * 255^2 < 2^31


@compiled
def _block_sums(v8: np.ndarray, thr: np.int32):
    """(dark count, dark sum, dark sum of squares, sum, sum of squares) of the grey
    levels ``v8`` (at most ``_SUM_BLOCK``) in int32, without a branch."""
    n0 = s0 = q0 = s = q = np.int32(0)
    for i in range(v8.size):
        v = np.int32(v8[i])
        vv = np.int32(v * v)
        dark = np.int32(1) if v <= thr else np.int32(0)
        s, q = np.int32(s + v), np.int32(q + vv)
        n0, s0, q0 = np.int32(n0 + dark), np.int32(s0 + dark * v), np.int32(q0 + dark * vv)
    return np.int64(n0), np.int64(s0), np.int64(q0), np.int64(s), np.int64(q)


@compiled
def threshold_and_sums(g: np.ndarray, rows: np.ndarray, cols: np.ndarray):
    """Otsu's threshold of ``g`` at ``rows`` x ``cols`` (the pixels a nearest-neighbour
    resize keeps) and exact integer sums of the grey levels of every pixel: (threshold,
    dark count, dark sum, dark sum of squares, sum, sum of squares); dark is g <= thr.

    The histogram is counted in four interleaved parts (increments that do not wait on
    each other), the sums without a branch in int32 lanes over blocks of
    ``_SUM_BLOCK`` pixels, each block's added in int64: integer sums, so exact."""
    parts = np.zeros((4, 256), np.int64)
    n_cols = cols.size
    for y in rows:
        r = np.uint64(y)  # the row in place, not a view (see _blur_rows)
        x = 0
        while x + 4 <= n_cols:
            parts[0, g[r, cols[x]]] += 1
            parts[1, g[r, cols[x + 1]]] += 1
            parts[2, g[r, cols[x + 2]]] += 1
            parts[3, g[r, cols[x + 3]]] += 1
            x += 4
        for k in range(x, n_cols):
            parts[0, g[r, cols[k]]] += 1
    thr = otsu_threshold(parts[0] + parts[1] + parts[2] + parts[3])
    flat = g.ravel()
    n0 = s0 = q0 = s = q = 0
    for lo in range(0, flat.size, _SUM_BLOCK):
        b = _block_sums(flat[lo : lo + _SUM_BLOCK], np.int32(thr))
        n0, s0, q0, s, q = n0 + b[0], s0 + b[1], q0 + b[2], s + b[3], q + b[4]
    return thr, n0, s0, q0, s, q


@compiled
def otsu_threshold(hist: np.ndarray) -> int:
    """Otsu's threshold [grey level] of a 256-bin histogram, as OpenCV computes it
    (cv2.threshold(..., THRESH_OTSU) on the image the histogram counts)."""
    n = 0
    for i in range(256):
        n += hist[i]
    scale = 1.0 / n
    mu = 0.0
    for i in range(256):
        mu += i * float(hist[i])
    mu *= scale
    mu1 = 0.0
    q1 = 0.0
    max_sigma = 0.0
    max_val = 0
    for i in range(256):
        p_i = hist[i] * scale
        mu1 *= q1
        q1 += p_i
        q2 = 1.0 - q1
        if min(q1, q2) < _FLT_EPSILON or max(q1, q2) > 1.0 - _FLT_EPSILON:
            continue
        mu1 = (mu1 + i * p_i) / q1
        mu2 = (mu - q1 * mu1) / q2
        sigma = q1 * q2 * (mu1 - mu2) * (mu1 - mu2)
        if sigma > max_sigma:
            max_sigma = sigma
            max_val = i
    return max_val


@compiled
def _pairwise(a: np.ndarray, lo: int, n: int):
    """Sum of a[lo:lo + n] in NumPy's pairwise order (its float add loop)."""
    if n < 8:
        res = a[lo] - a[lo]  # zero of a's dtype
        for i in range(n):
            res += a[lo + i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = 8
        while i < n - (n % 8):
            r0 += a[lo + i]
            r1 += a[lo + i + 1]
            r2 += a[lo + i + 2]
            r3 += a[lo + i + 3]
            r4 += a[lo + i + 4]
            r5 += a[lo + i + 5]
            r6 += a[lo + i + 6]
            r7 += a[lo + i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(a, lo, n2) + _pairwise(a, lo + n2, n - n2)


@compiled
def _reduce(a: np.ndarray, lo: int, hi: int):
    """np.add.reduceat's sum of the segment a[lo:hi] bit for bit: the first element
    plus the pairwise sum of the rest (np.add.reduce of the slice sums differently)."""
    if hi - lo == 1:
        return a[lo]
    return a[lo] + _pairwise(a, lo + 1, hi - lo - 1)


@compiled
def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@compiled
def _segments(g: np.ndarray, thr: int):
    """Per-row dark segments (g <= thr): row, first column, one past the last, and
    their 8-connected component (a union-find root index)."""
    h, w = g.shape
    cap = h * ((w + 1) // 2)
    seg_row = np.empty(cap, np.int64)
    seg_s = np.empty(cap, np.int64)
    seg_e = np.empty(cap, np.int64)
    n = 0
    row_first = np.zeros(h + 1, np.int64)
    # Per row, in vectorised passes: the dark mask (dark[x + 1] for pixel x, zeros
    # around it), then its changes (edge[x]: pixel x differs from pixel x - 1, the
    # pixels outside the row being light), padded with zeros to whole 8-pixel words.
    # The runs are [e0, e1), [e2, e3), ... of the changes' columns, which are read
    # from the words with a change only, without a branch per pixel.
    if thr < 0:  # no pixel is dark
        return seg_row[:0], seg_s[:0], seg_e[:0], np.empty(0, np.int64)
    n_edge = (w // 8 + 1) * 8  # columns 0..w can change: w + 1 <= n_edge
    dark = np.zeros(n_edge + 1, np.uint8)
    edge = np.zeros(n_edge, np.uint8)
    words = edge.view(np.uint64)
    at = np.empty(n_edge, np.int64)  # the changes' columns, in order
    lim = np.uint8(min(thr, 255))
    one = np.uint64(1)
    for y in range(h):
        row_first[y] = n
        r = np.uint64(y)  # the row in place, not a view (see _blur_rows)
        for x in range(np.uint64(w)):
            dark[x + one] = np.uint8(1) if g[r, x] <= lim else np.uint8(0)
        for x in range(np.uint64(n_edge)):
            edge[x] = dark[x + one] ^ dark[x]
        count = 0
        for k in range(words.size):
            if words[k] != 0:
                for x in range(8 * k, 8 * k + 8):
                    at[count] = x
                    count += edge[x]
        for k in range(0, count, 2):
            seg_row[n], seg_s[n], seg_e[n] = y, at[k], at[k + 1]
            n += 1
    row_first[h] = n
    parent = np.arange(n)
    for y in range(1, h):
        i, j = row_first[y - 1], row_first[y]
        i_end, j_end = row_first[y], row_first[y + 1]
        while i < i_end and j < j_end:
            # 8-connected: the column ranges overlap when widened by one pixel
            if seg_s[j] <= seg_e[i] and seg_s[i] <= seg_e[j]:
                a, b = _find(parent, i), _find(parent, j)
                if a != b:
                    parent[max(a, b)] = min(a, b)
            if seg_e[i] < seg_e[j]:
                i += 1
            else:
                j += 1
    root = np.empty(n, np.int64)
    for i in range(n):
        root[i] = _find(parent, i)
    return seg_row[:n], seg_s[:n], seg_e[:n], root


@compiled
def dark_runs(
    g: np.ndarray,
    thr: int,
    lut: np.ndarray,
    rows: np.ndarray,
    inv_u: np.ndarray,
    affine_rows: bool,
    line_width: float,
):
    """The tape's dark runs (``vpf_gym.vision.tape.tape_runs``).

    ``g`` blurred grey image, ``thr`` the dark threshold (dark: g <= thr), ``lut`` the
    float32 coverage of each grey level, ``rows`` the row tables
    (``RowTables.packed``), ``inv_u`` and ``affine_rows`` theirs, ``line_width`` [m].
    Returns, per kept run in image order, floats (K, 4): centre u [px], ground x and
    y [m], fit weight; and ints (K, 4): row, component id, the first and the last kept
    run of its component. K = 0 when no run is kept.
    """
    w = g.shape[1]
    expected_width, metres_per_px, weight_of_row = rows[:, 0], rows[:, 1], rows[:, 2]
    row_x, row_y, row_d = rows[:, 3], rows[:, 4], rows[:, 5]
    row_x_ground, row_inv_d = rows[:, 6], rows[:, 7]
    seg_row, seg_s, seg_e, root = _segments(g, thr)
    n = seg_row.size
    # A run continuing over a row end is one run of the flattened image (dropped with
    # the runs it joins, as the flattened transitions did), and so is a whole dark row.
    dropped = np.zeros(n, np.bool_)
    for i in range(n):
        if seg_e[i] - seg_s[i] >= w:
            dropped[i] = True
        if i + 1 < n and seg_e[i] == w and seg_s[i + 1] == 0 and seg_row[i + 1] == seg_row[i] + 1:
            dropped[i] = True
            dropped[i + 1] = True
    m0 = np.empty(n, np.float32)
    m1 = np.empty(n, np.float64)
    ok = np.zeros(n, np.bool_)
    cut = np.zeros(n, np.bool_)
    cov = np.empty(w + 4, np.float32)
    col_cov = np.empty(w + 4, np.float64)
    any_cut = False
    for i in range(n):
        if dropped[i]:
            continue
        r, s, e = seg_row[i], seg_s[i], seg_e[i]
        lo, hi = max(s - 2, 0), min(e + 2, w)
        # Coverage (floor - grey) / (floor - tape) over the run +- 2 px (the blurred,
        # anti-aliased edges), summed as np.add.reduceat summed it before.
        for k in range(hi - lo):
            c = lut[g[r, lo + k]]
            cov[k] = c
            col_cov[k] = np.float64(c) * np.float64(lo + k)
        m0[i] = _reduce(cov, 0, hi - lo)
        m1[i] = _reduce(col_cov, 0, hi - lo)
        ew = expected_width[r]
        is_cut = s == 0 or e == w
        wide = m0[i] >= 0.3 * ew or (is_cut and m0[i] >= 1.0)  # a cut run needs only be seen
        ok[i] = wide and m0[i] <= 4.5 * ew + 2.0
        cut[i] = is_cut and ok[i]
        any_cut = any_cut or cut[i]
    keep = ok.nonzero()[0]
    k_n = keep.size
    floats = np.empty((k_n, 4))
    ints = np.empty((k_n, 4), np.int64)
    out_row = ints[:, 0]
    out_row[:] = seg_row[keep]
    uc, px, py, weight = floats[:, 0], floats[:, 1], floats[:, 2], floats[:, 3]
    for j in range(k_n):
        i = keep[j]
        uc[j] = m1[i] / np.float64(m0[i])
        weight[j] = weight_of_row[seg_row[i]]
    if any_cut:
        # The tape runs out of the image: its inner edge is seen (the dark length m0 is
        # measured from the border at -0.5 or w - 0.5), its centre is half a tape chord
        # beyond it. The chord [m] is the median of the complete runs' (it grows with the
        # tape's angle), else the nominal width; such centres get a quarter of the weight.
        chords = np.empty(k_n)
        n_full = 0
        for j in range(k_n):
            i = keep[j]
            if not cut[i]:
                chords[n_full] = np.float64(m0[i]) * metres_per_px[seg_row[i]]
                n_full += 1
        chord = line_width
        if n_full:
            v = np.sort(chords[:n_full])
            mid = n_full // 2
            chord = v[mid] if n_full % 2 else (v[mid - 1] + v[mid]) / 2.0
        for j in range(k_n):
            i = keep[j]
            if cut[i]:
                half = 0.5 * chord / metres_per_px[seg_row[i]]
                if seg_s[i] == 0:
                    uc[j] = np.float64(m0[i] - np.float32(0.5)) - half
                else:
                    uc[j] = np.float64(np.float32(w - 0.5) - m0[i]) + half
                weight[j] = 0.25 * weight[j]
    # Back-project both edges and average on the ground (exact under perspective).
    i00, i10, i20 = inv_u[0], inv_u[1], inv_u[2]
    for j in range(k_n):
        r = out_row[j]
        if affine_rows:
            # No camera roll: each row is a ground line x = const mapped affinely in u.
            px[j] = row_x_ground[r]
            py[j] = (i10 * uc[j] + row_y[r]) * row_inv_d[r]
        else:
            half = 0.5 * np.float64(m0[keep[j]])
            ul, ur = uc[j] - half, uc[j] + half
            dl = 1.0 / (i20 * ul + row_d[r])
            dr = 1.0 / (i20 * ur + row_d[r])
            px[j] = 0.5 * ((i00 * ul + row_x[r]) * dl + (i00 * ur + row_x[r]) * dr)
            py[j] = 0.5 * ((i10 * ul + row_y[r]) * dl + (i10 * ur + row_y[r]) * dr)
    # Components: ids in image order, and each run's first and last kept run.
    label, first, last = ints[:, 1], ints[:, 2], ints[:, 3]
    label[:] = root[keep]
    first_of = np.full(n, -1, np.int64)
    last_of = np.full(n, -1, np.int64)
    for j in range(k_n):
        if first_of[label[j]] < 0:
            first_of[label[j]] = j
        last_of[label[j]] = j
    for j in range(k_n):
        first[j] = first_of[label[j]]
        last[j] = last_of[label[j]]
    return floats, ints


@compiled
def main_point(
    floats: np.ndarray,
    ints: np.ndarray,
    height: int,
    horizon_rows: tuple[int, ...],
    gap_rows: tuple[int, int, int, int],
    min_extent: float,
):
    """The main point's run and the band of its component fitted first.

    Among the runs on the horizon rows (widened by each of ``gap_rows`` [px] in turn
    when the tape has a gap there), the one closest to y = 0 whose component extends
    over at least 5 rows and ``min_extent`` [m] on the ground (a blob is not the tape).
    Its band: one run per row (the nearest in u) of that component within +-8 rows.
    ``floats`` and ``ints`` are :func:`dark_runs`'. Returns (run index, band indices);
    (-1, empty) when there is none.
    """
    uc, px, py = floats[:, 0], floats[:, 1], floats[:, 2]
    row, label, first, last = ints[:, 0], ints[:, 1], ints[:, 2], ints[:, 3]
    first_run = np.searchsorted(row, np.arange(height + 1))
    r0, r1 = horizon_rows
    best = -1
    for extra in gap_rows:
        lo, hi = first_run[max(r0 - extra, 0)], first_run[min(r1 + extra + 1, height)]
        order = np.argsort(np.abs(py[lo:hi]), kind="mergesort")  # stable: ties keep u order
        for o in order:
            i = lo + o
            j, k = first[i], last[i]
            if row[k] - row[j] >= 4 and np.hypot(px[k] - px[j], py[k] - py[j]) >= min_extent:
                best = i
                break
        if best >= 0:
            break
    if best < 0:
        return -1, np.empty(0, np.int64)
    rb = row[best]
    lo, hi = first_run[max(rb - 8, 0)], first_run[min(rb + 9, height)]
    band = np.empty(hi - lo, np.int64)
    n = 0
    for i in range(lo, hi):
        if label[i] != label[best]:
            continue
        if n and row[band[n - 1]] == row[i]:
            # one run per row: the nearest in u to the chosen run (the first on a tie)
            if abs(uc[i] - uc[best]) < abs(uc[band[n - 1]] - uc[best]):
                band[n - 1] = i
            continue
        band[n] = i
        n += 1
    return best, band[:n]
