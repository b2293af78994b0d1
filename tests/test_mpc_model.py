"""The error model (eqs 9-15, 30, 40-42) against exact geometry and the simulator."""

from __future__ import annotations

import math

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401 - registers the env
from vpf_gym.mpc_agents import model as m

H = 0.25  # [m]
TS = 0.2  # [s]


# ---------------------------------------------------------------- exact kinematics
def circle_features(pose: np.ndarray, radius: float) -> tuple[float, float]:
    """(Z, theta_r) of a robot at ``pose`` for a CCW circle of ``radius`` about 0.

    P_r is the crossing of the horizon line P + H x_R + t y_R with the circle closest
    to the robot axis (smallest |t|); Z = -t (eq 4); theta_r = heading - tangent.
    """
    x, y, psi = pose
    xr = np.array([math.cos(psi), math.sin(psi)])
    yr = np.array([-xr[1], xr[0]])
    q = np.array([x, y]) + H * xr
    # |q + t yr|^2 = R^2  ->  t^2 + 2 (q.yr) t + |q|^2 - R^2 = 0
    b, cc = q @ yr, q @ q - radius**2
    disc = b * b - cc
    assert disc > 0, "horizon line misses the circle"
    roots = (-b - math.sqrt(disc), -b + math.sqrt(disc))
    t = min(roots, key=abs)
    pr = q + t * yr
    tangent = math.atan2(pr[1], pr[0]) + math.pi / 2
    th = (psi - tangent + math.pi) % (2 * math.pi) - math.pi
    return -t, th


def pose_for(z: float, th: float, radius: float) -> np.ndarray:
    """A robot pose whose (Z, theta_r) on the circle are (z, th) (eq 4 solved for P)."""
    phi = 0.3  # P_r at polar angle phi
    pr = radius * np.array([math.cos(phi), math.sin(phi)])
    psi = phi + math.pi / 2 + th
    xr = np.array([math.cos(psi), math.sin(psi)])
    yr = np.array([-xr[1], xr[0]])
    p = pr - H * xr + z * yr
    return np.array([p[0], p[1], psi])


