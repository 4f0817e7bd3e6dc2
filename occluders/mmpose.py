"""The MMPose plug-in: :class:`OccluderOcclude`, a transform of MMPose's data pipelines.

``OccluderOcclude`` follows the data-pipeline protocol of MMPose 1.x (an
``mmcv.transforms.BaseTransform`` that reads and writes the ``results`` dict of one sample). It
occludes a requested *degree* of each chosen person box (the fraction of its pixels) with one of
the library's kinds, records which keypoints the occlusion covers, and writes the occlusion mask
and the achieved degrees into the sample. Importing this module registers the class under the
name ``"OccluderOcclude"`` in MMPose's ``TRANSFORMS`` registry (when MMPose is installed) and in
mmcv's, so that a config entry builds it::

    custom_imports = dict(imports=["occluders.mmpose"], allow_failed_imports=False)
    train_pipeline = [..., dict(type="OccluderOcclude", kind="mixture", degree=(0.0, 0.7)), ...]

It needs ``mmengine`` and ``mmcv`` (or ``mmcv-lite``, which has the same transform interface and
no compiled operators); the rest of the library does not import them.

Conventions (MMPose's own, summarised):

* ``results["img"]`` is an (H, W, 3) BGR image (MMPose loads images with OpenCV), uint8, or
  float32 in 0..255 after ``LoadImage(to_float32=True)``.
* ``results["bbox"]`` is (N, 4) float32 ``x0, y0, x1, y1`` in pixels of the loaded image, one row
  per person instance; ``results["keypoints"]`` is (N, K, 2) in the same pixels and
  ``results["keypoints_visible"]`` (N, K) (or (N, K, 2): visibility, then a weight) with 1 for a
  labelled keypoint and 0 for an unlabelled one. MMPose uses it as the keypoint's loss weight.
* ``TopdownAffine`` crops the person: it replaces ``img`` with the crop, keeps ``bbox`` and
  ``keypoints`` in the loaded image's pixels, and adds ``transformed_keypoints`` (in the crop's
  pixels), ``input_center``, ``input_scale`` and ``input_size``.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from mmcv.transforms import TRANSFORMS as _MMCV_TRANSFORMS
    from mmcv.transforms import BaseTransform
except ImportError as error:  # pragma: no cover - exercised only without mmcv
    raise ImportError(
        "occluders.mmpose needs mmengine and mmcv (mmcv-lite is enough): "
        "pip install mmengine mmcv-lite (MMPose itself: pip install mmpose)"
    ) from error

from .adapters import (
    BOXES_KEY,
    COCO_OCCLUDED,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    TARGET_KEY,
    KindSpec,
    PersonStep,
    PolicyOwner,
    check_people,
    check_settings,
    choose_people,
    lower_visibility,
    occlude_people,
)
from .core.fill import Fill, FillSpec
from .core.occlusion import Box, check_fraction, check_image, clip_box, degree_of_occlusion
from .core.occlusion import keypoints_occluded as _keypoints_occluded

try:
    from mmpose.registry import TRANSFORMS as _MMPOSE_TRANSFORMS
except ImportError:
    _MMPOSE_TRANSFORMS = None

BOX_SOURCES = ("auto", "bbox", "image")
"""Values of the ``box`` option: where the person boxes come from."""

_SEED_HIGH = 2**63 - 1


def _registered(cls: type) -> type:
    """Register ``cls`` in mmcv's ``TRANSFORMS`` and, when MMPose is installed, in MMPose's."""
    _MMCV_TRANSFORMS.register_module(module=cls, force=True)
    if _MMPOSE_TRANSFORMS is not None:
        _MMPOSE_TRANSFORMS.register_module(module=cls, force=True)
    return cls


@_registered
class OccluderOcclude(PolicyOwner, BaseTransform):
    """Occlude a degree of each person box: the library's occluders as an MMPose transform.

    With probability ``prob``, a target degree is drawn from ``degree`` for each chosen person
    and that fraction of the person box's pixels is covered by the chosen kind (exact up to the
    kind's tolerance, 0.002 of the box by default). Boxes and keypoints keep their positions.
    The transform reads ``img``, ``bbox``, ``keypoints`` (or ``transformed_keypoints``) and
    ``keypoints_visible``, and writes into ``results`` (a new array under each key; the arrays
    it finds are never written to):

    * ``img``: the occluded image (same shape and dtype);
    * ``keypoints_visible``: covered keypoints lowered to ``min(v, occluded_value)``;
    * ``"keypoints_occluded"``: bool (N, K), True where the occlusion covers a keypoint;
    * ``"occlusion_mask"``: bool (H, W) in the pixels of ``img``, True where occluded;
    * ``"occlusion_degree"``: float32 (N,), the degree of that mask in each person box (where
      boxes overlap, another person's occlusion counts too);
    * ``"occlusion_target"``: float32 (N,), the requested degree per person (0 if not occluded);
    * ``"occlusion_boxes"``: int64 (N, 4), the pixel boxes ``x0, y0, x1, y1`` (ends exclusive)
      in ``img`` the degrees refer to.

    These keys are written on every call, also when the transform does not occlude (an empty
    mask, degrees 0). A later ``OccluderOcclude`` adds its occlusion to the mask and flags it
    finds. Without ``bbox`` in the results the person box is the whole image (N = 1).

    Parameters
    ----------
    kind : str, list of str or occluder
        ``"circles"``, ``"rectangle"``, ``"rectangles"``, ``"bars"``, ``"objects"`` (needs
        ``bank``), ``"mixture"`` (the geometric kinds, and objects when ``bank`` is given, one
        drawn uniformly per person), any user-registered kind, or a list of names to mix.
        Or, built in Python, an occluder object used as it is (``bank``, ``kind_params`` and
        ``fill`` are then refused, and an ``Objects`` keeps its own ``bgr``); a config file
        gives the kind by name. Default ``"mixture"``.
    degree : float or (float, float)
        Target degree of occlusion in [0, 1], or a range drawn uniformly. Default (0.0, 0.7),
        the range of Sárándi et al. (2018).
    prob : float
        Probability of occluding a sample. Default 0.5.
    bank : str or path, optional
        Segment bank directory for the ``objects`` kind.
    fill : str, number, sequence of numbers, dict or Fill
        What the geometric kinds paint: a named fill (``"black"``, the default, ``"white"``,
        ``"mean"``, ``"box_mean"``, ``"random"``, ``"random_per_shape"``, ``"noise"``,
        ``"gaussian"``, ``"blur"``), values in the image's units and channel order (B, G, R
        for MMPose's images; 0..255 for uint8), or a fill object or its dict form (a config
        holds ``dict(name="blur", sigma=4)``). See :mod:`occluders.core.fill`.
    people : {"first", "random", "all"}
        Which rows of ``bbox`` are people to occlude: the first (default; a top-down sample has
        one), one drawn uniformly, or every row (bottom-up samples), each to its own degree.
    box : {"auto", "bbox", "image"}
        Where the person boxes come from. ``"bbox"``: the rows of ``results["bbox"]`` in the
        pixels of ``img``. ``"image"``: the whole image is one person box. ``"auto"``
        (default): ``"bbox"``, except after ``TopdownAffine`` (when ``input_center``,
        ``input_scale``, ``input_size`` and ``transformed_keypoints`` are in the results;
        bottom-up transforms write no ``transformed_keypoints``): ``img`` is then the crop, and
        each box is ``bbox`` mapped into the crop by the warp ``TopdownAffine`` applied (the
        axis-aligned box around the four mapped corners, clipped to the crop); the keypoints
        looked up are ``transformed_keypoints``.
    occluded_value : float, optional
        Value covered keypoints take in ``keypoints_visible``; a value only ever decreases
        (``min(v, occluded_value)``). Default None: 1, COCO's "labelled, not visible", which
        leaves MMPose's 0/1 field as it is, so that covered joints stay in the loss (as with
        ``CoarseDropout``, and as Sárándi et al. train). 0 marks them not visible, which drops
        them from the loss; a value in between down-weights them. A boolean field becomes
        False where covered (unless ``occluded_value`` is true).
    channel_order : {"bgr", "rgb"}
        Channel order of ``img``. Default ``"bgr"``, MMPose's; the object segments (stored RGB)
        are swapped to match. Use ``"rgb"`` for an image loaded as RGB.
    kind_params : dict, optional
        Extra constructor arguments per kind, e.g. ``{"circles": {"count": [2, 4]}}``.
    seed : int, numpy.random.Generator or None
        Source of the randomness; the global ``random`` and ``numpy.random`` states are never
        used. An int seeds a generator per process, mixed with the DataLoader worker id and the
        distributed rank when torch reports them, so that workers draw different occlusions. A
        ``numpy.random.Generator`` is used as it is (copied into every worker, which then repeat
        each other: pass one only without workers). None (default): each process seeds its
        generator from ``torch.initial_seed()`` when torch is loaded (MMEngine's
        ``randomness=dict(seed=...)`` sets it in the main process and, per worker and rank, in
        every DataLoader worker), so runs reproduce with the rest of the pipeline; without
        torch, from the operating system.

    Raises
    ------
    TypeError, ValueError
        For a bad argument, naming it.

    Examples
    --------
    >>> import numpy as np
    >>> from occluders.mmpose import OccluderOcclude
    >>> t = OccluderOcclude(kind="circles", degree=0.3, prob=1.0, seed=0)
    >>> results = t({"img": np.full((100, 80, 3), 200, np.uint8),
    ...              "bbox": np.array([[10, 10, 70, 90]], np.float32)})
    >>> round(float(results["occlusion_degree"][0]), 2)
    0.3
    """

    def __init__(
        self,
        kind: KindSpec = "mixture",
        degree: float | Sequence[float] = (0.0, 0.7),
        prob: float = 0.5,
        bank: str | os.PathLike[str] | None = None,
        fill: FillSpec | Fill = "black",
        *,
        people: str = "first",
        box: str = "auto",
        occluded_value: float | None = None,
        channel_order: str = "bgr",
        kind_params: dict[str, dict[str, Any]] | None = None,
        seed: int | np.random.Generator | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(box, str) or box not in BOX_SOURCES:
            raise ValueError(f"box must be one of {', '.join(map(repr, BOX_SOURCES))}; got {box!r}")
        occluded_value, seed = check_settings(channel_order, occluded_value, kind_params, seed)
        self.people = check_people(people)
        self.box = box
        self.occluded_value = occluded_value
        self._configure(kind, bank, fill, kind_params, degree, channel_order, seed)
        self.prob = check_fraction(prob, "prob")

    # -- the transform -----------------------------------------------------------------------

    def transform(self, results: dict) -> dict:
        """Occlude ``results["img"]`` and write the keys listed in the class docstring.

        Parameters
        ----------
        results : dict
            One MMPose sample; see the module docstring for its keys.

        Returns
        -------
        dict
            ``results``, updated.
        """
        if not isinstance(results, dict):
            raise TypeError(f"results must be a dict; got {type(results).__name__}")
        if "img" not in results:
            raise ValueError("OccluderOcclude needs results['img'] (run LoadImage first)")
        frames = results["img"]
        listed = isinstance(frames, list | tuple)
        images = [check_image(f) for f in (frames if listed else [frames])]
        if not images:
            raise ValueError("results['img'] is an empty list")
        shape = images[0].shape
        for f in images[1:]:
            if f.shape[:2] != shape[:2]:
                raise ValueError(
                    f"every frame of results['img'] must be {shape[:2]}; got {f.shape}"
                )
        cropped = self.box == "auto" and _after_topdown_affine(results)
        boxes = self._person_boxes(results, shape, cropped)

        rng = self._rng()
        steps: list[PersonStep] = []
        targets = np.zeros(len(boxes), np.float32)
        if rng.random() < self.prob:
            for i in choose_people(len(boxes), self.people, rng):
                target = self._policy.draw_degree(rng)
                seed = int(rng.integers(0, _SEED_HIGH))
                person = boxes[i]
                if person is not None:
                    steps.append(PersonStep(person, target, seed))
                    targets[i] = target
        if steps:
            occluded = []
            for n, frame in enumerate(images):
                image, frame_mask = self._occlude(frame, steps)
                occluded.append(image)
                if n == 0:
                    mask = frame_mask
            results["img"] = type(frames)(occluded) if listed else occluded[0]
        else:
            mask = np.zeros(shape[:2], np.bool_)
        previous = results.get(OCCLUSION_MASK_KEY)
        if isinstance(previous, np.ndarray) and previous.shape == mask.shape:
            mask = mask | previous.astype(np.bool_)
        results[OCCLUSION_MASK_KEY] = mask
        results[DEGREE_KEY] = np.array(
            [0.0 if b is None else degree_of_occlusion(mask, b) for b in boxes], np.float32
        )
        results[TARGET_KEY] = targets
        results[BOXES_KEY] = np.array([b or (0, 0, 0, 0) for b in boxes], np.int64).reshape(-1, 4)
        self._flag_keypoints(results, mask, cropped)
        return results

    def _occlude(self, image: np.ndarray, steps: list[PersonStep]) -> tuple[np.ndarray, np.ndarray]:
        """Return the occluded frame and its mask (float images are in MMPose's 0..255 range)."""
        if image.dtype.kind != "f":
            out, mask, _ = occlude_people(self._policy.occluder, image, steps)
            return out, mask
        unit = image / image.dtype.type(255)
        out, mask, _ = occlude_people(self._policy.occluder, unit, steps)
        changed = out != unit
        result = image.copy()
        result[changed] = out[changed] * image.dtype.type(255)
        return result, mask

    def _person_boxes(
        self, results: dict, shape: tuple[int, ...], cropped: bool
    ) -> list[Box | None]:
        """Return the clipped pixel box of each person in ``img``; None for one outside it."""
        bbox = results.get("bbox")
        if self.box == "image" or bbox is None:
            return [(0, 0, shape[1], shape[0])]
        rows = np.asarray(bbox, np.float64)
        if rows.ndim == 1 and rows.shape == (4,):
            rows = rows[None]
        if rows.ndim != 2 or rows.shape[1] != 4:
            raise ValueError(
                f"results['bbox'] must be (N, 4) x0, y0, x1, y1 in pixels; got shape {rows.shape}"
            )
        if len(rows) == 0:
            return [(0, 0, shape[1], shape[0])]
        if cropped:
            rows = _warp_boxes(rows, _topdown_warp(results))
        boxes: list[Box | None] = []
        for i, row in enumerate(rows.tolist()):
            if not all(math.isfinite(v) for v in row):
                raise ValueError(
                    f"results['bbox'][{i}] = {row} has a coordinate that is not finite"
                )
            if row[2] < row[0] or row[3] < row[1]:
                raise ValueError(
                    f"results['bbox'][{i}] = {row} is reversed: it needs x1 >= x0 and y1 >= y0"
                )
            try:
                boxes.append(clip_box(row, shape))
            except ValueError:
                boxes.append(None)  # empty, or outside the image: nothing to occlude
        return boxes

    def _flag_keypoints(self, results: dict, mask: np.ndarray, cropped: bool) -> None:
        key = "transformed_keypoints" if cropped else "keypoints"
        keypoints = results.get(key)
        if keypoints is None and cropped:
            key, keypoints = "keypoints", results.get("keypoints")
        if keypoints is None:
            return
        points = np.asarray(keypoints, np.float64)
        if points.ndim == 0:  # TopdownAffine's placeholder for a sample without keypoints
            return
        if points.ndim == 2:
            points = points[None]
        if points.ndim != 3 or points.shape[-1] < 2:
            raise ValueError(
                f"results[{key!r}] must be (N, K, 2) x, y in pixels; got shape {points.shape}"
            )
        flags = (
            _keypoints_occluded(mask, points) if points.size else np.zeros(points.shape[:2], bool)
        )
        previous = results.get(FLAGS_KEY)
        if isinstance(previous, np.ndarray) and previous.shape == flags.shape:
            flags = flags | previous.astype(np.bool_)
        results[FLAGS_KEY] = flags
        visible = results.get("keypoints_visible")
        if visible is not None:
            results["keypoints_visible"] = self._lower(visible, flags)

    def _lower(self, visible: Any, flags: np.ndarray) -> np.ndarray:
        """Return ``keypoints_visible`` with the covered keypoints lowered (a new array)."""
        array = np.asarray(visible)
        weighted = array.ndim == flags.ndim + 1 and array.shape[-1] == 2
        head = array[..., 0] if weighted else array
        if head.shape != flags.shape:
            raise ValueError(
                f"results['keypoints_visible'] must be (N, K) or (N, K, 2), one per keypoint "
                f"{flags.shape}; got shape {array.shape}"
            )
        if not flags.any():
            return array
        where = "results['keypoints_visible']"
        lowered = lower_visibility(head, flags, self.occluded_value, where)
        if not weighted:
            return lowered
        out = np.array(array, copy=True)
        out[..., 0] = lowered
        return out

    def __repr__(self) -> str:
        """Return the constructor call that rebuilds this transform."""
        seed = "<Generator>" if isinstance(self.seed, np.random.Generator) else repr(self.seed)
        return (
            f"{type(self).__name__}(kind={self.kind!r}, degree={self.degree!r}, "
            f"prob={self.prob!r}, bank={self.bank!r}, fill={self.fill!r}, "
            f"people={self.people!r}, box={self.box!r}, occluded_value={self.occluded_value!r}, "
            f"channel_order={self.channel_order!r}, kind_params={self.kind_params!r}, "
            f"seed={seed})"
        )


# -- helpers -----------------------------------------------------------------------------------


def _after_topdown_affine(results: dict) -> bool:
    """Tell whether ``TopdownAffine`` has cropped the sample.

    Bottom-up resizes write ``input_center`` too, but no ``transformed_keypoints``: they move
    ``bbox`` and ``keypoints`` themselves.
    """
    keys = ("input_center", "input_scale", "input_size", "transformed_keypoints")
    return all(k in results for k in keys)


def _topdown_warp(results: dict) -> np.ndarray:
    """Return the 2x3 affine matrix ``TopdownAffine`` used, from what it wrote in ``results``.

    It is MMPose's ``get_warp_matrix`` (``use_udp=False``): the crop of size ``input_size``
    (w, h) centred on ``input_center`` with the width of ``input_scale``, rotated by
    ``bbox_rotation`` degrees. With ``use_udp=True`` the warp differs by at most a pixel.
    """
    center = np.asarray(results["input_center"], np.float64).reshape(-1)[:2]
    scale = np.asarray(results["input_scale"], np.float64).reshape(-1)[:2]
    w, h = (float(v) for v in results["input_size"])
    rotation = results.get("bbox_rotation")
    rot = 0.0 if rotation is None else float(np.asarray(rotation, np.float64).reshape(-1)[0])
    if not (np.isfinite(center).all() and np.isfinite(scale).all() and scale[0] > 0):
        raise ValueError(
            f"results['input_center'] and results['input_scale'] must be finite, with a positive "
            f"width; got {center.tolist()} and {scale.tolist()}"
        )
    k = w / scale[0]
    a = math.radians(rot)
    cos, sin = math.cos(a) * k, math.sin(a) * k
    # MMPose's warp turns the source direction (rotated by +rot) onto the output's x axis.
    linear = np.array([[cos, sin], [-sin, cos]])
    shift = np.array([w / 2, h / 2]) - linear @ center
    return np.hstack([linear, shift[:, None]])


def _warp_boxes(rows: np.ndarray, warp: np.ndarray) -> np.ndarray:
    """Return the axis-aligned boxes around the four warped corners of each row."""
    x0, y0, x1, y1 = rows.T
    corners = np.stack(
        [np.stack([x0, y0], -1), np.stack([x1, y0], -1), np.stack([x0, y1], -1),
         np.stack([x1, y1], -1)], axis=1
    )  # fmt: skip
    mapped = corners @ warp[:, :2].T + warp[:, 2]
    return np.concatenate([mapped.min(axis=1), mapped.max(axis=1)], axis=1)


__all__ = [
    "BOXES_KEY",
    "COCO_OCCLUDED",
    "DEGREE_KEY",
    "FLAGS_KEY",
    "OCCLUSION_MASK_KEY",
    "TARGET_KEY",
    "OccluderOcclude",
]


def __getattr__(name: str) -> Any:
    # MASK_KEY is the 0.1.0 name of OCCLUSION_MASK_KEY, which every adapter shares.
    if name == "MASK_KEY":
        warnings.warn(
            f"{__name__}.MASK_KEY is deprecated: it is spelled OCCLUSION_MASK_KEY, as in every "
            "adapter (MASK_KEY goes in 0.3.0)",
            DeprecationWarning,
            stacklevel=2,
        )
        return OCCLUSION_MASK_KEY
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
