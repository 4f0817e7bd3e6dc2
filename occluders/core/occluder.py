"""The occluder base class: one data flow for every kind, and the registry of kind names."""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import cv2
import numpy as np

from . import params
from .control import DEFAULT_TOLERANCE, Solution, solve
from .fill import Fill, FillSpec, composite, parse_fill
from .layout import Layout
from .occlusion import (
    Box,
    Occlusion,
    as_generator,
    box_area,
    check_fraction,
    check_image,
    clip_box,
    empty_occlusion,
)


def prepare_call(
    image: np.ndarray,
    bbox: Sequence[float] | np.ndarray | None,
    degree: float,
    rng: np.random.Generator | int | None,
) -> tuple[np.ndarray, Box, float, np.random.Generator]:
    """Validate the arguments of an occluder call; return the image, clipped box, degree, rng."""
    image = check_image(image)
    return image, clip_box(bbox, image.shape), check_fraction(degree, "degree"), as_generator(rng)


def shape_indices(layout: Layout, solution: Solution, extent: Box, mask: np.ndarray) -> np.ndarray:
    """Return the index of the topmost shape over each pixel of ``extent``: int32 (h, w).

    The shapes are drawn one by one at the solution's scales, later ones on top (the order
    they are painted in). The few pixels the controller's top-up added beyond the shapes
    take the index of the nearest shape pixel; pixels of ``extent`` outside the mask are 0.
    """
    x0, y0, x1, y1 = extent
    h, w = y1 - y0, x1 - x0
    labels = np.zeros((h, w), np.uint16)  # shape index + 1; 0 where no shape is
    canvas = np.zeros((h, w), np.uint8)
    for i, shape in enumerate(layout.shapes):
        canvas.fill(0)
        shape.draw(canvas, solution.fine_scale if i == layout.fine else solution.scale, x0, y0)
        np.putmask(labels, canvas.view(np.bool_), i + 1)
    missing = (mask[y0:y1, x0:x1] != 0) & (labels == 0)
    for _ in range(h + w):  # top-up pixels border the shapes they extend: grow labels into them
        if not missing.any() or not labels.any():
            break
        grown = cv2.dilate(labels, np.ones((3, 3), np.uint8))
        labels[missing] = grown[missing]
        missing &= labels == 0
    return np.maximum(labels.astype(np.int32) - 1, 0)


class Occluding(ABC):
    """What can be called to occlude an image: the kinds (:class:`Occluder`) and mixtures.

    Calling one validates the arguments, clips the box, returns an unchanged copy for degree 0
    and hands the rest to :meth:`_occlude`: one entry point, whatever occludes.
    """

    def __call__(
        self,
        image: np.ndarray,
        bbox: Sequence[float] | np.ndarray | None = None,
        *,
        degree: float,
        rng: np.random.Generator | int | None = None,
    ) -> Occlusion:
        """Occlude ``degree`` of the box ``bbox`` of ``image``.

        Parameters
        ----------
        image : numpy.ndarray
            (H, W) or (H, W, C) image of dtype uint8, uint16 (0..max), float32 or float64
            (0..1). It is never modified.
        bbox : sequence of 4 numbers, optional
            Person box ``(x0, y0, x1, y1)`` in pixels, ``x1``, ``y1`` exclusive; floats are
            rounded; a box partly outside the image is clipped. Default: the whole image.
        degree : float
            Target fraction of the (clipped) box's pixels to occlude, in [0, 1].
        rng : numpy.random.Generator or int, optional
            Source of all randomness (an int is a seed). Default: a fresh OS-seeded generator.

        Returns
        -------
        Occlusion
            The occluded image, the mask and the achieved degree.
        """
        image, box, degree, rng = prepare_call(image, bbox, degree, rng)
        if degree == 0.0:
            return empty_occlusion(image, box)
        return self._occlude(image, box, degree, rng)

    @abstractmethod
    def _occlude(
        self, image: np.ndarray, box: Box, degree: float, rng: np.random.Generator
    ) -> Occlusion:
        """Occlude a validated image and clipped box; ``degree`` is in (0, 1]."""


