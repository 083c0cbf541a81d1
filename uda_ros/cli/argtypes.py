"""argparse types shared by the subcommands: each converts the text and checks it, with one message for both."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any


def checked(convert: Callable[[str], Any], valid: Callable[[Any], bool], expected: str) -> Callable[[str], Any]:
    """An argparse type: convert the text, then check it, with one message for both failures."""

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not valid(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


fraction = checked(float, lambda v: 0.0 <= v < 1.0, "a number in [0, 1)")
non_negative = checked(float, lambda v: v >= 0, "a number >= 0")
positive = checked(float, lambda v: v > 0, "a number > 0")
positive_int = checked(int, lambda v: v >= 1, "a positive integer")
non_negative_int = checked(int, lambda v: v >= 0, "an integer >= 0")


def parse_size(text: str) -> tuple[int, int]:
    """'320x240' -> (320, 240)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 320x240, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return w, h


def strategy_list(text: str) -> tuple[str, ...]:
    """'pt,mc,ir_3d' -> ("pt", "mc", "ir_3d"); AdaptConfig checks the names."""
    return tuple(s.strip() for s in text.split(",") if s.strip())
