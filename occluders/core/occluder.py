"""The occluder base class: one data flow for every kind, and the registry of kind names."""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import cv2
import numpy as np

from . import params
from .aim import CENTRE_COLUMNS, Aim, Targets, targets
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
    check_region,
    clip_box,
    covered_pixels,
    empty_occlusion,
    region_box,
)

_AIMABLE: set[type] = set()  # the kinds whose declarations _check_aim has checked


def prepare_call(
    image: np.ndarray,
    bbox: Sequence[float] | np.ndarray | None,
    degree: float,
    rng: np.random.Generator | int | None,
) -> tuple[np.ndarray, Box, float, np.random.Generator]:
    """Validate the arguments of an occluder call; return the image, clipped box, degree, rng."""
    image = check_image(image)
    return image, clip_box(bbox, image.shape), check_fraction(degree, "degree"), as_generator(rng)


def prepare_region(
    image: np.ndarray, bbox: Sequence[float] | np.ndarray | None, region: np.ndarray
) -> tuple[Box, np.ndarray]:
    """Check a call's region; return the placement box and the region as a read-only bool array.

    The box is ``bbox`` clipped, which the region must lie inside, or without ``bbox`` the
    region's bounding box.
    """
    if bbox is None:
        region, _ = check_region(region, image.shape)
        return region_box(region), region
    box = clip_box(bbox, image.shape)
    region, _ = check_region(region, image.shape, box)
    return box, region


def region_occlusion(
    image: np.ndarray, box: Box, region: np.ndarray, requested: float = 0.0
) -> Occlusion:
    """Return the result of not occluding ``image`` on a region: a copy, degree 0."""
    res = empty_occlusion(image, box, requested)
    return Occlusion(res.image, res.mask, 0.0, box, requested, "none", region=region)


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


def finish(
    image: np.ndarray,
    mask: np.ndarray,
    box: Box,
    requested: float,
    kind: str,
    covered: int,
    region: np.ndarray | None,
    aimed: tuple[int, ...] | None = None,
    *,
    region_pixels: int | None = None,
    box_covered: int | None = None,
) -> Occlusion:
    """Return a kind's result; ``covered`` is the controller's count (of the region if given).

    ``aimed`` is each shape's joint when the shapes were aimed at joints. With a region, its
    pixel count and the mask's occluded pixels in the box are counted unless given
    (``region_pixels``, ``box_covered``: the controller's :class:`~occluders.core.control.
    Solution` knows both).
    """
    if region is None:
        # solve() leaves exactly `covered` occluded pixels in the box of the mask.
        achieved = covered / box_area(box)
        return Occlusion(image, mask.view(np.bool_), achieved, box, requested, kind, aimed=aimed)
    pixels = covered_pixels(region) if region_pixels is None else region_pixels
    achieved = covered / pixels
    in_box = covered_pixels(mask, box) if box_covered is None else box_covered
    box_degree = in_box / box_area(box)
    return Occlusion(
        image, mask.view(np.bool_), achieved, box, requested, kind,
        box_degree=box_degree, region=region, aimed=aimed,
    )  # fmt: skip


