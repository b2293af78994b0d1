import math

import numpy as np
import pytest

from vpf_gym.paper_fit import fitted_paper_values
from vpf_gym.paths import (
    SHAPE_CURVATURE_KNOTS,
    Path,
    circle_path,
    figure_eight_path,
    line_path,
    make_path,
    paper_path,
    paper_sharp_path,
    random_path,
)


@pytest.mark.parametrize("radius", [0.3, 0.6, 2.0])
def test_circle_curvature_is_one_over_radius_and_closes(radius):
    path = circle_path(radius)
    assert np.allclose(path.kappa, 1.0 / radius)
    assert path.length == pytest.approx(2 * math.pi * radius)
    assert np.allclose(path.xy[-1], path.xy[0], atol=1e-5)
    centre = np.array([0.0, radius])  # starts at the origin heading +x, turning left
    assert np.allclose(np.linalg.norm(path.xy - centre, axis=1), radius, atol=1e-6)


def test_spline_through_circle_waypoints_recovers_curvature():
    t = np.linspace(0, 2 * math.pi, 40, endpoint=False)
    pts = 0.8 * np.column_stack([np.cos(t), np.sin(t)])
    path = Path.from_waypoints(pts, closed=True)
    assert path.length == pytest.approx(2 * math.pi * 0.8, rel=1e-4)
    assert np.allclose(path.kappa, 1 / 0.8, rtol=5e-3)


def test_frenet_projection_of_known_points():
    line = line_path(2.0)
    s, off = line.project(np.array([[0.5, 0.1], [1.2, -0.3], [-1.0, 0.0]]))
    assert np.allclose(s, [0.5, 1.2, 0.0], atol=1e-9)
    assert np.allclose(off, [0.1, -0.3, 0.0], atol=1e-9)
    circle = circle_path(0.5)
    # A point outside the circle at its rightmost position: s = quarter turn, offset right.
    s, off = circle.project(np.array([0.7, 0.5]))
    assert s == pytest.approx(0.5 * math.pi / 2, abs=2e-3)
    assert off == pytest.approx(-0.2, abs=1e-5)


def test_queries_interpolate_and_clamp():
    path = circle_path(1.0)
    assert path.position(0.0) == pytest.approx([0.0, 0.0])
    assert path.heading(math.pi / 2) == pytest.approx(math.pi / 2, abs=1e-9)
    assert path.tangent(math.pi) == pytest.approx([-1.0, 0.0], abs=1e-6)
    assert path.position(100.0) == pytest.approx(path.xy[-1])
    # The scalar fast path and the array path agree, inside and beyond the ends.
    paper = paper_path()
    for s in (-1.0, 0.0, 0.0013, 1.2345, 3.3, paper.length, 9.0):
        assert paper.heading(s) == pytest.approx(paper.heading(np.array([s]))[0], abs=1e-12)
        assert paper.curvature(s) == pytest.approx(paper.curvature(np.array([s]))[0], abs=1e-12)


def test_paper_path_rests_on_what_the_paper_says():
    path = paper_path()
    assert path.length == pytest.approx(5.5)  # 550 samples of 0.2 s at 0.05 m/s
    c = path.kappa
    # NC satisfied its hard bounds at 0.05 m/s (section 4.1): no steady state needs
    # |theta_r| > 0.3 rad, i.e. |c| <= sin(0.3) / H everywhere.
    assert np.abs(c).max() < math.sin(0.3) / 0.25
    # "Variable curvature": bends of both signs and of different sharpness.
    bends = {round(float(k), 3) for k in c if abs(k) > 0.05}
    assert np.any(c > 0.1) and np.any(c < -0.1) and len(bends) > 10
    assert np.all(np.abs(np.diff(c)) < 0.05)  # continuous curvature
    assert SHAPE_CURVATURE_KNOTS[-1][0] == 5.5


def test_paper_path_scale_and_the_sharp_stress_path():
    sharp = paper_sharp_path()
    assert np.abs(sharp.kappa).max() == pytest.approx(2.0)
    limit = math.sin(0.3) / 0.25  # beyond it NC and SC have no feasible steady state
    assert 0.5 < np.mean(np.abs(sharp.kappa) <= limit) < 0.9
    half = paper_path(curvature_scale=0.5)
    np.testing.assert_allclose(half.kappa, 0.5 * sharp.kappa, atol=1e-12)
    fitted = fitted_paper_values()["path"]["curvature_scale"]
    np.testing.assert_allclose(paper_path().kappa, fitted * sharp.kappa, atol=1e-12)
    with pytest.raises(ValueError, match="curvature_scale must be in"):
        paper_path(curvature_scale=-0.1)


