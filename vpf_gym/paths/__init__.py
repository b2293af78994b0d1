"""Planar paths parametrised by arc length, their Frenet geometry and generators.

:mod:`~vpf_gym.paths.geometry` holds the :class:`Path` (samples, interpolation, Frenet
projection, line crossings) and its sign conventions; :mod:`~vpf_gym.paths.generators`
the named paths (``paper``, ``paper_sharp``, ``line``, ``circle``, ``s_curve``,
``figure_eight``), the seeded ``random`` generator and :func:`make_path`, which turns a
name, a :class:`Path` or (N, 2) waypoints [m] into a :class:`Path`;
:mod:`~vpf_gym.paths.family` the ``paper_family`` generator (seeded 5.5 m paths with a
given peak curvature and curvature rate).
"""

from vpf_gym.paths.family import C_PEAK_RANGE, CURVATURE_RATE_RANGE, paper_family_path
from vpf_gym.paths.generators import (
    GENERATORS,
    SHAPE_CURVATURE_KNOTS,
    circle_path,
    figure_eight_path,
    line_path,
    make_path,
    paper_path,
    paper_sharp_path,
    random_path,
    s_curve_path,
)
from vpf_gym.paths.geometry import DEFAULT_SPACING, Crossing, Path

__all__ = [
    "CURVATURE_RATE_RANGE",
    "C_PEAK_RANGE",
    "DEFAULT_SPACING",
    "GENERATORS",
    "SHAPE_CURVATURE_KNOTS",
    "Crossing",
    "Path",
    "circle_path",
    "figure_eight_path",
    "line_path",
    "make_path",
    "paper_family_path",
    "paper_path",
    "paper_sharp_path",
    "random_path",
    "s_curve_path",
]
