"""Policies over occluders: a mixture picking one kind per image, and the training-time policy."""

from __future__ import annotations

import bisect
import itertools
import math
import numbers
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..kinds.geometric import GEOMETRIC_KINDS
from .aim import Aim, Targets, targets
from .occluder import (
    Occluder,
    Occluding,
    forward,
    kind_names,
    make_occluder,
    prepare_region,
    region_occlusion,
)
from .occlusion import (
    Box,
    Occlusion,
    as_generator,
    check_fraction,
    check_image,
    clip_box,
    empty_occlusion,
)


def from_kind_names(kind: str | Sequence[str], name: str) -> Occluder | Mixture:
    """Return :func:`build_occluder` of ``kind`` for an argument ``name`` that takes no bank.

    Kind names then mean what they mean everywhere (``"mixture"`` the geometric kinds, as there
    is no bank here; a list a uniform mixture); ``"objects"`` and ``"people"`` need a bank, so
    they are refused with what to pass instead.
    """
    for needs_bank, cls in (("objects", "Objects"), ("people", "People")):
        if needs_bank in _kind_names(kind):
            raise ValueError(
                f"{name}={kind!r}: the {needs_bank!r} kind needs a segment bank; pass "
                f"occluders.{cls}(bank) instead of its name"
            )
    return build_occluder(kind)


def _as_occluder(kind: Occluding | str | Sequence[str], name: str) -> Occluding:
    if isinstance(kind, Occluding):
        return kind
    # A name is a sequence of strings too.
    if isinstance(kind, Sequence) and kind and all(isinstance(k, str) for k in kind):
        return from_kind_names(kind, name)
    raise TypeError(
        f"{name} must be an occluder (e.g. occluders.Circles()), a Mixture, a kind name or a "
        f"list of kind names; got {kind!r}"
    )


class Mixture(Occluding):
    """Picks one occluder kind per image, at random, and applies it.

    Called like any occluder: ``Mixture(kinds)(image, bbox, degree=0.3, rng=rng)``. The
    result's :attr:`~occluders.Occlusion.kind` names the kind that was picked.

    Parameters
    ----------
    kinds : sequence of occluders or kind names
        The candidates, e.g. ``[occ.Circles(), occ.Bars()]`` or ``["circles", "bars"]``.
    weights : sequence of float, optional
        Relative probability of each kind (non-negative, positive sum). Default: uniform.
    """

    name = "mixture"

    def __init__(
        self,
        kinds: Sequence[Occluding | str],
        weights: Sequence[float] | None = None,
    ) -> None:
        if isinstance(kinds, str) or not isinstance(kinds, Sequence) or len(kinds) == 0:
            raise TypeError(
                f"kinds must be a non-empty sequence of occluders or kind names; got {kinds!r}"
            )
        self.kinds = tuple(_as_occluder(k, "kinds") for k in kinds)
        if weights is None:
            self.weights = None
            w = [1.0] * len(self.kinds)
        else:
            if isinstance(weights, str) or not isinstance(weights, Sequence):
                raise TypeError(f"weights must be a sequence of numbers or None; got {weights!r}")
            if len(weights) != len(self.kinds):
                raise ValueError(
                    f"weights must have one entry per kind ({len(self.kinds)}); got {len(weights)}"
                )
            for v in weights:
                if isinstance(v, bool) or not isinstance(v, numbers.Real):
                    raise TypeError(f"weights must be numbers; got {weights!r}")
                if not (math.isfinite(v) and v >= 0):
                    raise ValueError(f"weights must be finite and non-negative; got {weights!r}")
            if sum(weights) <= 0:
                raise ValueError(f"weights must have a positive sum; got {weights!r}")
            self.weights = tuple(float(v) for v in weights)
            w = list(self.weights)
        # Relative to the largest first: a sum of huge finite weights would overflow to inf.
        top = max(w)
        w = [v / top for v in w]
        total = sum(w)
        self._cumulative = [c / total for c in itertools.accumulate(w)]

    def pick(self, rng: np.random.Generator) -> Occluding:
        """Draw one of the kinds according to the weights."""
        i = bisect.bisect_right(self._cumulative, rng.random())
        return self.kinds[min(i, len(self.kinds) - 1)]

    def _occlude(
        self,
        image: np.ndarray,
        box: Box,
        degree: float,
        rng: np.random.Generator,
        region: np.ndarray | None = None,
        aim: Targets | None = None,
    ) -> Occlusion:
        """Occlude with one kind picked by the weights (see :meth:`Occluding.__call__`)."""
        return forward(self.pick(rng), image, box, degree, rng, region, aim)

    def _check_aim(self) -> None:
        """Raise a TypeError if one of the kinds cannot be aimed at joints."""
        for kind in self.kinds:
            kind._check_aim()

    def __repr__(self) -> str:
        return f"Mixture(kinds={list(self.kinds)!r}, weights={self.weights!r})"