def test_line_crossings_rule_inputs():
    path = figure_eight_path()
    # The figure eight crosses itself at ~the origin: a line through it meets both legs.
    crossings = path.line_crossings(np.array([0.05, 0.0]), np.array([0.0, 1.0]), 0.3)
    assert len(crossings) >= 2
    assert sorted(round(c.t, 3) for c in crossings) == [-0.051, 0.05]
    # max_distance bounds |t|: at x = 0.5 the arcs cross 0.45 m away from the axis.
    line = (np.array([0.5, 0.0]), np.array([0.0, 1.0]))
    assert path.line_crossings(*line, 0.3) == []
    assert len(path.line_crossings(*line)) == 2


def test_random_path_is_seeded_and_respects_knobs():
    a = random_path(np.random.default_rng(3), length=4.0, max_curvature=1.0, curvature_rate=2.0)
    b = random_path(np.random.default_rng(3), length=4.0, max_curvature=1.0, curvature_rate=2.0)
    c = random_path(np.random.default_rng(4), length=4.0, max_curvature=1.0, curvature_rate=2.0)
    assert np.array_equal(a.xy, b.xy) and not np.array_equal(a.xy, c.xy)
    assert a.length == pytest.approx(4.0)
    assert np.abs(a.kappa).max() <= 1.0 + 1e-9
    assert np.abs(np.diff(a.kappa) / a.spacing).max() <= 2.0 + 1e-6
    w = random_path(np.random.default_rng(0), line_width=(0.01, 0.03)).line_width
    assert 0.01 <= w <= 0.03


def test_make_path_specs_and_errors():
    assert make_path("line").name == "line"
    assert make_path(np.array([[0, 0], [1, 0], [2, 1]])).length > 2.0
    with pytest.raises(
        ValueError, match="unknown path 'spiral'; allowed: paper, paper_sharp, line"
    ):
        make_path("spiral")
    with pytest.raises(TypeError, match=r"unknown path_options \['radus'\].*radius"):
        make_path("circle", options={"radus": 1.0})
    with pytest.raises(ValueError, match=r"\(N, 2\) array"):
        make_path(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        Path.from_waypoints([[0, 0], [float("nan"), 1]])


def test_the_tape_laid_by_hand_deviates_by_its_rms_and_wiggles_between_its_wavelengths():
    from vpf_gym.paths import paper_path
    from vpf_gym.paths.laid import WAVELENGTHS, laid_by_hand

    design = paper_path(0.4)
    assert laid_by_hand(design, np.random.default_rng(0), 0.0) is design
    laid = laid_by_hand(design, np.random.default_rng(0), 0.002)
    again = laid_by_hand(design, np.random.default_rng(0), 0.002)
    other = laid_by_hand(design, np.random.default_rng(1), 0.002)
    assert np.array_equal(laid.xy, again.xy) and not np.array_equal(laid.xy, other.xy)
    assert laid.length == design.length
    # the lateral distance of the laid tape from the design: its rms is the deviation
    dist = [np.min(np.hypot(*(design.xy - xy).T)) for xy in laid.xy[::5]]
    assert np.sqrt(np.mean(np.square(dist))) == pytest.approx(0.002, rel=0.25)
    assert max(dist) < 0.01
    # the curvature's change has no wiggle shorter or longer than the band
    dc = laid.kappa - design.kappa
    spectrum = np.abs(np.fft.rfft(dc))
    wavelength = design.length / np.maximum(np.arange(len(spectrum)), 1e-9)
    inside = (wavelength >= WAVELENGTHS[0] * 0.95) & (wavelength <= WAVELENGTHS[1] * 1.05)
    assert spectrum[~inside].max() < 0.05 * spectrum[inside].max()
    with pytest.raises(ValueError, match=r"deviation must be in \[0, 0.05\] m"):
        laid_by_hand(design, np.random.default_rng(0), 0.1)


def test_the_env_lays_the_tape_anew_per_reset_and_its_truth_follows_the_laid_tape():
    import gymnasium as gym

    env = gym.make("VisualPathFollow-v1", obs_type="state", randomization={"tape_deviation": 0.002})
    env.reset(seed=0)
    scene = env.unwrapped.scene
    first = scene.path
    assert scene.design is not first and first.name == "paper"
    env.reset(seed=1)
    assert not np.array_equal(scene.path.xy, first.xy)
    env.reset(seed=0)
    assert np.array_equal(scene.path.xy, first.xy)
