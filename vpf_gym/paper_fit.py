"""The values fitted to the paper's Table 1, stored as package data in ``paper_fit.json``.

``benchmarks/fit_paper.py`` writes the file; the ``paper`` path (its curvature scale),
:class:`vpf_gym.experiments.paper_setup.PaperSetup` (vision noise, encoder window) and the
``paper_pc`` platform model (:mod:`vpf_gym.experiments.platform`) read it through
:func:`fitted_paper_values`, so nothing fitted is typed into the code by hand.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

FIT_FILE = "paper_fit.json"  # package data of vpf_gym


def fitted_paper_values() -> dict[str, Any]:
    """The fitted values: ``{"path": ..., "vision": ..., "robot": ..., "platform": ...}``."""
    try:
        text = resources.files("vpf_gym").joinpath(FIT_FILE).read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise FileNotFoundError(
            f"the package data file vpf_gym/{FIT_FILE} (written by benchmarks/fit_paper.py) "
            "is missing from this installation"
        ) from exc
    data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"vpf_gym/{FIT_FILE} must hold a JSON object, got {type(data).__name__}")
    return data
