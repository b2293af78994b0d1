import inspect
import math

import numpy as np
import pytest

from vpf_gym.paths import (
    C_PEAK_RANGE,
    CURVATURE_RATE_RANGE,
    SHAPE_CURVATURE_KNOTS,
    Path,
    circle_path,
    figure_eight_path,
    line_path,
    make_path,
    paper_family_path,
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
    # the env's paper path keeps release 0.2's scale whatever the paper experiment's fit
    from vpf_gym.paths.generators import ENV_CURVATURE_SCALE

    assert ENV_CURVATURE_SCALE == 0.4
    np.testing.assert_allclose(paper_path().kappa, 0.4 * sharp.kappa, atol=1e-12)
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


FAMILY_GRID = [(c, r) for c in (*C_PEAK_RANGE, 1.3) for r in (*CURVATURE_RATE_RANGE, 4.0)]


def _bends(path):
    """(sign, start s [m]) of each bend: each run of non-zero curvature."""
    on = np.abs(path.kappa) > 1e-12
    starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    return [(float(np.sign(path.kappa[i + 5])), float(path.s[i])) for i in starts]


@pytest.mark.parametrize(("c_peak", "rate"), FAMILY_GRID)
def test_paper_family_length_peak_and_rate(c_peak, rate):
    for seed in range(8):
        path = paper_family_path(c_peak, rate, seed)
        assert path.name == "paper_family"
        assert path.length == pytest.approx(5.5)  # 550 samples of 0.2 s at 0.05 m/s
        k, ds = path.kappa, path.spacing
        assert np.all(k[path.s <= 0.4] == 0.0) and np.all(k[path.s >= 5.1] == 0.0)
        # Every member reaches c_peak, over a plateau of at least 0.3 m, and no more.
        assert np.abs(k).max() == pytest.approx(c_peak, abs=1e-12)
        assert np.count_nonzero(np.abs(k) > c_peak - 1e-12) * ds >= 0.3 - 2 * ds
        # Every ramp is at the rate: the steepest |dc/ds| is the rate, never more.
        slope = np.abs(np.diff(k)) / np.diff(path.s)
        assert slope.max() <= rate * (1 + 1e-9)
        assert slope.max() >= rate * (1 - 1e-6)
        # Continuous curvature: no step larger than one ramp sample.
        assert np.abs(np.diff(k)).max() <= rate * ds * (1 + 1e-6)
        # "Variable curvature": bends of different sharpness.
        assert len({round(float(abs(c)), 6) for c in k if abs(c) > 0}) > 10


def test_paper_family_is_seeded_and_the_seed_picks_the_shape():
    a = paper_family_path(1.0, 4.0, seed=7)
    b = paper_family_path(1.0, 4.0, seed=7)
    c = paper_family_path(1.0, 4.0, seed=8)
    assert np.array_equal(a.xy, b.xy) and np.array_equal(a.kappa, b.kappa)
    assert not np.array_equal(a.kappa, c.kappa)
    # One seed, one sign pattern: the first bend turns the same way at every
    # (c_peak, rate), since the signs are the first draws of the seed's stream.
    for seed in range(10):
        firsts = {_bends(paper_family_path(cp, r, seed))[0][0] for cp, r in FAMILY_GRID}
        assert len(firsts) == 1
    # Over seeds, both signs and different bend positions occur.
    shapes = [_bends(paper_family_path(1.0, 4.0, seed)) for seed in range(10)]
    assert {b[0][0] for b in shapes} == {-1.0, 1.0}
    assert len({round(b[1][1], 3) for b in shapes}) == 10
    # Gentle ramps take length: fewer bends fit in the 5.5 m.
    many = np.mean([len(_bends(paper_family_path(1.1, 8.0, s))) for s in range(10)])
    few = np.mean([len(_bends(paper_family_path(1.1, 2.0, s))) for s in range(10)])
    assert few < many <= 6


def test_paper_family_keeps_clear_of_itself():
    for seed in range(10):
        path = paper_family_path(2.0, 8.0, seed)
        s, xy = path.s[::10], path.xy[::10]
        far = np.abs(s[:, None] - s[None, :]) >= 2.0
        dist = np.linalg.norm(xy[:, None] - xy[None, :], axis=-1)
        assert dist[far].min() >= 0.6


def test_paper_family_defaults_rest_on_the_papers_bounds():
    from vpf_gym.config import PAPER_BOUNDS, PAPER_VIEW_WINDOW, CameraConfig
    from vpf_gym.vision.camera import Camera

    H = Camera.from_config(CameraConfig()).H
    assert H == pytest.approx(0.25, abs=1e-3)
    # Below the geometric ceilings: a steady curve keeps theta_r = asin(H c) (eq 14)
    # within NC's |theta_r| <= 0.3 rad and within the calibrated view.
    assert C_PEAK_RANGE[1] < math.sin(PAPER_BOUNDS[1]) / H < math.sin(PAPER_VIEW_WINDOW[1]) / H
    assert C_PEAK_RANGE[0] <= inspect.signature(paper_family_path).parameters["c_peak"].default
    # At 0.05 m/s the equilibrium moves at H v rate, at most half NC's |u| <= 0.2 rad/s;
    # the fastest ramps reach the bound at 0.1 m/s.
    assert H * 0.05 * CURVATURE_RATE_RANGE[1] <= 0.2 / 2 + 1e-3
    assert H * 0.1 * CURVATURE_RATE_RANGE[1] == pytest.approx(0.2, abs=1e-3)
    # The fitted paper path lies inside both ranges.
    paper = paper_path()
    assert C_PEAK_RANGE[0] <= np.abs(paper.kappa).max() <= C_PEAK_RANGE[1]
    slope = np.abs(np.diff(paper.kappa)) / paper.spacing
    assert slope.max() <= CURVATURE_RATE_RANGE[1]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"c_peak": 0.0}, r"c_peak must be a number in \(0, 5\] 1/m, got 0.0"),
        ({"c_peak": -1.0}, "c_peak must be a number in"),
        ({"c_peak": float("nan")}, "c_peak must be a number in"),
        ({"c_peak": 6.0}, "c_peak must be a number in"),
        ({"c_peak": True}, "c_peak must be a number in"),
        ({"c_peak": "1"}, "c_peak must be a number in"),
        ({"curvature_rate": 0.0}, r"curvature_rate must be a number in \(0, 100\] 1/m\^2"),
        ({"curvature_rate": math.inf}, "curvature_rate must be a number in"),
        ({"seed": -1}, "seed must be an int >= 0, got -1"),
        ({"seed": 1.5}, "seed must be an int >= 0"),
        ({"seed": True}, "seed must be an int >= 0"),
        ({"bends": 0}, r"bends must be an int in \[1, 12\], got 0"),
        ({"bends": 13}, r"bends must be an int in \[1, 12\]"),
        (
            {"c_peak": 5.0, "curvature_rate": 1.0},
            r"needs 10.300 m.*use curvature_rate >= 2.273 1/m\^2 or a smaller c_peak",
        ),
    ],
)
def test_paper_family_bad_inputs_name_what_is_allowed(kwargs, match):
    with pytest.raises(ValueError, match=match):
        paper_family_path(**kwargs)


