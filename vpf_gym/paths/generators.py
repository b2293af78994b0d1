"""Named paths (the paper's, line, circle, s-curve, figure eight), the seeded random
path generator, the ``paper_family`` generator (:mod:`vpf_gym.paths.family`), and
:func:`make_path`, which resolves a path spec to a :class:`Path`."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from vpf_gym.draws import uniform
from vpf_gym.paths.family import paper_family_path
from vpf_gym.paths.geometry import DEFAULT_SPACING, Path

# The paper's experiment (Fig 5b) used an "arbitrary path" of "variable curvature" whose
# shape is not published. What the paper does say: Table 1 runs 550 samples of 0.2 s at
# 0.05 m/s, so the path is about 5.5 m long; its curvature varies along it ("the
# variable curvature profile tends to demand more of the control actions in many
# instants", section 4); and at 0.05 m/s NC *satisfied* its constraints (section 4.1),
# which needs |c| <= sin(0.3)/H = 1.18 1/m everywhere (past that no steady state keeps
# |theta_r| <= 0.3 rad). The knots below fix a shape: six bends of both signs and
# different sharpness, joined by linear curvature ramps (continuous curvature). The
# ``paper`` path is this shape with its curvature scaled by ``curvature_scale``, the one
# free number, fitted to the paper's Table 1 by ``benchmarks/fit_paper.py`` and stored in
# ``vpf_gym/paper_fit.json``. ``paper_sharp`` is the unscaled shape (peaks of 2 1/m, 25 %
# of it beyond 1.18 1/m): a stress test where NC and SC have no feasible solution.
SHAPE_CURVATURE_KNOTS = (
    #  s [m]   c [1/m]
    (0.00, 0.0),
    (0.40, 0.0),
    (0.65, 0.9),
    (1.15, 0.9),
    (1.45, -0.8),
    (1.95, -0.8),
    (2.15, -1.8),
    (2.45, -1.8),
    (2.75, 0.0),
    (2.95, 0.5),
    (3.35, 0.5),
    (3.55, 1.6),
    (3.85, 1.6),
    (4.10, 0.0),
    (4.35, -1.0),
    (4.55, -2.0),
    (4.70, -2.0),
    (4.95, 0.0),
    (5.50, 0.0),
)


# The env's `paper` path (VisualPathFollow-v0 and -v1): the curvature scale fitted to
# Table 1 for release 0.2. A constant, so that the env's results do not move when the
# paper experiment is re-fitted; the experiment passes its own fitted value
# (vpf_gym.experiments.paper_setup.PaperSetup.curvature_scale, vpf_gym/paper_fit.json).
ENV_CURVATURE_SCALE = 0.4


def paper_path(curvature_scale: float | None = None, spacing: float = DEFAULT_SPACING) -> Path:
    """The 5.5 m variable-curvature path of the paper's experiments.

    ``curvature_scale`` [-] multiplies the curvature of SHAPE_CURVATURE_KNOTS; ``None``
    takes the env's, :data:`ENV_CURVATURE_SCALE` (the paper experiment's fitted value is
    ``fitted_paper_values()["path"]["curvature_scale"]``).
    """
    if curvature_scale is None:
        curvature_scale = ENV_CURVATURE_SCALE
    if not (math.isfinite(curvature_scale) and 0.0 <= curvature_scale <= 2.0):
        raise ValueError(f"curvature_scale must be in [0, 2], got {curvature_scale!r}")
    sk, ck = zip(*SHAPE_CURVATURE_KNOTS, strict=True)
    ck = tuple(curvature_scale * c for c in ck)
    return Path.from_curvature((sk, ck), length=sk[-1], spacing=spacing, name="paper")


def paper_sharp_path(spacing: float = DEFAULT_SPACING) -> Path:
    """The paper path's shape at full curvature (peaks 2 1/m): NC and SC infeasible there."""
    sk, ck = zip(*SHAPE_CURVATURE_KNOTS, strict=True)
    return Path.from_curvature((sk, ck), length=sk[-1], spacing=spacing, name="paper_sharp")


def line_path(length: float = 3.0, spacing: float = DEFAULT_SPACING) -> Path:
    """A straight line of ``length`` [m] along x_W."""
    return Path.from_curvature(lambda s: 0.0 * s, length, spacing=spacing, name="line")


def circle_path(radius: float = 0.6, turns: float = 1.0, spacing: float = DEFAULT_SPACING) -> Path:
    """A counter-clockwise circle of ``radius`` [m], ``turns`` times round."""
    if not radius > 0:
        raise ValueError(f"circle radius must be > 0 m, got {radius}")
    return Path.from_curvature(
        lambda s: 0.0 * s + 1.0 / radius,
        2 * math.pi * radius * turns,
        spacing=spacing,
        name="circle",
    )


def s_curve_path(
    radius: float = 0.6,
    angle: float = math.pi / 2,
    lead: float = 0.4,
    ramp: float = 0.1,
    spacing: float = DEFAULT_SPACING,
) -> Path:
    """A straight lead-in, a left arc and a right arc of ``radius`` [m] and ``angle`` [rad].

    Curvature ramps linearly over ``ramp`` [m] between segments (continuous curvature).
    """
    if not radius > 0:
        raise ValueError(f"s_curve radius must be > 0 m, got {radius}")
    c, arc = 1.0 / radius, radius * angle
    knots = [
        (0.0, 0.0),
        (lead, 0.0),
        (lead + ramp, c),
        (lead + arc, c),
        (lead + arc + 2 * ramp, -c),
        (lead + 2 * arc + ramp, -c),
        (lead + 2 * arc + 2 * ramp, 0.0),
        (2 * lead + 2 * arc + 2 * ramp, 0.0),
    ]
    sk, ck = zip(*knots, strict=True)
    return Path.from_curvature((sk, ck), sk[-1], spacing=spacing, name="s_curve")


