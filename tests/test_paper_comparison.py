"""docs/paper_comparison.md: generated from the committed results, criteria that can fail."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import paper_comparison  # noqa: E402


def test_the_committed_comparison_is_what_the_committed_results_give(tmp_path: Path) -> None:
    out = tmp_path / "paper_comparison.md"
    subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "paper_comparison.py"), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    committed = (ROOT / "docs" / "paper_comparison.md").read_text(encoding="utf-8")
    assert out.read_text(encoding="utf-8") == committed, (
        "docs/paper_comparison.md is stale: rerun python benchmarks/paper_comparison.py"
    )


def _row(agent: str, speed: float, **values: Any) -> dict[str, Any]:
    row: dict[str, Any] = {
        "agent": agent,
        "speed": speed,
        "reference": "zero",
        "seeds": list(range(10)),
        "completion_rate": 1.0,
        "relaxation_share_median": 0.0,
        "violating_runs": 0,
        "Z_IAE_median": 1.0,
        "Z_IAE_iqr": [0.9, 1.1],
        "theta_IAE_median": 5.0,
        "theta_IAE_iqr": [4.5, 5.5],
    }
    row.update(values)
    return row


def _claims(**overrides: dict[str, Any]) -> list[bool]:
    rows = [
        _row(a, v, **overrides.get(f"{a}{v:g}", {}))
        for v in (0.05, 0.1, 0.2)
        for a in ("NC", "SC", "FC")
    ]
    return paper_comparison.claims_section(rows, runs=[])[1]


def test_the_claims_agree_only_where_the_numbers_do() -> None:
    # identical controllers, nothing violated: every claim but the trend disagrees (the
    # same errors at 0.05 and 0.2 m/s: 1.0 >= 0.6)
    assert _claims() == [False] * 6 + [True]
    agreeing = {
        "FC0.1": {"relaxation_share_median": 0.1, "Z_IAE_median": 0.7, "violating_runs": 2},
        "FC0.2": {"relaxation_share_median": 0.2, "theta_IAE_median": 3.0, "Z_IAE_median": 0.7},
        "NC0.1": {"violating_runs": 8},
        "SC0.1": {"violating_runs": 6},
        "FC0.05": {"Z_IAE_median": 1.0},
    }
    verdicts = _claims(**agreeing)
    # relaxation and apart from NC at 0.1 and 0.2, the violations at 0.1, the trend
    # (0.7 >= 0.6); no run lost the path, so no frames dropped before a loss
    assert verdicts == [True, True, True, True, True, False, True]
    # FC violating as often as SC: the 0.1 m/s claim fails
    agreeing["FC0.1"] = {**agreeing["FC0.1"], "violating_runs": 6}
    assert _claims(**agreeing)[4] is False


@pytest.mark.parametrize(("trend", "ok"), [(0.59, False), (0.6, True), (1.12, True)])
def test_the_speed_trend_criterion(trend: float, ok: bool) -> None:
    assert _claims(**{"FC0.2": {"Z_IAE_median": trend}})[-1] is ok