def unicycle(pose: np.ndarray, v: float, omega_fn, dt: float, n: int = 400) -> np.ndarray:
    """Integrate eq 1 with RK4 and a fine step; ``omega_fn(pose)`` [rad/s]."""

    def f(s: np.ndarray) -> np.ndarray:
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), omega_fn(s)])

    h = dt / n
    s = pose.astype(float)
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + h / 2 * k1)
        k3 = f(s + h / 2 * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


CASES = [
    (0.0, 0.0, 0.1, 0.3),
    (0.03, -0.2, 0.05, 0.1),
    (-0.04, 0.25, 0.2, -0.15),
    (0.08, 0.6, 0.1, 0.0),
    (-0.09, -0.7, 0.2, 0.2),
]


@pytest.mark.parametrize("radius", [0.5, 1.5])
@pytest.mark.parametrize(("z", "th", "v", "u"), CASES)
def test_u_hold_matches_exact_kinematics(
    radius: float, z: float, th: float, v: float, u: float
) -> None:
    """Eq 15 with u held: the robot steered by eq 40 from the true geometry."""
    c = 1.0 / radius
    pose = pose_for(z, th, radius)
    assert np.allclose(circle_features(pose, radius), (z, th), atol=1e-12)

    def omega(s: np.ndarray) -> float:
        zz, tt = circle_features(s, radius)
        return m.omega_from_u(u, zz, tt, c, v)

    end = unicycle(pose, v, omega, TS)
    expected = np.array(circle_features(end, radius))
    got = m.ErrorModel(TS, n_sub=2, hold="u").step(np.array([z, th]), u, c, v, H)
    assert got[1] == pytest.approx(th + u * TS, abs=1e-12)  # theta_r_dot = u exactly
    np.testing.assert_allclose(got, expected, atol=2e-6)


@pytest.mark.parametrize("radius", [0.5, 1.5])
@pytest.mark.parametrize(("z", "th", "v", "u"), CASES)
def test_omega_hold_matches_exact_kinematics(
    radius: float, z: float, th: float, v: float, u: float
) -> None:
    """Eqs 9-10 with omega held (what the robot executes) against an exact arc."""
    c = 1.0 / radius
    om = m.omega_from_u(u, z, th, c, v)
    end = unicycle(pose_for(z, th, radius), v, lambda s: om, TS)
    expected = np.array(circle_features(end, radius))
    got = m.ErrorModel(TS, n_sub=2, hold="omega").step(np.array([z, th]), u, c, v, H)
    np.testing.assert_allclose(got, expected, atol=2e-6)


def test_sign_conventions_on_a_straight_path() -> None:
    """Path on the right (Z > 0), robot turning right (omega < 0) reduces Z (eq 9)."""
    assert m.z_dot(-0.5, 0.05, 0.0, 0.1, H) < 0
    # Heading left of the path (theta_r > 0 means the tangent points right) grows Z.
    assert m.z_dot(0.0, 0.0, 0.2, 0.1, H) > 0
    # On a left curve (c > 0) going straight, theta_r grows: the path turns away left.
    assert m.u_from_omega(0.0, 0.0, 0.0, 1.0, 0.1) < 0


def test_eq40_inverts_eq10() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        z, th, c, v, u = rng.uniform([-0.1, -0.8, -3, 0, -2], [0.1, 0.8, 3, 0.3, 2])
        om = m.omega_from_u(u, z, th, c, v)
        assert m.u_from_omega(om, z, th, c, v) == pytest.approx(u, abs=1e-12)


@pytest.mark.parametrize("z", [-0.05, 0.0, 0.07])
@pytest.mark.parametrize("c", [-1.5, 0.8, 2.0])
def test_equilibrium_is_minus_asin_hc(z: float, c: float) -> None:
    """Derived from eqs 9-10: theta_r = -asin(H c) for any Z (eq 14 prints +asin)."""
    th = float(m.equilibrium_theta_r(c, H))
    assert th == pytest.approx(-math.asin(H * c))
    rhs = m.error_rhs(np.array([z, th]), 0.0, c, 0.1, H)
    np.testing.assert_allclose(rhs, 0.0, atol=1e-14)
    # The corrected eq 12: omega = c v / (cos theta_r - c Z).
    assert m.omega_from_u(0.0, z, th, c, 0.1) == pytest.approx(c * 0.1 / (math.cos(th) - c * z))
    # The printed sign is not an equilibrium.
    assert abs(m.error_rhs(np.array([z, -th]), 0.0, c, 0.1, H)[0]) > 1e-4


def test_terminal_omega_is_eq30() -> None:
    z, th, c, v, a = 0.02, -0.1, 1.2, 0.1, 2.0
    expected = (c * v - a * th * math.cos(th)) / (math.cos(th) - c * z)
    assert m.terminal_omega(z, th, c, v, a) == pytest.approx(expected)


def test_casadi_and_numpy_agree() -> None:
    rng = np.random.default_rng(0)
    for hold in ("u", "omega"):
        mod = m.ErrorModel(0.2, 3, hold)
        f = mod.casadi_function()
        for _ in range(20):
            x = rng.uniform([-0.1, -0.8], [0.1, 0.8])
            u, c, v = rng.uniform([-1, -3, 0], [1, 3, 0.3])
            got = np.array(f(x, u, c, v, H)).ravel()
            np.testing.assert_allclose(got, mod.step(x, u, c, v, H), rtol=1e-12, atol=1e-14)
        assert isinstance(mod.casadi_step(ca.SX.sym("x", 2), 0.1, 0.2, 0.1, H), ca.SX)


def test_model_validation() -> None:
    with pytest.raises(ValueError, match="hold"):
        m.ErrorModel(hold="x")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_sub"):
        m.ErrorModel(n_sub=0)
    with pytest.raises(ValueError, match="dt"):
        m.ErrorModel(dt=-1.0)


@pytest.mark.parametrize(
    ("path", "action", "heading"),
    [("line", 0.0, 0.05), ("line", 0.04, 0.05), ("circle", 0.09, -0.4), ("paper", 0.02, 0.05)],
)
def test_model_matches_simulator_ground_truth(path: str, action: float, heading: float) -> None:
    """Finite differences of the env's ground truth (Z, theta_r) obey eqs 9-10.

    The simulated robot has motors and an inner PID loop, so its speeds are taken from
    its encoders (info v, omega); a constant command keeps them steady over a step.
    Ideal encoders: 1 degree tacho counts would make the measured speeds dither.
    """
    env = gym.make(
        "VisualPathFollow-v1",
        robot={"encoder_resolution": 0.0},
        obs_type="features",
        path=path,
        speed=0.1,
        start_offset=0.02,
        start_heading=heading,
    )
    _, info = env.reset(seed=0)
    hist = []
    for _ in range(10):
        _, _, term, _, info = env.step(np.array([action], dtype=np.float32))
        assert not term
        hist.append(info)
    env.close()
    for k in range(5, 9):  # after the wheel transients
        prev, cur, nxt = hist[k - 1], hist[k], hist[k + 1]
        dz = (nxt["Z"] - prev["Z"]) / (2 * TS)
        dth = (nxt["theta_r"] - prev["theta_r"]) / (2 * TS)
        x = np.array([cur["Z"], cur["theta_r"]])
        rhs = m.kinematic_rhs(x, cur["omega"], cur["curvature"], cur["v"], env.unwrapped.camera.H)
        assert dz == pytest.approx(rhs[0], abs=2e-3)
        assert dth == pytest.approx(rhs[1], abs=1e-2)
        # and one step of the discrete model from the previous sample
        u = m.u_from_omega(cur["omega"], cur["Z"], cur["theta_r"], cur["curvature"], cur["v"])
        step = m.ErrorModel(TS, 4, "omega").step(
            x, u, cur["curvature"], cur["v"], env.unwrapped.camera.H
        )
        assert step[0] == pytest.approx(nxt["Z"], abs=1e-3)
        assert step[1] == pytest.approx(nxt["theta_r"], abs=5e-3)
