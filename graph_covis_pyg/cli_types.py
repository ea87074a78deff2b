"""Argparse ``type=`` functions shared by the command lines (``graph-covis``, ``datasets.synthetic``,
``benchmarks.*``).

Each is a ``str -> value`` function that raises :class:`argparse.ArgumentTypeError` on a bad
value, so that argparse names the option in its one-line error (exit code 2).
"""
from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["int_at_least", "int_in_range", "positive_int", "finite_float"]


def int_in_range(minimum: int, maximum: int | None = None, *, even: bool = False,
                 why: str = "") -> Callable[[str], int]:
    """An argparse ``type=`` for whole numbers in ``[minimum, maximum]`` (``maximum=None``: no
    upper bound; and even, with ``even``). ``why`` is appended to the message of a value above
    ``maximum`` (the reason for the cap)."""
    want = f"{'an even' if even else 'a'} whole number >= {minimum}"
    if maximum is not None:
        want += f" and <= {maximum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum or (even and value % 2):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}" + (f" ({why})" if why else ""))
        return value

    parse.__name__ = want.replace(" ", "_")  # argparse's fallback message names the type
    return parse


def int_at_least(minimum: int, *, even: bool = False) -> Callable[[str], int]:
    """An argparse ``type=`` for whole numbers >= ``minimum`` (and even, with ``even``)."""
    return int_in_range(minimum, None, even=even)


#: argparse ``type=`` of options that take a whole number >= 1.
positive_int = int_at_least(1)


def finite_float(minimum: float | None = None, *, strict: bool = False) -> Callable[[str], float]:
    """An argparse ``type=`` for finite numbers (``>= minimum``, or ``> minimum`` with ``strict``):
    ``nan``, ``inf`` and words are refused."""
    bound = "" if minimum is None else f" {'>' if strict else '>='} {minimum:g}"
    want = f"a finite number{bound}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or (minimum is not None and (value <= minimum if strict else value < minimum)):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return value

    parse.__name__ = want.replace(" ", "_")
    return parse