DegreeSpec = float | Sequence[float] | Callable[[np.random.Generator], float]
"""A requested degree: a number in [0, 1], a range ``(lo, hi)`` drawn uniformly, or
``f(rng) -> float`` of a numpy Generator. :func:`occluders.torch.occlude_batch` takes a number or
a range too, and one value per sample as a ``(B,)`` tensor or array instead of a callable.
:func:`parse_degree` reads it."""


def parse_degree(
    degree: object, *, per_sample: bool = False
) -> tuple[float, float] | Callable[[np.random.Generator], float]:
    """Read a :data:`DegreeSpec`: the range ``(lo, hi)`` (``(d, d)`` for a number), or the callable.

    Parameters
    ----------
    degree : DegreeSpec
        What to read. A list or tuple is always a range, whatever its length.
    per_sample : bool
        The caller (:func:`~occluders.torch.occlude_batch`) takes one value per sample as an
        array: its messages say so, and a callable is refused. Default False.

    Raises
    ------
    TypeError
        For a value of another type (or a callable, with ``per_sample``).
    ValueError
        For a value outside [0, 1], a list or tuple of other than two values, or ``lo > hi``.
    """
    if callable(degree):
        if not per_sample:
            return degree
        raise TypeError(
            f"degree as a callable draws from a numpy Generator, which the batch does not use; "
            f"pass a number, a range (lo, hi) or a (B,) tensor of degrees; got {degree!r}"
        )
    if isinstance(degree, numbers.Real) and not isinstance(degree, bool):
        d = check_fraction(float(degree), "degree")
        return (d, d)
    if isinstance(degree, Sequence) and not isinstance(degree, str):
        if len(degree) != 2:
            hint = (
                f": for one degree per sample pass a (B,) tensor or numpy array, e.g. "
                f"torch.tensor({list(degree)!r})"
                if per_sample
                else ""
            )
            raise ValueError(
                f"degree as a list or tuple is a range (lo, hi) of two numbers; got "
                f"{len(degree)} values{hint}"
            )
        lo = check_fraction(degree[0], "degree[0]")
        hi = check_fraction(degree[1], "degree[1]")
        if lo > hi:
            raise ValueError(f"degree range must have lo <= hi; got {tuple(degree)!r}")
        return (lo, hi)
    if per_sample:
        raise TypeError(
            f"degree must be a number in [0, 1], a (B,) tensor or array, or a range (lo, hi); "
            f"got {degree!r}"
        )
    raise TypeError(
        f"degree must be a number, a pair (lo, hi) in [0, 1] or a callable(rng); got {degree!r}"
    )


class RandomOcclusion:
    """The training-time policy: with probability ``p``, occlude a randomly drawn degree.

    Because the *degree* is what is drawn, every kind gets the same distribution of occluded
    pixels inside the box: the fairness rule of Sárándi et al. (2018) holds by construction.

    Parameters
    ----------
    occluder : Occluding, str or sequence of str
        What to apply: an occluder (an :class:`~occluders.Occluder`, a :class:`Mixture`, a kind
        of one's own). Kind names are built with their defaults by :func:`build_occluder`, as
        in the albumentations and torchvision ``Occlude``: ``"mixture"`` is the geometric
        kinds (objects need a bank: pass an :class:`~occluders.Objects` or a :class:`Mixture`
        holding one), a list of names a uniform mixture of them.
    degree : float, (float, float) or callable
        A fixed degree, a range ``(lo, hi)`` drawn uniformly, or ``f(rng) -> float``.
        Default (0.0, 0.7), the range the paper studies.
    p : float
        Probability of occluding an image. Default 0.5, as in the paper.

    Examples
    --------
    >>> import numpy as np, occluders as occ
    >>> policy = occ.RandomOcclusion(occ.Circles(), degree=(0.1, 0.5), p=1.0)
    >>> res = policy(np.zeros((128, 128), np.uint8), bbox=(16, 16, 112, 112), rng=1)
    >>> 0.1 - 0.005 <= res.degree <= 0.5 + 0.005
    True
    """

    def __init__(
        self,
        occluder: Occluding | str | Sequence[str],
        degree: DegreeSpec = (0.0, 0.7),
        p: float = 0.5,
    ) -> None:
        self.occluder = _as_occluder(occluder, "occluder")
        parsed = parse_degree(degree)
        self._draw: Callable[[np.random.Generator], float] | None = None
        self._range: tuple[float, float] | None = None
        if callable(parsed):
            self._draw = parsed
        else:
            self._range = parsed
        self.degree = degree if self._range is None else self._range
        self.p = check_fraction(p, "p")

    def draw_degree(self, rng: np.random.Generator) -> float:
        """Draw one degree from the policy's distribution."""
        if self._draw is not None:
            return check_fraction(self._draw(rng), "degree(rng)")
        assert self._range is not None  # set whenever _draw is not
        lo, hi = self._range
        return lo if lo == hi else float(rng.uniform(lo, hi))

    def __call__(
        self,
        image: np.ndarray,
        bbox: Sequence[float] | np.ndarray | None = None,
        *,
        rng: np.random.Generator | int | None = None,
        region: np.ndarray | None = None,
        aim: Aim | None = None,
        keypoints: np.ndarray | Sequence[Sequence[float]] | None = None,
    ) -> Occlusion:
        """Occlude ``image`` with probability ``p``; otherwise return it unchanged (a copy).

        Parameters are as for :meth:`Occluder.__call__`, without ``degree``; with ``region``
        the drawn degree is of the region's pixels, with ``aim`` the shapes are centred on
        the joints of ``keypoints``. The unoccluded result has an empty mask, degree 0 and
        kind ``"none"``.
        """
        image = check_image(image)
        if region is not None:
            box, region = prepare_region(image, bbox, region)
        else:
            box = clip_box(bbox, image.shape)
        rng = as_generator(rng)
        found = None
        if aim is not None:
            found = targets(aim, keypoints, box)
            self.occluder._check_aim()
        if not rng.random() < self.p:
            return _unoccluded(image, box, region)
        degree = self.draw_degree(rng)
        if degree == 0.0:
            return _unoccluded(image, box, region)
        return forward(self.occluder, image, box, degree, rng, region, found)

    def _params(self) -> dict[str, Any]:
        return {"occluder": self.occluder, "degree": self.degree, "p": self.p}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._params().items())
        return f"RandomOcclusion({args})"


