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


def non_negative_int(text: str) -> int:
    """An integer >= 0 (a reset seed)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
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


def int_ranges(text: str) -> list[int]:
    """``"0,1,5-7"`` -> ``[0, 1, 5, 6, 7]``: comma-separated integers and inclusive
    ranges ``a-b`` (a <= b), in the order given."""
    out: list[int] = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        first, dash, last = item.partition("-")
        try:
            if not dash:
                out.append(int(item))
                continue
            lo, hi = int(first), int(last)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected integers or ranges a-b separated by commas, got {item!r}"
            ) from None
        if lo > hi:
            raise argparse.ArgumentTypeError(f"range {item!r} is empty (a-b needs a <= b)")
        out.extend(range(lo, hi + 1))
    if not out:
        raise argparse.ArgumentTypeError(f"no integers in {text!r}")
    return out


def check_speeds(speeds: float | list[float]) -> None:
    """Raise ``ValueError`` unless every speed [m/s] is within the robot's limit.

    The one message for every speed the robot cannot drive, the same as the env's
    (``TaskConfig.speed must be in (0, robot.v_max = 0.3] m/s``), before anything runs;
    argparse's types already rejected speeds <= 0.
    """
    from vpf_gym.config import RobotConfig

    v_max = RobotConfig().v_max
    for v in [speeds] if isinstance(speeds, (int, float)) else speeds:
        if not 0 < v <= v_max:
            raise ValueError(
                f"TaskConfig.speed must be in (0, robot.v_max = {v_max:g}] m/s, got {v:g}"
            )


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults in the help (but no "default: None"; lists as typed on the command line,
    ``0.05,0.1,0.2``), the exit-code epilog as written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.help is None:
            return action.help
        if isinstance(action.default, (list, tuple)):
            shown = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in action.default)
            return f"{action.help} (default: {shown.replace('%', '%%')})"
        return super()._get_help_string(action)
