"""The ``paper_family`` path generator: seeded 5.5 m paths of the paper's kind.

The paper's path (Fig 5b) is "arbitrary" and its shape is not published; what the paper
says about it is its length (550 samples of Ts = 0.2 s at 0.05 m/s, Table 1: 5.5 m),
that its curvature varies ("the variable curvature profile tends to demand more of the
control actions in many instants", section 4) and that NC at 0.05 m/s satisfied its
constraints with its states "close to the platform's limits" (section 4.1). Instead of
one hand-made shape, :func:`paper_family_path` draws a member of a family with two
physical parameters, each a property that every member has exactly:

* ``c_peak`` [1/m]: the largest |curvature| of the path, held over a plateau of at
  least :data:`PEAK_PLATEAU_MIN`;
* ``curvature_rate`` [1/m^2]: |dc/ds| of every curvature transition (all ramps are
  linear at exactly this rate, so it is also the largest |dc/ds|).

A robot at speed v on a ramp sees its curvature change at ``curvature_rate * v`` [1/(m s)];
the equilibrium heading error asin(H c) (eq 14) moves at about ``H v curvature_rate``
[rad/s], which the NMPC's input bound |u| <= 0.2 rad/s has to follow.

**Defaults, set by hand** (the paper publishes neither number; the evidence is NC's
behaviour at 0.05 m/s, section 4.1):

* :data:`C_PEAK_RANGE` = (0.6, 0.8) 1/m. A ceiling from geometry alone: with the
  paper's camera (H = 0.25 m) the equilibrium heading error on a curve is asin(H c)
  (eq 14), so |theta_r| <= 0.3 rad can hold on a steady curve only where
  |c| <= sin(0.3)/H = 1.18 1/m, and the calibrated view (|theta_r| <= 0.8 rad) only
  where |c| <= sin(0.8)/H = 2.87 1/m. The simulated NC, with the paper's stage cost
  pulling theta_r to 0, meets its |Z| <= 0.05 m bound before theta_r's: over the
  rates and seeds of ``benchmarks/path_family.py`` at 0.05 m/s
  (``benchmarks/results/path_family.md``) it keeps both constraints on almost every
  shape up to c_peak = 0.7 1/m, violates them on about half the shapes at 0.8 and on
  most at 0.9, while its largest |Z| is a large fraction of the bound from 0.6 on ("in
  despite of the constraints have been satisfied, the states reached values close to
  the platform's limits"). The range is where both halves of that sentence hold for
  most shapes; its top is the fitted ``paper`` path's peak (0.8 1/m), the edge. It
  rests on the simulation's NC as it is (vision, camera and robot models): refit it
  when they change.
* :data:`CURVATURE_RATE_RANGE` = (2, 8) 1/m^2, from NC's input bound alone: the
  equilibrium heading error moves at about H v rate, 0.025-0.1 rad/s at 0.05 m/s
  (an eighth to a half of |u| <= 0.2 rad/s: the curves "demand" the control actions,
  section 4, but cannot saturate them, as NC stayed feasible), reaching the bound at
  0.1 m/s and twice it at 0.2 m/s for the fastest ramps. The ``paper`` path's ramps
  (up to 3.2 1/m^2 after its fitted scale) lie inside.

The defaults of :func:`paper_family_path` are the middles: c_peak = 0.7 1/m and
4 1/m^2 (the rate's geometric middle). The shape constants below (bend count, plateau
and share ranges, clearance) are set by hand after the ``paper`` path's knots.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from vpf_gym.paths.geometry import DEFAULT_SPACING, Path

FAMILY_LENGTH = 5.5  # [m] the whole path, lead-in and tail included (Table 1: 550 x 0.01 m)
FAMILY_LEAD = 0.4  # [m] straight lead-in, as the ``paper`` path's (the robot starts on it)
FAMILY_TAIL = 0.4  # [m] shortest straight at the end
C_PEAK_RANGE = (0.6, 0.8)  # [1/m] set by hand: NC at 0.05 m/s near, not past, its bounds
CURVATURE_RATE_RANGE = (2.0, 8.0)  # [1/m^2] set by hand: H v rate <= u bound at 0.1 m/s
C_PEAK_MAX = 5.0  # [1/m] largest c_peak accepted (the NMPC agents clip curvature here)
CURVATURE_RATE_MAX = 100.0  # [1/m^2] largest curvature_rate accepted
BENDS_MAX = 12  # [-] largest number of bends accepted
SHARE_RANGE = (0.3, 1.0)  # [-] |c| of the other bends / c_peak (paper knots: 0.25-1)
PLATEAU_RANGE = (0.15, 0.5)  # [m] constant-curvature length of a bend (paper knots)
PEAK_PLATEAU_MIN = 0.3  # [m] the peak bend holds c_peak at least this long (6 s at 0.05 m/s)
CLEARANCE = 0.6  # [m] no other part of the path this close (the camera sees ~0.55 m ahead)
CLEARANCE_ARC = 2.0  # [m] ... counting points at least this far apart along the path
MAX_DRAWS = 200  # [-] shapes drawn before giving up on the clearance


def paper_family_path(
    c_peak: float = 0.7,
    curvature_rate: float = 4.0,
    seed: int = 0,
    bends: int = 6,
    spacing: float = DEFAULT_SPACING,
) -> Path:
    """A 5.5 m path of the paper's kind with peak curvature ``c_peak`` [1/m] and
    curvature ramps of ``curvature_rate`` [1/m^2]; ``seed`` picks the shape.

    The path is a straight lead-in of :data:`FAMILY_LEAD`, up to ``bends`` bends and a
    straight tail of at least :data:`FAMILY_TAIL`, :data:`FAMILY_LENGTH` in all. Each
    bend is a curvature trapezoid: a linear ramp from 0 to +-|c_k| at
    ``curvature_rate``, a plateau, a ramp back to 0; straights of drawn length separate
    the bends. The draws, all from ``numpy.random.default_rng(seed)``, in this order:

    1. the sign of each bend, +1 or -1 with equal odds;
    2. each bend's |c_k| / c_peak, uniform in :data:`SHARE_RANGE`;
    3. each bend's plateau, uniform in :data:`PLATEAU_RANGE` [m];
    4. which bend is the peak (uniform): its |c| is ``c_peak`` and its plateau at least
       :data:`PEAK_PLATEAU_MIN`;
    5. the straights: the length left after the lead-in, tail and bends, split over the
       gaps before, between and after the bends by a flat Dirichlet draw.

    Bends that do not fit in the length are dropped from the end (never the peak), so
    gentle rates give fewer bends. A shape in which two points at least
    :data:`CLEARANCE_ARC` apart along the path come closer than :data:`CLEARANCE` (the
    camera could see both) is rejected and steps 1-5 are drawn again from the same
    stream, at most :data:`MAX_DRAWS` times. The same arguments give the same path.
    See the module docstring for the defaults and why.
    """
    _check_number("c_peak", c_peak, 0.0, C_PEAK_MAX, "1/m")
    _check_number("curvature_rate", curvature_rate, 0.0, CURVATURE_RATE_MAX, "1/m^2")
    _check_int("seed", seed, 0, None)
    _check_int("bends", bends, 1, BENDS_MAX)
    c_peak, rate, bends = float(c_peak), float(curvature_rate), int(bends)
    room = FAMILY_LENGTH - FAMILY_LEAD - FAMILY_TAIL  # [m] for bends and straights
    peak_length = 2.0 * c_peak / rate + PEAK_PLATEAU_MIN
    if peak_length > room:
        raise ValueError(
            f"paper_family: a bend of c_peak={c_peak} 1/m at curvature_rate={rate} 1/m^2 "
            f"needs {peak_length:.3f} m, more than the {room:.3f} m a {FAMILY_LENGTH} m path "
            f"has for bends; use curvature_rate >= {2.0 * c_peak / (room - PEAK_PLATEAU_MIN):.4g}"
            " 1/m^2 or a smaller c_peak"
        )
    rng = np.random.default_rng(int(seed))
    for _ in range(MAX_DRAWS):
        knots = _draw_knots(rng, c_peak, rate, bends, room)
        sk, ck = zip(*knots, strict=True)
        path = Path.from_curvature((sk, ck), FAMILY_LENGTH, spacing=spacing, name="paper_family")
        if _clear_of_itself(path):
            return path
    raise RuntimeError(  # pragma: no cover - not seen for any accepted input
        f"paper_family: no shape of c_peak={c_peak}, curvature_rate={rate}, bends={bends} "
        f"kept {CLEARANCE} m clear of itself in {MAX_DRAWS} draws (seed={seed})"
    )


def _draw_knots(
    rng: np.random.Generator, c_peak: float, rate: float, bends: int, room: float
) -> list[tuple[float, float]]:
    """Steps 1-5 of :func:`paper_family_path`: the (s [m], c [1/m]) knots of one shape."""
    signs = rng.choice(np.array([-1.0, 1.0]), size=bends)
    shares = rng.uniform(*SHARE_RANGE, size=bends)
    plateaus = rng.uniform(*PLATEAU_RANGE, size=bends)
    peak = int(rng.integers(bends))
    shares[peak] = 1.0
    plateaus[peak] = max(plateaus[peak], PEAK_PLATEAU_MIN)
    mags = c_peak * shares
    lengths = 2.0 * mags / rate + plateaus
    kept = list(range(bends))
    while lengths[kept].sum() > room:
        kept.remove(max(k for k in kept if k != peak))
    gaps = (room - lengths[kept].sum()) * rng.dirichlet(np.ones(len(kept) + 1))
    knots = [(0.0, 0.0)]
    s = FAMILY_LEAD + gaps[0]
    for k, gap in zip(kept, gaps[1:], strict=True):
        ramp = mags[k] / rate
        c = float(signs[k] * mags[k])
        knots += [(s, 0.0), (s + ramp, c), (s + ramp + plateaus[k], c)]
        s += 2.0 * ramp + plateaus[k]
        knots.append((s, 0.0))
        s += gap
    knots.append((FAMILY_LENGTH, 0.0))
    # A (near) zero straight makes two zero-curvature knots coincide: keep one.
    out = [knots[0]]
    for sk, ck in knots[1:]:
        if sk > out[-1][0] + 1e-9:
            out.append((float(sk), ck))
    return out


def _clear_of_itself(path: Path) -> bool:
    """Whether points at least CLEARANCE_ARC apart along ``path`` stay CLEARANCE apart."""
    step = max(1, round(0.02 / (path.s[1] - path.s[0])))
    s, xy = path.s[::step], path.xy[::step]
    far = np.abs(s[:, None] - s[None, :]) >= CLEARANCE_ARC
    dist = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
    return bool(np.all(dist[far] >= CLEARANCE))


def _check_number(name: str, value: Any, lo: float, hi: float, unit: str) -> None:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and lo < value <= hi):
        raise ValueError(
            f"paper_family: {name} must be a number in ({lo:g}, {hi:g}] {unit}, got {value!r}"
        )


def _check_int(name: str, value: Any, lo: int, hi: int | None) -> None:
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not (ok and value >= lo and (hi is None or value <= hi)):
        allowed = f"an int >= {lo}" if hi is None else f"an int in [{lo}, {hi}]"
        raise ValueError(f"paper_family: {name} must be {allowed}, got {value!r}")
