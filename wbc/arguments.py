"""The argument types of wbc's command lines (``wbc``, ``wbc sweep``, ``wbc serve``): each parses one option's
text, or raises :class:`argparse.ArgumentTypeError` saying what is wrong and what would be valid (argparse prints
it after the option's name and exits with code 2)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def positive(unit: str = "") -> Callable[[str], float]:
    """A finite number > 0, in ``unit`` (named in the messages)."""
    of = f" of {unit}" if unit else ""
    after = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number{of}, got {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0{after}, got {text}")
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number{of} > 0, got {text}")
        return value

    return parse


def whole(low: int = 1, high: int | None = None, meaning: str = "") -> Callable[[str], int]:
    """A whole number in ``[low, high]`` (``high`` None: no upper end); ``meaning`` says what the range is."""
    why = f" ({meaning})" if meaning else ""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            span = f" {low}-{high}" if high is not None else ""
            raise argparse.ArgumentTypeError(f"must be a whole number{span}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            span = f"{low}-{high}" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"must be {span}{why}, got {value}")
        return value

    return parse