def _unoccluded(image: np.ndarray, box: Box, region: np.ndarray | None) -> Occlusion:
    if region is None:
        return empty_occlusion(image, box)
    return region_occlusion(image, box, region)


def _kind_names(kind: str | Sequence[str]) -> tuple[str, ...]:
    if isinstance(kind, str):
        return (kind,)
    if not isinstance(kind, Sequence) or not kind or not all(isinstance(k, str) for k in kind):
        raise TypeError(f"kind must be a kind name or a non-empty list of kind names; got {kind!r}")
    return tuple(kind)


def build_occluder(
    kind: str | Sequence[str],
    bank: str | os.PathLike[str] | None = None,
    fill: Any = "black",
    kind_params: Mapping[str, Mapping[str, Any]] | None = None,
) -> Occluder | Mixture:
    """Construct an occluder from kind names: the one entry point adapters and the CLI share.

    Parameters
    ----------
    kind : str or sequence of str
        A registered kind name (``"circles"``, ``"rectangle"``, ``"rectangles"``, ``"bars"``,
        ``"objects"``, or a user-registered one), ``"mixture"`` (the geometric kinds, plus
        ``"objects"`` when ``bank`` is given, one picked uniformly per image), or a list of kind
        names to mix uniformly.
    bank : str, optional
        Segment bank directory, passed to the ``objects`` kind. The ``people`` kind takes its
        people bank from ``kind_params={"people": {"bank": PATH}}``.
    fill : str, number, sequence of numbers, dict or Fill
        Fill of the kinds other than ``objects`` and ``people``; see
        :mod:`occluders.core.fill`.
    kind_params : mapping, optional
        Extra constructor arguments per kind name, e.g. ``{"circles": {"count": [2, 4]}}``.

    Returns
    -------
    Occluder or Mixture

    Raises
    ------
    ValueError
        For an unknown kind, ``objects`` without a bank, ``people`` without one in its
        ``kind_params``, or ``kind_params`` naming a kind that is not used.
    """
    names = _kind_names(kind)
    if names == ("mixture",):
        names = (*GEOMETRIC_KINDS, "objects") if bank is not None else GEOMETRIC_KINDS
        mixed = True
    else:
        if "mixture" in names:
            raise ValueError(f"'mixture' cannot be listed with other kinds; got kind={kind!r}")
        mixed = len(names) > 1
    known = kind_names()
    for name in names:
        if name not in known:
            raise ValueError(
                f"unknown occluder kind {name!r}; choose from {', '.join(known)} or mixture"
            )
    params = dict(kind_params or {})
    unused = sorted(set(params) - set(names))
    if unused:
        raise ValueError(
            f"kind_params names kind(s) {', '.join(map(repr, unused))} that this transform does "
            f"not use (it uses {', '.join(map(repr, names))})"
        )

    def make(name: str) -> Occluder | Mixture:
        kwargs = dict(params.get(name) or {})
        if name == "objects":
            if bank is None:
                raise ValueError("kind 'objects' needs a segment bank: pass bank=PATH")
            kwargs.setdefault("bank", os.fspath(bank))
        elif name == "people":  # its bank is a people bank, not the objects' one
            if "bank" not in kwargs:
                raise ValueError(
                    "kind 'people' needs a people bank: pass kind_params={'people': {'bank': PATH}}"
                )
        else:
            kwargs.setdefault("fill", fill)
        return make_occluder(name, **kwargs)

    occluders = [make(n) for n in names]
    return Mixture(occluders) if mixed else occluders[0]