def figure_eight_path(
    radius: float = 0.5, ramp: float = 0.1, spacing: float = DEFAULT_SPACING
) -> Path:
    """A figure eight: two 270 deg arcs of ``radius`` [m] joined by diagonals crossing at 90 deg.

    Curvature ramps linearly over ``ramp`` [m] into and out of each arc. At the centre
    the path crosses itself, so the horizon line meets it twice there.
    """
    if not radius > 0:
        raise ValueError(f"figure_eight radius must be > 0 m, got {radius}")
    c, arc = 1.0 / radius, 1.5 * math.pi * radius - ramp  # arc + ramp turns 270 deg
    knots, s = [(0.0, 0.0)], 0.0
    for straight, curv in ((radius, -c), (2 * radius, c)):
        s += straight - ramp / 2
        knots.append((s, 0.0))
        knots += [(s + ramp, curv), (s + ramp + arc, curv)]
        s += 2 * ramp + arc
        knots.append((s, 0.0))
    knots.append((s + radius, 0.0))
    sk, ck = zip(*knots, strict=True)
    return Path.from_curvature(
        (sk, ck), sk[-1], heading=math.pi / 4, spacing=spacing, name="figure_eight"
    )


def random_path(
    rng: np.random.Generator,
    length: float = 5.0,
    max_curvature: float = 1.5,
    curvature_rate: float = 4.0,
    segment: tuple[float, float] = (0.2, 0.6),
    lead: float = 0.3,
    line_width: float | tuple[float, float] | None = None,
    spacing: float = DEFAULT_SPACING,
) -> Path:
    """A seeded random path with continuous, piecewise-linear curvature.

    Difficulty knobs: ``length`` [m]; ``max_curvature`` [1/m], the peak |c|;
    ``curvature_rate`` [1/m^2], the largest |dc/ds| (ramps are stretched to respect it);
    ``segment`` [m], the range of lengths of constant-curvature stretches; ``line_width``
    [m], a fixed tape width or a (min, max) range drawn per path. Starts with a straight
    ``lead`` [m].
    """
    if not length > lead + 0.2:
        raise ValueError(
            f"random path length must exceed lead + 0.2 m ({lead + 0.2}), got {length}"
        )
    if not max_curvature >= 0:
        raise ValueError(f"max_curvature must be >= 0 1/m, got {max_curvature}")
    if not curvature_rate > 0:
        raise ValueError(f"curvature_rate must be > 0 1/m^2, got {curvature_rate}")
    if not 0 < segment[0] <= segment[1]:
        raise ValueError(f"segment must be (min, max) with 0 < min <= max m, got {segment}")
    sk, ck = [0.0, lead], [0.0, 0.0]
    s, c = lead, 0.0
    while s < length:
        c_new = uniform(rng, -max_curvature, max_curvature)
        s += max(abs(c_new - c) / curvature_rate, 1e-3)
        sk.append(s)
        s += uniform(rng, segment[0], segment[1])
        sk.append(s)
        ck += (c_new, c_new)
        c = c_new
    width = None
    if line_width is not None:
        width = (
            float(rng.uniform(*line_width))
            if isinstance(line_width, Sequence)
            else float(line_width)
        )
    return Path.from_curvature((sk, ck), length, spacing=spacing, name="random", line_width=width)


GENERATORS: dict[str, Callable[..., Path]] = {
    "paper": paper_path,
    "paper_sharp": paper_sharp_path,
    "line": line_path,
    "circle": circle_path,
    "s_curve": s_curve_path,
    "figure_eight": figure_eight_path,
    "random": random_path,
    "paper_family": paper_family_path,
}


def make_path(
    spec: Any, rng: np.random.Generator | None = None, options: Mapping[str, Any] | None = None
) -> Path:
    """Resolve a path spec: a generator name, a :class:`Path` or (N, 2) waypoints [m].

    ``options`` are keyword arguments of the generator; ``"random"`` draws from ``rng``.
    ``"paper_family"`` draws its shape from its own ``seed`` option, not from ``rng``: the
    same options give the same path.
    """
    options = dict(options or {})
    if isinstance(spec, Path):
        if options:
            raise TypeError(f"path_options {sorted(options)} given with a Path object")
        return spec
    if isinstance(spec, str):
        if spec not in GENERATORS:
            raise ValueError(
                f"unknown path {spec!r}; allowed: {', '.join(GENERATORS)}, "
                "a vpf_gym.paths.Path or an (N, 2) array of waypoints in metres"
            )
        gen = GENERATORS[spec]
        if options:  # (none at most resets of a random path)
            code = gen.__code__
            allowed = [p for p in code.co_varnames[: code.co_argcount] if p != "rng"]
            unknown = sorted(set(options) - set(allowed))
            if unknown:
                raise TypeError(
                    f"unknown path_options {unknown} for path {spec!r}; "
                    f"allowed: {', '.join(allowed)}"
                )
        if spec == "random":
            return gen(rng if rng is not None else np.random.default_rng(), **options)
        return gen(**options)
    arr = np.asarray(spec, dtype=float) if not isinstance(spec, (dict, set)) else None
    if arr is None or arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(
            f"path must be a name ({', '.join(GENERATORS)}), a Path or an (N, 2) "
            f"array of waypoints in metres, got {spec!r}"
        )
    return Path.from_waypoints(arr, **options)
