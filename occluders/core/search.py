"""The degree controller's search, written once for both executions.

Both controllers, the per-image one (:mod:`occluders.core.control`) and the batched one
(:mod:`occluders.torch.batch_control`), size a layout by searching one number ``x`` (the
layout's nominal area, or a shape's own area factor) whose measured pixel count is close to
a target. This module holds that search, its constants and its stopping rules. How a count
is taken (shapes drawn into a canvas, or row spans summed) and the exact last step (the top-up
in raster order) belong to each controller.

The search is written against a tiny namespace of array operations (:class:`Ops`: ``where``
and ``pick``, ``minimum``, ``logical_not``, and ``needed``, which tells whether a masked update
must be computed), so the same lines run on Python floats, one search at a time
(:data:`PYTHON`: each operation one Python expression, and only the branch the search takes
is computed, so a step costs a few microseconds), and on ``(B,)`` numpy arrays or torch
tensors, every sample of a batch at once, every branch computed and merged per sample
(:data:`NUMPY`; torch's namespace is :data:`occluders.torch.batch_control.TORCH`).

The method, on ``y = to_y(count)``, a coordinate in which the count is close to linear in
``x``:

- **Bracketed regula falsi, Illinois variant.** The search keeps a point below the target
  (``lo``) and, once one is known, a point above it (``hi``); the next ``x`` is where the
  chord between them meets the target, or the bracket's midpoint if the chord meets it
  outside. An end that stays put twice running has its ``y`` halved toward the target.
- **Outward secant.** Until a count lands above the target, the secant through the last two
  points below it extrapolates, by at most :data:`SECANT_CAP` times their spacing and never
  beyond ``x_max``.
- **Best seen.** The result is the point whose count was closest to the target, whatever
  point the search ends on.
- **Stopping rules**, per search: the count is within ``tol`` pixels of the target; no point
  above is known and ``x`` reached ``x_max`` (the layout cannot cover more); the bracket has
  collapsed (``x_hi - x_lo <= BRACKET_COLLAPSE * x_hi``) or is one step of a staircase wide
  (the two ends' levels, where the count function gives levels, differ by at most one); or
  the caller's budget of evaluations is spent.

The top-up's bisection is one rule too (:func:`top_up_point`): both controllers narrow a pair of
scales, one covering less than the target count and one at least as much, by counting at the
midpoint of the two, for at most :data:`MAX_TOP_UP_EVALS` counts, until the upper count is the
target, or the midpoint is no longer strictly between them (the pair is adjacent numbers), or,
for layouts with levels, the pair is one step wide.
"""

from __future__ import annotations

import math
import operator
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

MAX_COARSE_EVALS = 10
"""Most counts of the common-scale search, per image or per sample of a batch."""

MAX_FINE_EVALS = 12
"""Most counts of the per-image fine-tuning of one shape."""

FINE_MAX_FACTOR = 3.0
"""Largest factor by which fine-tuning may scale one shape relative to the others."""

MAX_TOP_UP_EVALS = 12
"""Most counts of the top-up's bisection (the per-image one draws ``max_scale`` once more)."""

BRACKET_COLLAPSE = 1e-7
"""A bracket narrower than this fraction of its upper end has collapsed and ends the search.

The batched controller counts at float32 scales, about 6e-8 apart near any value: narrower
brackets hold no other count there. The per-image controller stops at the same width.
"""

SECANT_CAP = 16.0
"""The outward secant's step is at most this many times the spacing of its two points."""


@dataclass(frozen=True)
class Ops:
    """The array operations the search uses, beyond arithmetic, comparisons, ``&`` and ``|``.

    Attributes
    ----------
    where : callable
        ``where(condition, a, b)``: ``a`` where ``condition`` holds, else ``b``.
    pick : callable
        ``pick(condition, (a1, a2, ...), (b1, b2, ...))``: the tuple of ``where(condition,
        ai, bi)``, one condition for several values.
    minimum : callable
        ``minimum(a, b)``, elementwise.
    logical_not : callable
        ``logical_not(a)`` of a boolean.
    needed : callable
        ``needed(mask)``: whether a step's masked update (its values merged by ``where(mask,
        ...)``) must be computed at all. One search skips the branch it does not take; on
        arrays every branch is computed, for the samples that take it.
    """

    where: Callable[[Any, Any, Any], Any]
    pick: Callable[[Any, tuple[Any, ...], tuple[Any, ...]], tuple[Any, ...]]
    minimum: Callable[[Any, Any], Any]
    logical_not: Callable[[Any], Any]
    needed: Callable[[Any], bool]

    @classmethod
    def of(cls, where: Callable[[Any, Any, Any], Any], minimum: Any, logical_not: Any) -> Ops:
        """Return the namespace of an array library with these ``where``, ``minimum``, ``not``."""

        def pick(condition: Any, a: tuple[Any, ...], b: tuple[Any, ...]) -> tuple[Any, ...]:
            return tuple(where(condition, ai, bi) for ai, bi in zip(a, b, strict=True))

        return cls(where, pick, minimum, logical_not, _always)


