"""The tape as laid by hand: a designed path with a small, smooth lateral deviation.

Tape laid along a drawn curve by hand follows it to within a few millimetres, in
wiggles from a few centimetres to about a metre long. :func:`laid_by_hand` draws such a
deviation d(s) [m] to the left of the path from a seeded stream: a sum of sinusoids of
arc length whose wavelengths are the harmonics of the path's length between
``WAVELENGTHS``, with phases uniform and Gaussian amplitudes proportional to the
wavelength (a spectrum falling as n^-2 in the spatial frequency n, the shape of
ISO 8608's surface profiles), scaled to the rms ``deviation``. The laid tape starts at
the design's start offset by d(0), turned by d'(0), and its curvature is the design's
plus d''(s) (a small deviation's), so it stays within a few d of the design; its
curvature changes fast, since a wiggle of amplitude a and wavelength l adds a
curvature of a (2 pi / l)^2 (0.9 1/m for 2 mm at 0.3 m).

The wiggles stop at 0.2 m: a 19 mm vinyl tape laid flat does not bend in its plane
much tighter without wrinkling.
"""

from __future__ import annotations

import math

import numpy as np

from vpf_gym.paths.geometry import Path

WAVELENGTHS = (0.2, 1.0)  # [m] shortest and longest wiggle: 19 mm tape does not kink shorter


def laid_by_hand(path: Path, rng: np.random.Generator, deviation: float) -> Path:
    """``path`` as tape laid by hand along it: its lateral deviation d(s) has the rms
    ``deviation`` [m] (0: the path itself), drawn from ``rng``."""
    if not (math.isfinite(deviation) and 0.0 <= deviation <= 0.05):
        raise ValueError(f"the laid tape's deviation must be in [0, 0.05] m, got {deviation!r}")
    if deviation == 0:
        return path
    s, length = path.s, path.length
    lo, hi = WAVELENGTHS
    harmonics = np.arange(max(1, math.ceil(length / hi)), math.floor(length / lo) + 1)
    if len(harmonics) == 0:
        raise ValueError(f"a path of {length:.3f} m is shorter than the shortest wiggle ({lo} m)")
    k = 2.0 * math.pi * harmonics / length  # [1/m] wave numbers
    amplitude = rng.standard_normal(len(harmonics)) / k
    phase = rng.uniform(0.0, 2.0 * math.pi, len(harmonics))
    arg = np.outer(s, k) + phase
    d = np.sin(arg) @ amplitude
    scale = deviation / float(np.sqrt(np.mean(d**2)))
    d0, d1 = scale * float(d[0]), scale * float(np.cos(phase) @ (amplitude * k))  # d(0), d'(0)
    d2 = -scale * ((np.sin(arg) * k**2) @ amplitude)  # d''(s), exactly
    psi0 = float(path.psi[0])
    start = (
        float(path.xy[0, 0]) - d0 * math.sin(psi0),
        float(path.xy[0, 1]) + d0 * math.cos(psi0),
    )
    kappa = path.kappa + d2
    laid = Path.from_curvature(
        lambda q: np.interp(q, s, kappa),
        length,
        start=start,
        heading=psi0 + d1,
        spacing=float(s[1] - s[0]),
        name=path.name,
    )
    if path.line_width is None:
        return laid
    return Path(laid.s, laid.xy, laid.psi, laid.kappa, name=path.name, line_width=path.line_width)
