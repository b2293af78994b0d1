"""benchmarks/fit_paper.py: how the fit labels each unknown from J around the fitted point."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import fit_paper  # noqa: E402

GRID = [1, 2, 3, 4]


def _report(js: dict[int, float], recheck_j: float | None = None) -> dict[str, Any]:
    """A fit of one unknown ``u`` kept at 2, with J = ``js[value]`` along its grid."""
    candidates = [{"values": {"u": v}, "J": j} for v, j in js.items()]
    report: dict[str, Any] = {
        "grids": {"u": GRID},
        "best": {"values": {"u": 2}, "J": js[2]},
        "candidates": candidates,
        "min_gain": 0.01,
    }
    if recheck_j is not None:
        report["recheck"] = {"J": recheck_j}
    return report


def test_a_minimum_that_rises_on_both_sides_is_fitted() -> None:
    assert fit_paper.identification(_report({1: 0.5, 2: 0.3, 3: 0.4}), "u", 0.01) == "fitted"


def test_a_rise_below_the_min_gain_or_the_seed_noise_is_unidentified() -> None:
    flat = fit_paper.identification(_report({1: 0.5, 2: 0.3, 3: 0.305}), "u", 0.01)
    assert flat.startswith("unidentified: J within the min-gain")
    noisy = _report({1: 0.5, 2: 0.3, 3: 0.35}, recheck_j=0.4)  # seed noise 0.1
    assert fit_paper.identification(noisy, "u", 0.01).startswith(
        "unidentified: J within the seed noise"
    )


def test_a_neighbour_with_a_clearly_lower_j_is_not_a_minimum() -> None:
    label = fit_paper.identification(_report({1: 0.5, 2: 0.3, 3: 0.2}), "u", 0.01)
    assert label.startswith("not a minimum")


def test_the_profile_prefers_the_pass_through_the_fitted_point() -> None:
    """Two unknowns: ``u``'s pass was run with w = 0 before w moved to 1; once its
    neighbours are run at w = 1 the profile (and so the label) is the final point's."""
    early = [{"values": {"u": u, "w": 0}, "J": j} for u, j in ((1, 0.9), (2, 0.5), (3, 0.8))]
    final = [{"values": {"u": 2, "w": w}, "J": j} for w, j in ((0, 0.5), (1, 0.3))]
    report: dict[str, Any] = {
        "grids": {"u": GRID, "w": [0, 1]},
        "best": {"values": {"u": 2, "w": 1}, "J": 0.3},
        "candidates": early + final,
        "min_gain": 0.01,
    }
    js, is_final = fit_paper.profile(report, "u")
    assert (js[:3], is_final) == ([0.9, 0.5, 0.8], False)
    assert fit_paper.identification(report, "u", 0.01).endswith(
        "(J along it in the pass that set it)"
    )
    report["candidates"] += [
        {"values": {"u": u, "w": 1}, "J": j} for u, j in ((1, 0.295), (3, 0.6))
    ]
    js, is_final = fit_paper.profile(report, "u")
    assert (js[:3], is_final) == ([0.295, 0.3, 0.6], True)
    assert fit_paper.identification(report, "u", 0.01).startswith(
        "unidentified: J within the min-gain"
    )


def test_neighbours_runs_only_the_missing_neighbours_of_the_fitted_point(
    tmp_path: Path, monkeypatch: Any
) -> None:
    """``--neighbours``: each unknown's grid neighbours at the fitted values, once, not
    the point itself nor what the search already ran; the fitted values stay."""
    grids = {"u": [1, 2, 3], "w": [0, 1]}
    monkeypatch.setattr(fit_paper, "GRIDS", grids)
    run: list[dict[str, Any]] = []

    def evaluate(values: dict[str, Any], seeds: list[int], workers: Any) -> dict[str, Any]:
        run.append(dict(values))
        return {"values": dict(values), "J": 1.0, "seeds": seeds}

    monkeypatch.setattr(fit_paper, "evaluate", evaluate)
    monkeypatch.setattr(fit_paper, "fit_markdown", lambda report: "")
    best = {"values": {"u": 2, "w": 1}, "J": 0.3}
    searched = [{"values": {"u": 2, "w": w}, "J": 0.5 - 0.2 * w} for w in (0, 1)]  # w's pass
    report = {"grids": grids, "best": best, "candidates": searched, "seeds": [0], "elapsed_s": 0}
    (tmp_path / "fit.json").write_text(json.dumps(report), encoding="utf-8")
    fit_paper.neighbours(str(tmp_path), workers=1)
    assert run == [{"u": 1, "w": 1}, {"u": 3, "w": 1}]
    written = json.loads((tmp_path / "fit.json").read_text(encoding="utf-8"))
    assert written["neighbours"] and written["best"] == best and len(written["candidates"]) == 4