def _where(condition: Any, a: Any, b: Any) -> Any:
    return a if condition else b


def _always(mask: Any) -> bool:
    # Asking an array whether any element is set would cost a device sync on a GPU.
    return True


PYTHON = Ops(_where, _where, min, operator.not_, bool)
"""Python floats and bools: one search, each operation one Python expression."""

NUMPY = Ops.of(np.where, np.minimum, np.logical_not)
"""numpy arrays: one search per element."""


class Found(NamedTuple):
    """Where :func:`search` ended.

    Attributes
    ----------
    x : float
        The point whose count was closest to the target (NaN if nothing was counted).
    covered : int
        Its count, in pixels (-1 if nothing was counted).
    last_x : float
        The point counted last (the caller's canvas holds that state).
    evaluations : int
        The number of counts taken.
    """

    x: float
    covered: int
    last_x: float
    evaluations: int


class SearchState:
    """The state of one search, or of a batch of searches (every field then a ``(B,)`` array).

    Built by :meth:`start`. A step of the search is a count at :attr:`x` taken by
    :meth:`record` (the best seen, the tolerance), then by :meth:`advance` (the bracket, the
    other stopping rules, the next :attr:`x`). Every update is masked (``where``), so a
    search that is done, or a sample not counted, keeps its state. One search on Python
    floats may stop after :meth:`record` once :attr:`done`: the bracket no longer matters.

    Attributes
    ----------
    x : float or array
        The next point to count.
    done : bool or array
        True once a stopping rule holds.
    best_x, best_count, best_error : float or array
        The point counted closest to the target, its count and its distance in pixels.
    x_lo, y_lo, level_lo : float or array
        The bracket's lower end (a count below the target), in ``x`` and ``y``, and its
        level (NaN where the count function gives none).
    x_hi, y_hi, level_hi : float or array
        The upper end, meaningful where :attr:`has_hi`.
    has_hi : bool or array
        Whether a count at or above the target is known.
    x_prev, y_prev : float or array
        The point below :attr:`x_lo`, for the outward secant.
    side : float or array
        -1 if the last count was below the target, 1 if not, 0 before any.
    """

    __slots__ = (
        "best_count", "best_error", "best_x", "done", "has_hi", "level_hi", "level_lo", "ops",
        "side", "target", "to_y", "tol", "x", "x_hi", "x_lo", "x_max", "x_prev", "y_hi", "y_lo",
        "y_prev", "y_target",
    )  # fmt: skip

    ops: Ops
    to_y: Callable[[Any], Any]
    target: Any
    y_target: Any
    tol: Any
    x_max: Any
    x: Any
    done: Any
    best_x: Any
    best_count: Any
    best_error: Any
    x_lo: Any
    y_lo: Any
    level_lo: Any
    x_hi: Any
    y_hi: Any
    level_hi: Any
    has_hi: Any
    x_prev: Any
    y_prev: Any
    side: Any

    @classmethod
    def start(
        cls,
        ops: Ops,
        to_y: Callable[[Any], Any],
        target: Any,
        tol: Any,
        start: Any,
        x_max: Any,
        lo: tuple[Any, Any],
        hi: tuple[Any, Any] | None = None,
        below: tuple[Any, Any] | None = None,
        level_lo: Any = math.nan,
    ) -> SearchState:
        """Return the state before the first count.

        Parameters
        ----------
        ops : Ops
            The namespace of the values.
        to_y : callable
            Maps a count to the coordinate the search interpolates in (a count itself, for
            ``float``).
        target, tol : float or array
            The target count and the distance from it, in pixels, that ends the search.
        start : float or array
            The first point to count (the caller keeps it in ``[0, x_max]``).
        x_max : float or array
            The largest point the search counts at.
        lo : tuple
            A known ``(x, count)`` below the target.
        hi : tuple, optional
            A known ``(x, count)`` at or above the target (default: none yet).
        below : tuple, optional
            A known ``(x, count)`` below ``lo``, for the outward secant (default: the origin).
        level_lo : float or array
            The staircase level of ``lo`` (default NaN: no levels).
        """
        st = cls.__new__(cls)
        zero = 0 * start
        nan, no = zero + math.nan, start < start  # NaN and False, of the values' kind
        st.ops, st.to_y, st.target, st.y_target = ops, to_y, target, to_y(target)
        st.tol, st.x_max, st.x, st.done = tol, x_max, start, no
        st.best_x, st.best_count, st.best_error = nan, zero - 1, zero + math.inf
        st.x_lo, st.y_lo, st.level_lo = lo[0], to_y(lo[1]), level_lo
        st.level_hi, st.side = nan, zero
        if below is None:
            st.x_prev = st.y_prev = zero
        else:
            st.x_prev, st.y_prev = below[0], to_y(below[1])
        if hi is None:  # placeholders, read only where has_hi
            st.x_hi, st.y_hi, st.has_hi = x_max + zero, zero + math.inf, no
        else:
            st.x_hi, st.y_hi, st.has_hi = hi[0], to_y(hi[1]), ops.logical_not(no)
        return st

    def record(self, count: Any, active: Any = True) -> None:
        """Take ``count`` at :attr:`x` as a candidate for the best; stop within the tolerance.

        ``active`` marks the searches the count is for; the others are left as they were.
        """
        miss = abs(count - self.target)
        self.best_x, self.best_count, self.best_error = self.ops.pick(
            active & (miss < self.best_error),
            (self.x, count, miss),
            (self.best_x, self.best_count, self.best_error),
        )
        self.done = self.done | (miss <= self.tol)

    def advance(self, count: Any, level: Any = math.nan, active: Any = True) -> None:
        """Move the bracket to ``count`` (of staircase ``level``) at :attr:`x`; pick the next x.

        The end below or above the target moves to :attr:`x`; the search stops where no count
        above is known and :attr:`x` reached ``x_max`` (the layout cannot cover more), or
        where the bracket has collapsed or is one step of the staircase wide. Elsewhere
        :attr:`x` moves to the next point: the chord's, or the outward secant's.
        """
        ops, x, y_target = self.ops, self.x, self.y_target
        where, needed = ops.where, ops.needed
        y = self.to_y(count)
        to_lo = active & (count < self.target)
        to_hi = active & (count >= self.target)
        side = self.side
        if needed(to_lo):  # the lower end moves up to x
            # Illinois: an end that stays put twice running has its y halved toward the target.
            self.y_hi = where(to_lo & (side < 0), 0.5 * (self.y_hi + y_target), self.y_hi)
            self.x_prev, self.y_prev, self.x_lo, self.y_lo, self.level_lo, self.side = ops.pick(
                to_lo,
                (self.x_lo, self.y_lo, x, y, level, -1.0),
                (self.x_prev, self.y_prev, self.x_lo, self.y_lo, self.level_lo, self.side),
            )
        if needed(to_hi):  # the upper end moves down to x
            self.y_lo = where(to_hi & (side > 0), 0.5 * (self.y_lo + y_target), self.y_lo)
            self.x_hi, self.y_hi, self.level_hi, self.side = ops.pick(
                to_hi, (x, y, level, 1.0), (self.x_hi, self.y_hi, self.level_hi, self.side)
            )
            self.has_hi = self.has_hi | to_hi
        x_lo, y_lo, x_hi, has_hi, done = self.x_lo, self.y_lo, self.x_hi, self.has_hi, self.done
        no_hi = ops.logical_not(has_hi)
        if needed(has_hi):  # a bracket: stop once it collapsed or is one step wide
            narrow = (self.level_hi - self.level_lo <= 1.0) | (
                x_hi - x_lo <= BRACKET_COLLAPSE * x_hi
            )
            done = done | (has_hi & narrow)
            inward = has_hi & ops.logical_not(done)
            if needed(inward):  # the chord, or the midpoint where the chord meets it outside
                rise = self.y_hi - y_lo
                up = rise > 0  # (a divisor of 1 elsewhere keeps the unused quotient defined)
                chord = x_lo + (y_target - y_lo) * (x_hi - x_lo) / where(up, rise, 1.0)
                inside = up & (chord > x_lo) & (chord < x_hi)
                x = where(inward, where(inside, chord, 0.5 * (x_lo + x_hi)), x)
        if needed(no_hi):  # no count above yet: stop at x_max, the layout cannot cover more
            done = done | (no_hi & (x >= self.x_max))
            outward = no_hi & ops.logical_not(done)
            if needed(outward):  # the secant through the last two points below, capped
                dx, rise = x_lo - self.x_prev, y_lo - self.y_prev
                up = rise > 0
                cap = SECANT_CAP * dx
                secant = where(up, (y_target - y_lo) * dx / where(up, rise, 1.0), cap)
                x = where(outward, ops.minimum(x_lo + ops.minimum(secant, cap), self.x_max), x)
        self.done = done
        self.x = x