def test_paper_family_through_make_path_and_the_env():
    import gymnasium as gym

    import vpf_gym  # noqa: F401

    options = {"c_peak": 0.9, "curvature_rate": 3.0, "seed": 2}
    path = make_path("paper_family", np.random.default_rng(5), options)
    assert np.array_equal(path.kappa, paper_family_path(0.9, 3.0, 2).kappa)  # rng unused
    with pytest.raises(TypeError, match=r"unknown path_options \['c_max'\].*c_peak"):
        make_path("paper_family", options={"c_max": 1.0})
    env = gym.make(
        "VisualPathFollow-v1", obs_type="state", path="paper_family", path_options=options
    )
    try:
        env.reset(seed=0)
        assert np.array_equal(env.unwrapped.path.kappa, path.kappa)
        _, _, terminated, _, info = env.step(np.zeros(1, dtype=np.float32))
        assert not terminated and info["path_visible"]
    finally:
        env.close()


def test_knot_curvature_is_numpys_interp_bit_for_bit():
    # The compiled interpolation of a random path's knots (one per reset) against
    # np.interp: samples on knots, between them and beyond both ends.
    from vpf_gym.paths.geometry import _interp_ascending

    rng = np.random.default_rng(7)
    for trial in range(300):
        k = int(rng.integers(1, 30))
        xp = np.cumsum(rng.uniform(1e-3, 0.6, k)) - 0.3 * (trial % 2)
        fp = rng.normal(0.0, 2.0, k)
        x = np.sort(np.concatenate([rng.uniform(xp[0] - 0.5, xp[-1] + 0.5, 200), xp]))
        got, peak = _interp_ascending(x, xp, fp)
        want = np.interp(x, xp, fp)
        assert np.array_equal(got, want)
        assert peak == np.max(np.abs(want))


def test_path_queries_of_one_arc_length_equal_the_array_queries():
    path = random_path(np.random.default_rng(3))
    rng = np.random.default_rng(4)
    points = np.concatenate(
        [rng.uniform(-0.2, path.length + 0.2, 300), path.s[::97], [0.0, path.length]]
    )
    for s in points.tolist():
        assert np.array_equal(path.position(s), path.position(np.array([s]))[0])
    assert np.isnan(path.position(float("nan"))).all()


def test_random_path_is_the_loop_of_generator_uniform_draws():
    # random_path draws each uniform as low + (high - low) * random(), which is
    # Generator.uniform bit for bit: the same knots, the same curvature and the same
    # stream after them as the loop written with Generator.uniform.
    for seed in range(200):
        want = np.random.default_rng(seed)
        sk, ck, s, c = [0.0, 0.3], [0.0, 0.0], 0.3, 0.0
        while s < 5.0:
            c_new = float(want.uniform(-1.5, 1.5))
            s += max(abs(c_new - c) / 4.0, 1e-3)
            sk.append(s)
            s += float(want.uniform(0.2, 0.6))
            sk.append(s)
            ck += [c_new, c_new]
            c = c_new
        rng = np.random.default_rng(seed)
        path = random_path(rng)
        assert np.array_equal(path.kappa, np.interp(path.s, sk, ck))
        assert rng.random() == want.random()


@pytest.mark.parametrize("bounds", [(-1.5, 1.5), (0.2, 0.6), (-0.013, 0.4), (0.0, 0.0), (-0, 0)])
def test_scalar_uniform_draws_are_generator_uniform_bit_for_bit(bounds):
    from vpf_gym.draws import uniform

    mine, numpys = np.random.default_rng(11), np.random.default_rng(11)
    for _ in range(5000):
        assert uniform(mine, *bounds) == float(numpys.uniform(*bounds))
    assert mine.random() == numpys.random()  # the same place in the stream
