"""Argument types of the ``gonio`` commands: every numeric flag is checked when the command
line is parsed, before anything is opened, read or written.

Each function returns an argparse ``type=``: it turns the flag's text into a value or raises
:class:`argparse.ArgumentTypeError`, which ``gonio`` prints as one line naming the flag —
``gonio process: --resolution: expected an integer >= 1, got 0``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable


def _range_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"{'<' if high_open else '<='} {high:g}"
    return ""


def _inside(value: float, low: float | None, high: float | None, low_open: bool, high_open: bool) -> bool:
    return ((low is None or (value > low if low_open else value >= low))
            and (high is None or (value < high if high_open else value <= high)))


def integer(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An integer in [low, high] (None: unbounded on that side)."""
    expected = f"an integer {_range_text(low, high, False, False)}".rstrip()

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not _inside(value, low, high, False, False):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def number(low: float | None = None, high: float | None = None, *, low_open: bool = False,
           high_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """A finite number in the interval from low to high, each end closed unless ``*_open``."""
    bounds = _range_text(low, high, low_open, high_open)
    expected = f"a number {bounds}{f' {unit}' if unit else ''}" if bounds else \
        f"a finite number{f' ({unit})' if unit else ''}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not math.isfinite(value) or not _inside(value, low, high, low_open, high_open):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def positive(unit: str = "") -> Callable[[str], float]:
    """A finite number > 0 (a duration, a length, a factor)."""
    return number(0, low_open=True, unit=unit)


def number_list(low: float | None = None, high: float | None = None, *, low_open: bool = False,
                high_open: bool = False, unit: str = "", example: str = "") -> Callable[[str], tuple[float, ...]]:
    """Comma-separated finite numbers, each in the interval :func:`number` takes."""
    one = number(low, high, low_open=low_open, high_open=high_open)
    expected = (f"numbers {_range_text(low, high, low_open, high_open)}".rstrip() + (f" {unit}" if unit else "")
                + " separated by commas" + (f", e.g. {example}" if example else ""))

    def parse(text: str) -> tuple[float, ...]:
        try:
            return tuple(one(v) for v in text.split(","))
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None

    parse.__name__ = "numbers"
    return parse


#: A TCP port to serve on (0: any free port).
tcp_port = integer(0, 65535)


def new_file(text: str) -> Path:
    """A file to write: its folder must exist (else the atomic writer's hidden temporary file
    would be what the error names), and it must not be a folder."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a folder; give a file name in it, e.g. {path / 'out'}")
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"folder {path.parent} does not exist")
    return path
