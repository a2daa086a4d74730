"""Argument types of the command line: finite numbers in a range, limits that may be inf."""

from __future__ import annotations

import argparse
import math

__all__ = ["POSITIVE", "NON_NEGATIVE", "POSITIVE_INT", "NON_NEGATIVE_INT", "LIMIT"]


def _number(kind, low, low_open, what):
    """An argparse type: a finite number of ``kind`` above ``low``."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if kind is float and not math.isfinite(value) or \
                (value <= low if low_open else value < low):
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
        return value
    parse.__name__ = what
    return parse


POSITIVE = _number(float, 0.0, True, "a positive finite number")
NON_NEGATIVE = _number(float, 0.0, False, "a finite number >= 0")
POSITIVE_INT = _number(int, 1, False, "a positive integer")
NON_NEGATIVE_INT = _number(int, 0, False, "a non-negative integer")


def _limit(text: str) -> float:
    """An argparse type: a positive number, or ``inf`` for no limit."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number or inf") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number or inf")
    return value


#: A positive number, or ``inf`` for no limit.
LIMIT = _limit