def forward(
    occluding: Occluding,
    image: np.ndarray,
    box: Box,
    degree: float,
    rng: np.random.Generator,
    region: np.ndarray | None,
    aim: Targets | None,
) -> Occlusion:
    """Call ``occluding._occlude`` with ``region`` and ``aim`` passed only where they are given.

    A kind of one's own may override ``_occlude`` without them; it then still works unaimed.
    """
    if region is None and aim is None:
        return occluding._occlude(image, box, degree, rng)
    kwargs: dict[str, Any] = {}
    if region is not None:
        kwargs["region"] = region
    if aim is not None:
        kwargs["aim"] = aim
    return occluding._occlude(image, box, degree, rng, **kwargs)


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
        region: np.ndarray | None = None,
        aim: Aim | None = None,
        keypoints: np.ndarray | Sequence[Sequence[float]] | None = None,
    ) -> Occlusion:
        """Occlude ``degree`` of the box ``bbox``, or of the region ``region``, of ``image``.

        Parameters
        ----------
        image : numpy.ndarray
            (H, W) or (H, W, C) image of dtype uint8, uint16 (0..max), float32 or float64
            (0..1). It is never modified.
        bbox : sequence of 4 numbers, optional
            Person box ``(x0, y0, x1, y1)`` in pixels, ``x1``, ``y1`` exclusive; floats are
            rounded; a box partly outside the image is clipped. Default: the whole image.
        degree : float
            Target fraction of the (clipped) box's pixels, or of the region's, to occlude, in
            [0, 1].
        rng : numpy.random.Generator or int, optional
            Source of all randomness (an int is a seed). Default: a fresh OS-seeded generator.
        region : numpy.ndarray, optional
            Bool (or 0/1 integer) array of the image's (H, W), True on the person or object
            whose pixels the degree counts; never modified. The shapes are placed as for a
            box: over ``bbox`` if given (the region must then lie inside it), else over the
            region's bounding box. They may cover pixels outside the region, which the
            degree does not count.
        aim : Aim, optional
            Centre the shapes on joints of ``keypoints`` instead of placing them uniformly
            over the box (see :class:`~occluders.Aim`); the degree is met all the same.
        keypoints : array_like, optional
            The person's (K, 2) or (K, 3) keypoints, x, y[, visibility] in pixels; needed by
            ``aim`` and otherwise unused. Never modified.

        Returns
        -------
        Occlusion
            The occluded image, the mask and the achieved degree (of the region, if given;
            :attr:`~occluders.Occlusion.box_degree` is the box's);
            :attr:`~occluders.Occlusion.aimed` names each shape's joint when aimed.

        Raises
        ------
        TypeError, ValueError
            For a bad argument, named in the message: e.g. a region of another shape than
            the image, not bool or 0/1, empty, or with pixels outside ``bbox``; ``aim``
            without ``keypoints``, or with a kind that cannot be aimed.
        """
        if region is not None:
            image = check_image(image)
            box, region = prepare_region(image, bbox, region)
            degree, rng = check_fraction(degree, "degree"), as_generator(rng)
        else:
            image, box, degree, rng = prepare_call(image, bbox, degree, rng)
        found = None
        if aim is not None:
            found = targets(aim, keypoints, box)
            self._check_aim()
        if degree == 0.0:
            return (
                empty_occlusion(image, box)
                if region is None
                else region_occlusion(image, box, region)
            )
        return forward(self, image, box, degree, rng, region, found)

    def _check_aim(self) -> None:  # noqa: B027 (a hook: an occluder of one's own may aim)
        """Raise a TypeError where this cannot be aimed at joints (every kind and mixture says)."""

    @abstractmethod
    def _occlude(
        self,
        image: np.ndarray,
        box: Box,
        degree: float,
        rng: np.random.Generator,
        region: np.ndarray | None = None,
        aim: Targets | None = None,
    ) -> Occlusion:
        """Occlude a validated image and clipped box; ``degree`` is in (0, 1].

        ``region``, if given, is a checked read-only bool (H, W) array inside ``box`` whose
        pixels the degree counts (see :meth:`__call__`); ``aim``, if given, the joints of
        the person to centre the shapes on (:func:`occluders.core.aim.targets`).
        """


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
        self,
        image: np.ndarray,
        box: Box,
        degree: float,
        rng: np.random.Generator,
        region: np.ndarray | None = None,
        aim: Targets | None = None,
    ) -> Occlusion:
        """Occlude a validated image and clipped box; ``degree`` is in (0, 1]."""
        if aim is None:
            layout, aimed = self.layout(rng, box), None
        else:
            layout, aimed = self.aimed_layout(rng, box, aim)
        mask = np.zeros(image.shape[:2], np.uint8)
        solution = solve(layout, box, degree, self.tolerance, mask, region=region)
        extent = solution.extent
        shapes = (
            None
            if extent is None
            else functools.partial(shape_indices, layout, solution, extent, mask)
        )
        out = composite(image, mask, extent, self._fill, rng, box=box, shapes=shapes)
        return finish(
            out, mask, box, degree, self.name, solution.covered, region, aimed,
            region_pixels=solution.pixels, box_covered=solution.box_covered,
        )  # fmt: skip

    def _check_aim(self) -> None:
        """Raise a TypeError unless the kind declares how its shapes are positioned.

        A kind is aimed through its random numbers: ``DRAWS`` naming the centre's columns
        ``"x"`` and ``"y"`` (fractions of the box), ``draws(rng)`` and
        ``layout_of(box, draws, centred=True)``.
        """
        if type(self) in _AIMABLE:
            return
        names = getattr(type(self), "DRAWS", ())
        if not (
            callable(getattr(self, "draws", None))
            and callable(getattr(self, "layout_of", None))
            and all(c in names for c in CENTRE_COLUMNS)
        ):
            raise TypeError(
                f"{type(self).__name__} cannot be aimed at joints: a kind is aimed through its "
                f"random numbers, so it needs DRAWS naming the centre's columns 'x' and 'y', "
                f"draws(rng) and layout_of(box, draws, centred=True)"
            )
        _AIMABLE.add(type(self))

    def aimed_layout(
        self, rng: np.random.Generator, box: Box, aim: Targets
    ) -> tuple[Layout, tuple[int, ...]]:
        """Draw a layout of ``box`` whose shapes are centred on joints; return it and the joints.

        The kind's own numbers are drawn as for :meth:`layout` (so the shapes' sizes and
        angles are distributed as on the box), then :meth:`Targets.place
        <occluders.core.aim.Targets.place>` replaces each shape's centre by a joint of ``aim``.
        """
        self._check_aim()
        names = type(self).DRAWS  # type: ignore[attr-defined]
        u = self.draws(rng)  # type: ignore[attr-defined]
        u, aimed = aim.place(u, (names.index("x"), names.index("y")), box, rng)
        return self.layout_of(box, u, centred=True), aimed  # type: ignore[attr-defined]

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
