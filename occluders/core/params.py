"""Validation of constructor parameters: each check names the argument and what it allows."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


def _is_real(v: object) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def count_range(
    value: int | Sequence[int], name: str, minimum: int = 1, maximum: int | None = None
) -> tuple[int, int]:
    """Check an inclusive int range ``(lo, hi)``, ``minimum <= lo <= hi <= maximum``.

    An int n means (n, n); ``maximum=None`` sets no upper bound.

    Raises
    ------
    TypeError
        If the values are not integers.
    ValueError
        If the range is reversed, below ``minimum`` or above ``maximum``.
    """
    pair: Any = (
        (value, value)
        if isinstance(value, numbers.Integral) and not isinstance(value, bool)
        else value
    )
    if (
        isinstance(pair, str)
        or not isinstance(pair, Sequence)
        or len(pair) != 2
        or not all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in pair)
    ):
        raise TypeError(f"{name} must be an int or a pair of ints (lo, hi); got {value!r}")
    lo, hi = int(pair[0]), int(pair[1])
    if maximum is None:
        if not minimum <= lo <= hi:
            raise ValueError(f"{name} must satisfy {minimum} <= lo <= hi; got {(lo, hi)}")
    elif not minimum <= lo <= hi <= maximum:
        raise ValueError(f"{name} must satisfy {minimum} <= lo <= hi <= {maximum}; got {(lo, hi)}")
    return (lo, hi)


def positive_range(value: float | Sequence[float], name: str) -> tuple[float, float]:
    """Check a range ``(lo, hi)`` of finite numbers with ``0 < lo <= hi``; a number x is (x, x).

    Raises
    ------
    TypeError
        If the values are not numbers.
    ValueError
        If the range is reversed, not finite or not positive.
    """
    pair: Any = (value, value) if _is_real(value) else value
    if (
        isinstance(pair, str)
        or not isinstance(pair, Sequence)
        or len(pair) != 2
        or not all(_is_real(v) for v in pair)
    ):
        raise TypeError(f"{name} must be a number or a pair of numbers (lo, hi); got {value!r}")
    lo, hi = float(pair[0]), float(pair[1])
    if not (0.0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(f"{name} must satisfy 0 < lo <= hi (finite); got {(lo, hi)}")
    return (lo, hi)


def unit_range(value: float | Sequence[float], name: str) -> tuple[float, float]:
    """Check a range ``(lo, hi)`` with ``0 <= lo <= hi <= 1``; a number x is (x, x).

    Raises
    ------
    TypeError
        If the values are not numbers.
    ValueError
        If the range is reversed or leaves [0, 1].
    """
    pair: Any = (value, value) if _is_real(value) else value
    if (
        isinstance(pair, str)
        or not isinstance(pair, Sequence)
        or len(pair) != 2
        or not all(_is_real(v) for v in pair)
    ):
        raise TypeError(f"{name} must be a number or a pair of numbers (lo, hi); got {value!r}")
    lo, hi = float(pair[0]), float(pair[1])
    if not 0.0 <= lo <= hi <= 1.0:
        raise ValueError(f"{name} must satisfy 0 <= lo <= hi <= 1; got {(lo, hi)}")
    return (lo, hi)


def tolerance(value: float) -> float:
    """Check the controller tolerance: a number in [0, 0.1] (a fraction of the box).

    Raises
    ------
    TypeError
        If it is not a number.
    ValueError
        If it is outside [0, 0.1].
    """
    if not _is_real(value):
        raise TypeError(f"tolerance must be a number in [0, 0.1]; got {value!r}")
    value = float(value)
    if not 0.0 <= value <= 0.1:
        raise ValueError(f"tolerance must be in [0, 0.1] (a fraction of the box); got {value}")
    return value


def check_fits(value: float, dtype: Any, name: str, where: str) -> None:
    """Raise a ValueError if ``value`` goes into an integer ``dtype`` that cannot hold it.

    ``dtype`` is a numpy dtype (or anything :class:`numpy.dtype` takes); float and bool
    dtypes take any number. ``name`` is the argument the value came from, ``where`` what it
    is written into, for the message.
    """
    dtype = np.dtype(dtype)
    if dtype.kind not in "iu":
        return
    info = np.iinfo(dtype)
    if not math.isfinite(value) or value != int(value) or not info.min <= value <= info.max:
        raise ValueError(
            f"{name}={value:g} is not a value of {where} ({dtype.name}): give an integer in "
            f"[{info.min}, {info.max}]"
        )


def shard(value: object, name: str = "shard") -> tuple[int, int]:
    """Check a shard ``(i, n)``: shard ``i`` of ``n``, counted from 0, ``0 <= i < n``.

    Raises
    ------
    TypeError
        If ``value`` is not a pair of ints.
    ValueError
        Unless ``0 <= i < n``.
    """
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != 2:
        raise TypeError(f"{name} must be a pair (i, n) of ints; got {value!r}")
    i, n = value
    for v in (i, n):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            raise TypeError(f"{name} must be a pair (i, n) of ints; got {value!r}")
    i, n = int(i), int(n)
    if n < 1 or not 0 <= i < n:
        raise ValueError(
            f"{name} must be (i, n) with n >= 1 and 0 <= i < n (shard i of n, counted from 0); "
            f"got ({i}, {n})"
        )
    return i, n


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter of a kind, declared once: its name, default, check and meaning.

    A kind lists its parameters in ``PARAMS``; :class:`~occluders.Occluder` reads that list to
    check them (``check(value, name)`` returns the value the kind keeps, or raises the
    ``ValueError``/``TypeError`` that names the argument), for ``repr``, and for what adapters
    serialise (albumentations ``to_dict``, ``kind_params``). The tests hold the constructors'
    signatures, docstrings, the parameter table of docs/concepts.md and the parity of the
    batched layouts to it.
    """

    name: str
    default: Any
    check: Callable[[Any, str], Any]
    doc: str
    """What the parameter means and allows, in one line."""


def counts(maximum: int) -> Callable[[Any, str], tuple[int, int]]:
    """Return the check of a count range of at least 1 and at most ``maximum``."""

    def check(value: Any, name: str) -> tuple[int, int]:
        return count_range(value, name, maximum=maximum)

    return check
