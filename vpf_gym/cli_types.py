"""Argument types of the ``vpf-gym`` subcommands: checked numbers and comma lists.

Each raises ``argparse.ArgumentTypeError`` naming the allowed range, so argparse prints
one line (``argument --speed: must be a number > 0, got -1``) instead of a traceback.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def comma_list(kind: Callable[[str], T]) -> Callable[[str], list[T]]:
    """``"a,b,c"`` -> ``[kind("a"), kind("b"), kind("c")]`` (empty items skipped)."""
    return lambda text: [kind(x) for x in text.split(",") if x]


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = float(text)
    if not value > 0 or math.isinf(value):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = float(text)
    if not value >= 0 or math.isinf(value):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value
