"""NC, SC and FC: solver agreement, eq 27, FC's relaxation, fallback, compile cache."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from vpf_gym.mpc_agents import codegen, nmpc
from vpf_gym.mpc_agents.model import ErrorModel, equilibrium_theta_r
from vpf_gym.mpc_agents.nmpc import NMPCConfig, NMPCController, make_controller

H, V = 0.25, 0.1  # [m], [m/s]


@pytest.fixture(scope="module")
def controllers() -> dict[str, NMPCController]:
    """One compiled SQP and one IPOPT controller per variant (built once)."""
    out = {}
    for var in ("NC", "SC", "FC"):
        out[var] = make_controller(var)
        out[var + "-ipopt"] = make_controller(var, solver="ipopt")
    return out


def random_states(
    n: int, seed: int, z: float = 0.05, th: float = 0.3, c: float = 1.2
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([-z, -th, -c], [z, th, c], size=(n, 3))


@pytest.mark.parametrize("variant", ["NC", "FC"])
def test_sqp_agrees_with_ipopt(controllers: dict[str, NMPCController], variant: str) -> None:
    sqp, ipopt = controllers[variant], controllers[variant + "-ipopt"]
    compared = 0
    for z, th, c in random_states(60, seed=1):
        sqp.reset()
        ipopt.reset()
        ref = ipopt.solve([z, th], c, V, H)
        if not ref.success:  # infeasible for the reference too: nothing to compare
            continue
        got = sqp.solve([z, th], c, V, H)
        assert got.success, got.status
        np.testing.assert_allclose(got.u_plan, ref.u_plan, atol=1e-4)
        assert got.cost == pytest.approx(ref.cost, abs=1e-6)
        compared += 1
    assert compared >= 40


def test_sc_agrees_with_ipopt_on_most_states(controllers: dict[str, NMPCController]) -> None:
    """SC's terminal region is a union of branches (nonconvex): local solvers may pick
    different local optima, so agreement is required on 95 % of feasible states."""
    sqp, ipopt = controllers["SC"], controllers["SC-ipopt"]
    agree = total = 0
    for z, th, c in random_states(80, seed=2):
        sqp.reset()
        ipopt.reset()
        ref = ipopt.solve([z, th], c, V, H)
        if not ref.success:
            continue
        got = sqp.solve([z, th], c, V, H)
        total += 1
        agree += bool(got.success and np.max(np.abs(got.u_plan - ref.u_plan)) < 1e-4)
    assert total >= 50
    assert agree >= 0.95 * total


def test_sc_solution_satisfies_terminal_region(controllers: dict[str, NMPCController]) -> None:
    sqp = controllers["SC"]
    cfg = sqp.config
    model = ErrorModel(cfg.dt, cfg.n_sub, cfg.hold)
    checked = 0
    for z, th, c in random_states(30, seed=3):
        sqp.reset()
        rep = sqp.solve([z, th], c, V, H)
        if not rep.success:
            continue
        xs = model.rollout(np.array([z, th]), rep.u_plan, c, V, H)
        zt, tt = xs[-1]
        assert abs(tt) >= abs(zt) - 1e-7  # eq 28
        om = (c * V - cfg.alpha * tt * math.cos(tt)) / (math.cos(tt) - c * zt)  # eq 30
        assert zt * (om * H + (om * zt + V) * math.tan(tt)) <= 1e-7  # eq 29
        assert abs(om) <= cfg.omega_max + 1e-7  # eq 31
        assert np.all(np.abs(xs[1:]) <= np.array(cfg.x_max) + 1e-7)
        assert np.all(np.abs(rep.u_plan) <= cfg.u_max + 1e-7)
        checked += 1
    assert checked >= 10


def test_sc_rejects_weights_violating_eq27() -> None:
    NMPCConfig(variant="SC")  # the paper's weights satisfy it: 2*100 - 1 - 0.2*4 >= 10
    with pytest.raises(ValueError, match="eq 27"):
        NMPCConfig(variant="SC", p=(100.0, 5.0))
    with pytest.raises(ValueError, match="eq 27"):
        NMPCConfig(variant="SC", alpha=500.0)
    NMPCConfig(variant="NC", p=(100.0, 5.0))  # only SC needs it


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="variant"):
        NMPCConfig(variant="XC")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="control_horizon"):
        NMPCConfig(horizon=3, control_horizon=4)
    with pytest.raises(ValueError, match="reference"):
        NMPCConfig(reference="one")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="q"):
        NMPCConfig(q=(1.0, -1.0))
    with pytest.raises(ValueError, match="x_max"):
        NMPCConfig(variant="FC", x_max=(0.2, 0.3))


def test_fc_bounds_stay_within_fov(controllers: dict[str, NMPCController]) -> None:
    fc = controllers["FC"]
    cfg = fc.config
    rng = np.random.default_rng(4)
    relaxed = 0
    for _ in range(300):
        z, th, c = rng.uniform([-0.15, -1.0, -4.0], [0.15, 1.0, 4.0])
        rep = fc.solve([z, th], c, rng.choice([0.05, 0.1, 0.2]), H)
        assert np.all(rep.x_bound <= np.array(cfg.fov) + 1e-12)
        assert np.all(rep.x_bound >= np.array(cfg.x_max) - 1e-12)
        # eq 38: the bound covers the current error plus the tolerance, up to the FOV
        want = np.minimum(np.maximum(np.abs([z, th]) + cfg.x_tol, cfg.x_max), cfg.fov)
        assert np.all(rep.x_bound >= want - 1e-12) or rep.second_stage
        relaxed += bool(np.any(rep.relaxation > 0))
    assert relaxed > 50  # the relaxation is actually exercised


def test_fc_never_infeasible_over_10000_states(controllers: dict[str, NMPCController]) -> None:
    """States anywhere in the field of view, curvatures up to the paper path's 2 1/m and
    beyond, three speeds; warm starts carried over like a (jumpy) closed loop."""
    fc = controllers["FC"]
    rng = np.random.default_rng(5)
    before = fc.counters.failures
    rescues = fc.counters.ipopt_rescue
    n = 10_000
    zs = rng.uniform(-0.1, 0.1, n)
    ths = rng.uniform(-0.8, 0.8, n)
    cs = rng.uniform(-3.0, 3.0, n)
    vs = rng.choice([0.05, 0.1, 0.2], n)
    resets = rng.random(n) < 0.1
    failures = []
    for i in range(n):
        if resets[i]:
            fc.reset()
        rep = fc.solve([zs[i], ths[i]], cs[i], vs[i], H)
        if not rep.success:
            failures.append((zs[i], ths[i], cs[i], vs[i], rep.status))
    assert not failures, f"{len(failures)} infeasible, e.g. {failures[:3]}"
    assert fc.counters.failures == before
    assert fc.counters.ipopt_rescue - rescues < 10  # the SQP does (nearly) all the work


def test_nc_infeasibility_is_data_not_a_crash(controllers: dict[str, NMPCController]) -> None:
    """|Z| = 0.09 m cannot return below 0.05 m in one sample at |u| <= 0.2 rad/s."""
    nc = controllers["NC"]
    nc.reset()
    before = nc.counters.as_dict()
    rep = nc.solve([0.09, 0.0], 0.0, V, H)
    assert not rep.success
    assert rep.fallback == "terminal_law"
    assert abs(rep.u) <= nc.config.u_max
    after = nc.counters.as_dict()
    assert after["failures"] == before["failures"] + 1
    assert after["fallback"] == before["fallback"] + 1


def test_forced_solver_failure_uses_shifted_plan_then_fallback() -> None:
    ctl = make_controller("NC")
    good = ctl.solve([0.01, 0.05], 0.5, V, H)
    assert good.success and good.fallback is None

    def broken() -> int:
        raise RuntimeError("solver exploded")

    ctl._step = broken  # type: ignore[method-assign,assignment]
    r1 = ctl.solve([0.01, 0.05], 0.5, V, H)
    assert not r1.success and r1.fallback == "shifted"
    assert r1.u == pytest.approx(good.u_plan[1])
    r2 = ctl.solve([0.01, 0.05], 0.5, V, H)
    assert r2.fallback == "shifted" and r2.u == pytest.approx(good.u_plan[2])
    r3 = ctl.solve([0.01, 0.05], 0.5, V, H)
    assert r3.fallback == "terminal_law"
    assert r3.u == pytest.approx(-ctl.config.alpha * 0.05)
    assert ctl.counters.exceptions == 3
    assert ctl.counters.failures == 3
    assert ctl.counters.shifted == 2
    assert ctl.counters.fallback == 1
    # non-finite input: no exception either
    r4 = ctl.solve([math.nan, 0.0], 0.0, V, H)
    assert not r4.success and math.isfinite(r4.omega)


def test_omega_is_eq40_then_eq41(controllers: dict[str, NMPCController]) -> None:
    fc = controllers["FC"]
    fc.reset()
    z, th, c = 0.09, 0.7, 1.5
    rep = fc.solve([z, th], c, 0.2, H)
    om = (rep.u * math.cos(th) + c * 0.2) / (math.cos(th) - c * z)
    assert rep.omega_raw == pytest.approx(om, rel=1e-9)
    assert rep.omega == pytest.approx(float(np.clip(om, -2.0, 2.0)))


def test_compiled_and_uncompiled_agree(controllers: dict[str, NMPCController]) -> None:
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler")
    comp = controllers["FC"]
    interp = make_controller("FC", compile=False)
    assert comp.backend == "sqp-compiled" and interp.backend == "sqp"
    comp.reset()
    for z, th, c in random_states(20, seed=6):
        a = comp.solve([z, th], c, V, H)
        b = interp.solve([z, th], c, V, H)
        np.testing.assert_allclose(a.u_plan, b.u_plan, atol=1e-9)
        assert a.iterations == b.iterations
        assert a.success == b.success


def test_no_compiler_falls_back_and_warns_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    monkeypatch.setattr(nmpc, "_warned_no_compiler", False)
    monkeypatch.delenv("CC", raising=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctl = make_controller("NC")
        make_controller("FC")  # a second controller in the same process: no repeat
        make_controller("SC", compile=False)  # uncompiled on request: nothing to say
    assert ctl.backend == "sqp"
    assert ctl.solve([0.01, 0.0], 0.0, V, H).success
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert messages == [
        "no C compiler found (cc/gcc/clang); NMPC runs CasADi's uncompiled solver, about 2x "
        "slower; install a C compiler (e.g. apt-get install gcc) to compile it"
    ]


def test_no_compiler_warning_names_a_missing_cc(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "no-such-compiler-vpf")
    monkeypatch.setattr(nmpc, "_warned_no_compiler", False)
    assert codegen.find_compiler() is None  # $CC is not silently replaced by gcc
    with pytest.warns(RuntimeWarning, match=r"no C compiler found \(\$CC='no-such-compiler-vpf'\)"):
        assert make_controller("NC", horizon=4, control_horizon=2).backend == "sqp"


def test_find_compiler_tries_gcc_cc_clang(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CC", raising=False)
    found = {"cc": "/usr/bin/cc", "clang": "/usr/bin/clang"}
    monkeypatch.setattr(codegen.shutil, "which", found.get)
    assert codegen.find_compiler() == "/usr/bin/cc"
    monkeypatch.setattr(codegen.shutil, "which", {"clang": "/opt/clang"}.get)
    assert codegen.find_compiler() == "/opt/clang"


def test_nothing_is_printed(capfd: pytest.CaptureFixture[str]) -> None:
    for solver, compile_ in (("sqp", None), ("sqp", False), ("ipopt", False)):
        ctl = make_controller("SC", solver=solver, compile=compile_)
        ctl.solve([0.02, 0.1], 1.0, V, H)
        ctl.solve([0.09, 0.0], 3.0, V, H)  # infeasible
    out, err = capfd.readouterr()
    assert out == "" and err == ""


_BUILD = """
import sys
from vpf_gym.mpc_agents.nmpc import make_controller
ctl = make_controller("NC", horizon=4, control_horizon=2)
assert ctl.backend == "sqp-compiled", ctl.backend
print(ctl.solve([0.01, 0.02], 0.3, 0.1, 0.25).u)
"""


def test_cache_is_keyed_and_safe_under_concurrent_builds(tmp_path: Path) -> None:
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler")
    env = {**os.environ, codegen.CACHE_ENV: str(tmp_path)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _BUILD],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    assert outs[0][0] == outs[1][0]
    libs = sorted((tmp_path / "nmpc").glob("*.so"))
    assert len(libs) == 1, libs  # one key, no temporary files left behind
    assert not list((tmp_path / "nmpc").glob(".*"))
    stamp = libs[0].stat().st_mtime_ns
    subprocess.run([sys.executable, "-c", _BUILD], env=env, check=True, capture_output=True)
    assert libs[0].stat().st_mtime_ns == stamp  # reused, not rebuilt


def closed_loop(reference: str, c: float, steps: int = 200) -> np.ndarray:
    """Drive the NumPy model with FC on a constant curve; returns the final state."""
    ctl = make_controller("FC", reference=reference)
    model = ErrorModel(0.2, 8, "omega")
    x = np.array([0.02, 0.0])
    for _ in range(steps):
        rep = ctl.solve(x, c, V, H)
        x = model.step(x, rep.u, c, V, H)
    return x


def test_equilibrium_reference_settles_on_minus_asin_hc() -> None:
    c = 1.0
    x_eq = closed_loop("equilibrium", c)
    assert x_eq[1] == pytest.approx(float(equilibrium_theta_r(c, H)), abs=1e-3)
    assert abs(x_eq[0]) < 1e-3
    # The paper's stage cost pulls theta_r towards 0, but on a curve theta_r must sit at
    # the equilibrium anyway; the compromise costs a large steady lateral offset Z.
    x_zero = closed_loop("zero", c)
    assert x_zero[1] == pytest.approx(float(equilibrium_theta_r(c, H)), abs=1e-2)
    assert x_zero[0] > 0.05


def test_paper_failure_mode_holds_the_input_at_the_bound_of_u() -> None:
    # On a curve far beyond sin(0.3)/H the hard bounds have no solution: NC fails. With
    # on_failure="saturate" (section 3.2) the input sits at +-u_max, never in between.
    ctl = NMPCController(NMPCConfig(variant="NC", on_failure="saturate"))
    rep = ctl.solve((0.06, -0.35), 3.0, 0.2, 0.25)
    assert not rep.success and rep.fallback == "saturated"
    assert abs(rep.u) == pytest.approx(ctl.config.u_max)
    assert ctl.counters.saturated == 1
    assert rep.stages >= 1


def test_stages_count_the_nlp_solves_of_one_call() -> None:
    nc = NMPCController(NMPCConfig(variant="NC"))
    assert nc.solve((0.0, 0.0), 0.0, 0.1, 0.25).stages == 1
    # At the corner of the field of view FC's first stage fails and the second restarts.
    fc = NMPCController(NMPCConfig(variant="FC"))
    rep = fc.solve((0.095, 0.75), 4.0, 0.2, 0.25)
    assert rep.success and rep.second_stage and rep.stages >= 2
    # SC tries all four terminal-region branches before giving up.
    sc = NMPCController(NMPCConfig(variant="SC"))
    rep = sc.solve((0.04, -0.2), 1.0, 0.2, 0.25)
    assert not rep.success and rep.stages == 4


def test_on_failure_is_validated() -> None:
    with pytest.raises(ValueError, match="on_failure"):
        NMPCConfig(on_failure="hold")