class Occluder(Occluding):
    """Base class of the occluder kinds.

    A kind implements :meth:`layout`, which draws all of an occlusion's randomness for one box.
    Calling an occluder validates the input, clips the box, asks for a layout, lets the shared
    controller (:func:`occluders.core.control.solve`) size it to the requested degree, paints the
    fill under the mask, and measures the degree from the final mask.

    Parameters
    ----------
    fill : str, number, sequence of numbers, dict or Fill
        What to paint; see :mod:`occluders.core.fill`. Default ``"black"``.
    tolerance : float
        Stop sizing once the achieved degree is within this of the target (a fraction of the
        box's pixels, in [0, 0.1]). 0 asks for the closest the controller can get.
    """

    name: ClassVar[str] = "custom"
    """Short name of the kind (``"circles"``, ...), reported in :attr:`Occlusion.kind`."""

    PARAMS: ClassVar[tuple[params.Param, ...]] = ()
    """The kind's own parameters (beyond ``fill`` and ``tolerance``), in signature order."""

    def __init__(
        self, *, fill: FillSpec | Fill = "black", tolerance: float = DEFAULT_TOLERANCE
    ) -> None:
        self.fill = fill
        self._fill: Fill = parse_fill(fill)
        self.tolerance = params.tolerance(tolerance)

    @property
    def parsed_fill(self) -> Fill:
        """The :class:`~occluders.Fill` this occluder paints with: :attr:`fill`, parsed."""
        return self._fill

    @abstractmethod
    def layout(self, rng: np.random.Generator, box: Box) -> Layout:
        """Draw the random parts of one occlusion of ``box`` and return them as a layout.

        All randomness of the occluder's shapes must come from ``rng``, and only here.
        """

    def _occlude(
        self, image: np.ndarray, box: Box, degree: float, rng: np.random.Generator
    ) -> Occlusion:
        """Occlude a validated image and clipped box; ``degree`` is in (0, 1]."""
        layout = self.layout(rng, box)
        mask = np.zeros(image.shape[:2], np.uint8)
        solution = solve(layout, box, degree, self.tolerance, mask)
        extent = solution.extent
        shapes = (
            None
            if extent is None
            else functools.partial(shape_indices, layout, solution, extent, mask)
        )
        out = composite(image, mask, extent, self._fill, rng, box=box, shapes=shapes)
        # solve() leaves exactly solution.covered occluded pixels in the box of the mask.
        achieved = solution.covered / box_area(box)
        return Occlusion(out, mask.view(np.bool_), achieved, box, degree, self.name)

    def _set_params(self, **values: Any) -> None:
        """Check the values of :attr:`PARAMS` and keep them as attributes of the same names."""
        for p in type(self).PARAMS:
            setattr(self, p.name, p.check(values[p.name], p.name))

    def _params(self) -> dict[str, Any]:
        """Return the constructor arguments, for ``repr`` and serialisation.

        The values of :attr:`PARAMS`, then ``fill`` and ``tolerance``; a kind with other
        arguments extends it.
        """
        own = {p.name: getattr(self, p.name) for p in type(self).PARAMS}
        return {**own, "fill": self.fill, "tolerance": self.tolerance}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._params().items())
        return f"{type(self).__name__}({args})"


_KINDS: dict[str, type[Occluder]] = {}

T = TypeVar("T", bound=type[Occluder])


def register(cls: T) -> T:
    """Class decorator: make a kind available by its :attr:`~Occluder.name`.

    Raises
    ------
    ValueError
        If another class already has that name.
    """
    name = cls.name
    if name in _KINDS and _KINDS[name] is not cls:
        raise ValueError(f"an occluder kind named {name!r} is already registered")
    _KINDS[name] = cls
    return cls


def kind_names() -> tuple[str, ...]:
    """Return the registered kind names, sorted."""
    return tuple(sorted(_KINDS))


def make_occluder(name: str, **kwargs: Any) -> Occluder:
    """Construct a registered kind by name, e.g. ``make_occluder("circles", count=(2, 4))``.

    Raises
    ------
    ValueError
        If no kind has that name.
    """
    try:
        cls = _KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown occluder kind {name!r}; choose from {', '.join(kind_names())}"
        ) from None
    return cls(**kwargs)