def top_up_point(
    ops: Ops,
    a: Any,
    b: Any,
    count_b: Any,
    want: Any,
    level_a: Any = math.nan,
    level_b: Any = math.nan,
) -> tuple[Any, Any]:
    """Return the top-up's next scale between ``a`` and ``b``, and whether to count there.

    The bisection of both controllers' top-up (see the module's docstring): ``a`` covers
    fewer than ``want`` pixels, ``b`` covers ``count_b``, at least ``want``. It goes on while
    ``count_b`` is not ``want``, the midpoint is strictly between the two (it no longer is
    once they are adjacent numbers of their type), and the two are not one step of a
    staircase apart (``level_b - level_a <= 1``, where the count function gives levels).
    The caller counts at the midpoint and makes it ``b`` if it covers ``want`` pixels or
    more, else ``a``.
    """
    m = 0.5 * (a + b)
    one_step = level_b - level_a <= 1.0
    return m, (count_b != want) & (a < m) & (m < b) & ops.logical_not(one_step)


_NAMES = ("to_y", "target", "tol", "lo", "hi", "start", "x_max", "max_evals", "below")


def search(
    evaluate: Callable[[float], int],
    *args: Any,
    target: float | None = None,
    tol: float | None = None,
    start: float | None = None,
    x_max: float | None = None,
    max_evals: int | None = None,
    lo: tuple[float, float] = (0.0, 0),
    hi: tuple[float, float] | None = None,
    below: tuple[float, float] | None = None,
    to_y: Callable[[float], float] = float,
    level: Callable[[float], float] | None = None,
) -> Found:
    """Find ``x`` whose count ``evaluate(x)`` (a number of pixels) is close to ``target``.

    The controller's search (see the module's docstring) for one layout or shape, on Python
    floats: the per-image controller sizes layouts with it, and a shape that implements
    :meth:`~occluders.core.layout.Shape.fit` can use it for its own fine-tuning.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(x)`` returns the count at ``x``, a non-decreasing function of ``x``.
    target : float
        The count sought, in pixels.
    tol : float
        The search stops once a count is within ``tol`` pixels of ``target``.
    start : float
        The first point counted, in ``[0, x_max]``.
    x_max : float
        The largest point counted.
    max_evals : int
        The most counts taken.
    lo : tuple of float
        A known ``(x, count)`` below the target (default: the origin, ``(0.0, 0)``).
    hi : tuple of float, optional
        A known ``(x, count)`` above the target (default: none yet; the search extrapolates
        outward from ``lo`` until a count lands above).
    below : tuple of float, optional
        A known ``(x, count)`` below ``lo`` for the outward secant (default: the origin).
    to_y : callable
        Maps a count to the coordinate the search interpolates in, in which counts are close
        to linear in ``x`` (default ``float``: the count itself).
    level : callable, optional
        ``level(x)``, the staircase level of the count at ``x`` (see
        :meth:`~occluders.core.layout.Shape.level`), level 0 at ``lo``: the search also stops
        once its bracket is one level wide, as the batched one does.

    Returns
    -------
    Found
        ``(x, count, last_x, evaluations)``: the best point, its count, the last point
        counted and the number of counts.

    Notes
    -----
    The arguments after ``evaluate`` were positional before 0.2.0, in the order ``to_y,
    target, tol, lo, hi, x0, x_max, max_evals, below``; that call still works, with a
    :class:`DeprecationWarning`, until 0.3.0.
    """
    if args:
        if len(args) > len(_NAMES):
            raise TypeError(
                f"search takes evaluate and at most {len(_NAMES)} more arguments; "
                f"got {1 + len(args)}"
            )
        warnings.warn(
            "search's arguments after evaluate are keyword-only since occluders 0.2.0: call "
            "search(evaluate, target=..., tol=..., start=..., x_max=..., max_evals=..., lo=..., "
            "hi=..., below=..., to_y=...) (start is the former x0)",
            DeprecationWarning,
            stacklevel=2,
        )
        given = dict(zip(_NAMES, args, strict=False))
        to_y = given.get("to_y", to_y)
        target, tol = given.get("target", target), given.get("tol", tol)
        lo, hi = given.get("lo", lo), given.get("hi", hi)
        start, x_max = given.get("start", start), given.get("x_max", x_max)
        max_evals, below = given.get("max_evals", max_evals), given.get("below", below)
    if target is None or tol is None or start is None or x_max is None or max_evals is None:
        given = {"target": target, "tol": tol, "start": start, "x_max": x_max}
        given["max_evals"] = max_evals
        missing = ", ".join(name for name, value in given.items() if value is None)
        raise TypeError(f"search needs the keyword arguments {missing}")
    level_lo = math.nan if level is None else 0.0
    st = SearchState.start(PYTHON, to_y, target, tol, start, x_max, lo, hi, below, level_lo)
    record, advance = st.record, st.advance
    last_x, n = start, 0
    while n < max_evals:
        last_x = st.x
        count = evaluate(last_x)
        n += 1
        record(count)
        if st.done:
            break
        advance(count, math.nan if level is None else level(last_x))
        if st.done:
            break
    return Found(st.best_x, st.best_count, last_x, n)
