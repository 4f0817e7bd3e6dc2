"""The Ultralytics plug-in: :class:`Occlude`, a transform of Ultralytics' YOLO data pipelines.

``Occlude`` follows the transform protocol of Ultralytics 8.x (``ultralytics.data.augment``): a
callable that takes the ``labels`` dict of one training image and returns it. It occludes a
requested *degree* of each chosen person box (the fraction of its pixels) with one of the
library's kinds, lowers the visibility of the keypoints it covers, and writes the occlusion mask
and the achieved degrees into the dict. :func:`add_to_trainer` and :func:`add_to_dataset` put it
into a trainer's pipeline without changing Ultralytics' files::

    from ultralytics import YOLO
    from occluders.ultralytics import Occlude, add_to_trainer

    model = YOLO("yolo11n-pose.yaml")
    add_to_trainer(model, Occlude(kind="mixture", degree=(0.0, 0.7), p=0.5))
    model.train(data="coco8-pose.yaml", epochs=100)

It needs the ``ultralytics`` package (AGPL-3.0, the user's choice); the rest of the library does
not import it.

Conventions (Ultralytics' own, summarised):

* ``labels["img"]`` is an (H, W, 3) BGR uint8 image (Ultralytics loads images with OpenCV).
* ``labels["instances"]`` is an ``ultralytics.utils.instance.Instances``: boxes (N, 4) in one of
  the formats ``"xyxy"``, ``"xywh"`` (centre, size) or ``"ltwh"`` (top-left, size), and
  keypoints (N, K, 3) ``x, y, visibility`` (or (N, K, 2) without visibility), all normalised to
  [0, 1] by the image size or in pixels, as ``Instances.normalized`` says. ``labels["cls"]``
  is (N, 1), the class of each instance.
* A visibility of 0 marks a keypoint that is unlabelled or out of the frame (the geometric
  transforms set it); Ultralytics' pose loss (``v8PoseLoss``) trains the location and the
  presence of every keypoint whose visibility is not 0, so 1 ("labelled, not visible" in COCO)
  and 2 ("visible") count the same.
* The training pipeline is a ``Compose``: mosaic and the geometric transforms
  (``RandomPerspective``, or ``LetterBox`` without augmentation), mix-ups, colour and flips,
  and last ``Format``, which turns the sample into tensors. ``Occlude`` goes right before
  ``Format``, so that the degree refers to the image the model sees.
"""

from __future__ import annotations

import copy
import math
import numbers
import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

try:
    from ultralytics.data.augment import Compose, Format
    from ultralytics.utils.instance import Instances
except ImportError as error:  # pragma: no cover - exercised only without ultralytics
    raise ImportError(
        "occluders.ultralytics needs Ultralytics (AGPL-3.0): "
        "pip install 'occluders[ultralytics]' (or pip install ultralytics)"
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

_SEED_HIGH = 2**63 - 1


class Occlude(PolicyOwner):
    """Occlude a degree of each person box: the library's occluders as an Ultralytics transform.

    With probability ``p``, a target degree is drawn from ``degree`` for each chosen person and
    that fraction of the person box's pixels is covered by the chosen kind (exact up to the
    kind's tolerance, 0.002 of the box by default, and up to ``1 / area`` in a box of few
    pixels). Boxes and keypoints keep their positions. The transform reads ``img``,
    ``instances`` and ``cls`` and writes into ``labels``:

    * ``img``: the occluded image, a new array of the same shape and dtype (the array it finds
      is never written to; when nothing is occluded it stays in place);
    * ``instances``: where a keypoint's visibility changes, a copy of the ``Instances`` (its
      arrays copied too) with the covered keypoints lowered to ``min(v, occluded_value)`` (the
      ``Instances`` and the arrays it finds are never written to);
    * ``"keypoints_occluded"``: bool (N, K), True where the occlusion covers a keypoint (only
      when the instances have keypoints);
    * ``"occlusion_mask"``: bool (H, W) in the pixels of ``img``, True where occluded (left
      out with ``return_mask=False``);
    * ``"occlusion_degree"``: float32 (N,), the degree of that mask in each instance's box
      (where boxes overlap, another person's occlusion counts too);
    * ``"occlusion_target"``: float32 (N,), the requested degree per instance (0 if not
      occluded);
    * ``"occlusion_boxes"``: int64 (N, 4), the pixel boxes ``x0, y0, x1, y1`` (ends exclusive)
      in ``img`` the degrees refer to.

    These keys are written on every call, also when the transform does not occlude (an empty
    mask, degrees 0) and for an image without instances (N = 0). ``Format`` leaves them in the
    sample and the dataset's ``collate_fn`` gathers them into a tuple per key, one entry per
    image of the batch. A later ``Occlude`` adds its occlusion to the mask and flags it finds.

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
        Target degree of occlusion in [0, 1], or a range drawn uniformly per person. Default
        (0.0, 0.7), the range of Sárándi et al. (2018).
    p : float
        Probability of occluding an image. Default 0.5.
    bank : str or path, optional
        Segment bank directory for the ``objects`` kind.
    fill : str, number, sequence of numbers or Fill
        What the geometric kinds paint: a named fill (``"black"``, the default, ``"white"``,
        ``"mean"``, ``"random"``, ``"noise"``, ...), values in the image's units and channel
        order (B, G, R for Ultralytics' images; 0..255 for uint8), or a fill object. See
        :mod:`occluders.core.fill`.
    people : {"all", "first", "random"}
        Which of the person instances to occlude: every one (default), each to its own degree,
        the first row, or one drawn uniformly. A YOLO image holds every person of the scene in
        no particular order, so ``"all"`` is the default here (the crop-based adapters default
        to ``"first"``).
    classes : sequence of int, optional
        The classes (values of ``labels["cls"]``) that are people. Default None: every instance
        (a pose dataset has one class, the person).
    occluded_value : float, optional
        Value covered keypoints take in the visibility column; a value only ever decreases
        (``min(v, occluded_value)``). Default None: 1, COCO's "labelled, not visible". The
        pose loss of Ultralytics skips only keypoints of visibility 0, so 1 keeps a covered
        keypoint in the location loss and its presence target at 1: the model keeps learning
        where hidden joints are, as on the occluded joints COCO labels (and as Sárándi et al.
        train). 0 drops covered keypoints from the location loss and trains the model to call
        them absent.
    channel_order : {"bgr", "rgb"}
        Channel order of ``img``. Default ``"bgr"``, Ultralytics'; the object segments (stored
        RGB) are swapped to match.
    kind_params : dict, optional
        Extra constructor arguments per kind, e.g. ``{"circles": {"count": [2, 4]}}``.
    return_mask : bool
        Write ``"occlusion_mask"`` into the labels. Default True. The mask travels with the
        sample through the DataLoader (H x W bytes per image); False leaves it out.
    seed : int, numpy.random.Generator or None
        Source of the randomness; the global ``random`` and ``numpy.random`` states are never
        used. An int seeds a generator per process, mixed with the DataLoader worker id and the
        distributed rank when torch reports them, so that workers draw different occlusions. A
        ``numpy.random.Generator`` is used as it is (copied into every worker, which then repeat
        each other: pass one only without workers). None (default): each process seeds its
        generator from ``torch.initial_seed()`` when torch is loaded. The trainer seeds torch
        from its ``seed`` argument, and its DataLoader gives every worker a seed of its own from
        a generator seeded by ``seed`` and the rank, so runs reproduce with the rest of the
        pipeline; without torch, the operating system seeds it.

    record_mask : bool, optional
        Deprecated spelling of ``return_mask``: it warns with a ``DeprecationWarning`` and goes
        in 0.3.0 (so does the attribute).

    Raises
    ------
    TypeError, ValueError
        For a bad argument, naming it.

    Examples
    --------
    >>> import numpy as np
    >>> from ultralytics.utils.instance import Instances
    >>> from occluders.ultralytics import Occlude
    >>> labels = {
    ...     "img": np.full((100, 80, 3), 200, np.uint8),
    ...     "cls": np.zeros((1, 1), np.float32),
    ...     "instances": Instances(np.array([[10, 10, 70, 90]], np.float32),
    ...                            bbox_format="xyxy", normalized=False),
    ... }
    >>> out = Occlude(kind="circles", degree=0.3, p=1.0, seed=0)(labels)
    >>> round(float(out["occlusion_degree"][0]), 2)
    0.3
    """

    def __init__(
        self,
        kind: KindSpec = "mixture",
        degree: float | Sequence[float] = (0.0, 0.7),
        p: float = 0.5,
        bank: str | os.PathLike[str] | None = None,
        fill: FillSpec | Fill = "black",
        *,
        people: str = "all",
        classes: Sequence[int] | None = None,
        occluded_value: float | None = None,
        channel_order: str = "bgr",
        kind_params: dict[str, dict[str, Any]] | None = None,
        return_mask: bool = True,
        seed: int | np.random.Generator | None = None,
        record_mask: bool | None = None,
    ) -> None:
        occluded_value, seed = check_settings(channel_order, occluded_value, kind_params, seed)
        if record_mask is not None:
            warnings.warn(
                "Occlude(record_mask=...) is deprecated: it is spelled return_mask, as in the "
                "other adapters (record_mask goes in 0.3.0)",
                DeprecationWarning,
                stacklevel=2,
            )
            if not return_mask:
                raise ValueError("pass return_mask only (record_mask is its deprecated spelling)")
            return_mask = record_mask
        if not isinstance(return_mask, bool):
            raise TypeError(f"return_mask must be True or False; got {return_mask!r}")
        self.classes = _check_classes(classes)
        self.people = check_people(people)
        self.occluded_value = occluded_value
        self.return_mask = return_mask
        self._configure(kind, bank, fill, kind_params, degree, channel_order, seed)
        self.p = check_fraction(p, "p")

    @property
    def record_mask(self) -> bool:
        """Deprecated spelling of :attr:`return_mask` (it warns; goes in 0.3.0)."""
        warnings.warn(
            "Occlude.record_mask is deprecated: it is spelled Occlude.return_mask now "
            "(record_mask goes in 0.3.0)",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.return_mask

    def __setstate__(self, state: dict[str, Any]) -> None:
        if "record_mask" in state:  # pickled by 0.1.0
            state["return_mask"] = state.pop("record_mask")
        super().__setstate__(state)

    # -- the transform -----------------------------------------------------------------------

    def __call__(self, labels: dict) -> dict:
        """Occlude ``labels["img"]`` and write the keys listed in the class docstring.

        Parameters
        ----------
        labels : dict
            One sample of an Ultralytics pipeline; see the module docstring for its keys.
            Without ``instances`` the sample has no person (N = 0).

        Returns
        -------
        dict
            ``labels``, updated.
        """
        if not isinstance(labels, dict):
            raise TypeError(f"labels must be a dict; got {type(labels).__name__}")
        if "img" not in labels:
            raise ValueError("Occlude needs labels['img'], the (H, W, 3) image")
        image = check_image(labels["img"])
        instances = labels.get("instances")
        if instances is not None and not isinstance(instances, Instances):
            raise TypeError(
                f"labels['instances'] must be an ultralytics.utils.instance.Instances; "
                f"got {type(instances).__name__}"
            )
        rows, points = _pixel_instances(instances, image.shape)
        boxes = _clipped_boxes(rows, image.shape)
        people = self._people(labels, len(boxes))

        rng = self._rng()
        steps: list[PersonStep] = []
        targets = np.zeros(len(boxes), np.float32)
        if rng.random() < self.p:
            for j in choose_people(len(people), self.people, rng):
                i = people[j]
                target = self._policy.draw_degree(rng)
                seed = int(rng.integers(0, _SEED_HIGH))
                person = boxes[i]
                if person is not None:
                    steps.append(PersonStep(person, target, seed))
                    targets[i] = target
        if steps:
            occluded, mask, _ = occlude_people(self._policy.occluder, image, steps)
            labels["img"] = occluded
        else:
            mask = np.zeros(image.shape[:2], np.bool_)
        previous = labels.get(OCCLUSION_MASK_KEY)
        if isinstance(previous, np.ndarray) and previous.shape == mask.shape:
            mask = mask | previous.astype(np.bool_)
        if self.return_mask:
            labels[OCCLUSION_MASK_KEY] = mask
        labels[DEGREE_KEY] = np.array(
            [0.0 if b is None else degree_of_occlusion(mask, b) for b in boxes], np.float32
        )
        labels[TARGET_KEY] = targets
        labels[BOXES_KEY] = np.array([b or (0, 0, 0, 0) for b in boxes], np.int64).reshape(-1, 4)
        if instances is not None and points is not None:
            self._flag_keypoints(labels, instances, points, mask)
        return labels

    def _people(self, labels: dict, count: int) -> list[int]:
        """Return the rows of the instances that are people (all, or those of ``classes``)."""
        if self.classes is None or count == 0:
            return list(range(count))
        if "cls" not in labels:
            raise ValueError(
                f"classes={list(self.classes)} needs labels['cls'], the class of each instance"
            )
        cls = np.asarray(labels["cls"]).reshape(-1)
        if len(cls) != count:
            raise ValueError(
                f"labels['cls'] must hold one class per instance ({count}); got shape "
                f"{np.shape(labels['cls'])}"
            )
        return [i for i, c in enumerate(cls.tolist()) if c in self.classes]

    def _flag_keypoints(
        self, labels: dict, instances: Instances, points: np.ndarray, mask: np.ndarray
    ) -> None:
        flags = (
            _keypoints_occluded(mask, points) if points.size else np.zeros(points.shape[:2], bool)
        )
        previous = labels.get(FLAGS_KEY)
        if isinstance(previous, np.ndarray) and previous.shape == flags.shape:
            flags = flags | previous.astype(np.bool_)
        labels[FLAGS_KEY] = flags
        keypoints = np.asarray(instances.keypoints)
        if keypoints.shape[-1] < 3 or not flags.any():
            return  # no visibility column to lower, or nothing covered
        visible = keypoints[..., 2]
        where = "the keypoints' visibility"
        lowered = lower_visibility(visible, flags, self.occluded_value, where)
        if (lowered == visible).all():
            return
        # A deep copy: the later steps (Format) convert boxes and keypoints in place, and the
        # objects and arrays the caller passed must not change with it.
        changed = copy.deepcopy(instances)
        changed.keypoints[..., 2] = lowered
        labels["instances"] = changed

    def __repr__(self) -> str:
        """Return the constructor call that rebuilds this transform."""
        seed = "<Generator>" if isinstance(self.seed, np.random.Generator) else repr(self.seed)
        classes = None if self.classes is None else list(self.classes)
        return (
            f"{type(self).__name__}(kind={self.kind!r}, degree={self.degree!r}, p={self.p!r}, "
            f"bank={self.bank!r}, fill={self.fill!r}, people={self.people!r}, "
            f"classes={classes!r}, occluded_value={self.occluded_value!r}, "
            f"channel_order={self.channel_order!r}, kind_params={self.kind_params!r}, "
            f"return_mask={self.return_mask!r}, seed={seed})"
        )


# -- putting it into a pipeline ----------------------------------------------------------------


def add_to_dataset(dataset: Any, transform: Callable[[dict], dict]) -> bool:
    """Insert ``transform`` right before ``Format`` in a dataset's pipeline, now and on rebuilds.

    The transform goes into ``dataset.transforms`` (a ``Compose`` that ends with ``Format``),
    after the geometric, mixing, colour and flip transforms, so that it sees the image the model
    is trained on. Ultralytics builds the pipeline again in ``close_mosaic`` (the last
    ``close_mosaic`` epochs of a run): the dataset's ``build_transforms`` is wrapped, on this
    dataset object only, so that every pipeline it builds gets the transform too. Nothing of
    Ultralytics' code or classes changes. Adding the same transform again does nothing; a
    second transform goes after the first.

    Parameters
    ----------
    dataset : ultralytics.data.YOLODataset
        Any dataset with ``transforms`` and ``build_transforms(hyp)`` (a ``YOLODataset``, a
        ``YOLOConcatDataset`` of them, or a subclass).
    transform : callable
        Called on the ``labels`` dict of each sample, e.g. an :class:`Occlude`.

    Returns
    -------
    bool
        True if the transform was added, False if it was there already.

    Raises
    ------
    TypeError
        If ``dataset`` has no such pipeline or ``transform`` is not callable.
    ValueError
        If the pipeline has no ``Format`` step.
    """
    if not callable(transform):
        raise TypeError(f"transform must be callable on a labels dict; got {transform!r}")
    parts = getattr(dataset, "datasets", None)
    if isinstance(parts, list) and not hasattr(dataset, "transforms"):  # YOLOConcatDataset
        results = [add_to_dataset(part, transform) for part in parts]
        return any(results)
    pipeline = getattr(dataset, "transforms", None)
    build = getattr(dataset, "build_transforms", None)
    if not isinstance(pipeline, Compose) or not callable(build):
        raise TypeError(
            f"dataset must be an Ultralytics dataset with transforms (a Compose) and "
            f"build_transforms(hyp); got {type(dataset).__name__}"
        )
    added = _insert_before_format(pipeline, transform)
    wrapped = build
    while isinstance(wrapped, _WithTransform):
        if wrapped.transform is transform:
            return added
        wrapped = wrapped.build
    dataset.build_transforms = _WithTransform(build, transform)
    return True


def add_to_trainer(target: Any, transform: Callable[[dict], dict]) -> None:
    """Make a trainer add ``transform`` to its training pipeline (see :func:`add_to_dataset`).

    Registers a callback on ``on_pretrain_routine_end`` (the training DataLoader exists, no
    batch has been trained on) and on ``on_train_epoch_start`` (a loader rebuilt during the run
    gets it too), through Ultralytics' callback interface. DataLoader workers that have started
    already (Ultralytics 8.3.0 starts them with the loader) are restarted with the loader's
    ``reset``, so that they load with the transform. The validation pipeline is left alone.

    Parameters
    ----------
    target : ultralytics.YOLO or ultralytics.engine.trainer.BaseTrainer
        A model, before ``model.train(...)`` (its callbacks go to the trainer it builds), or a
        trainer, before ``trainer.train()``. Anything with ``add_callback(event, func)``.
    transform : callable
        Called on the ``labels`` dict of each training sample, e.g. an :class:`Occlude`.

    Raises
    ------
    TypeError
        If ``target`` takes no callbacks or ``transform`` is not callable.
    """
    if not callable(transform):
        raise TypeError(f"transform must be callable on a labels dict; got {transform!r}")
    if not callable(getattr(target, "add_callback", None)):
        raise TypeError(
            f"target must be an Ultralytics model (YOLO) or trainer, with add_callback(event, "
            f"func); got {type(target).__name__}"
        )
    callback = _AddToTrainLoader(transform)
    target.add_callback("on_pretrain_routine_end", callback)
    target.add_callback("on_train_epoch_start", callback)


class _WithTransform:
    """A dataset's ``build_transforms`` that inserts a transform into every pipeline it builds.

    A class rather than a closure, so that a dataset sent to spawned DataLoader workers pickles.
    """

    def __init__(self, build: Callable[[Any], Any], transform: Callable[[dict], dict]) -> None:
        self.build = build
        self.transform = transform

    def __call__(self, hyp: Any) -> Any:
        pipeline = self.build(hyp)
        _insert_before_format(pipeline, self.transform)
        return pipeline


class _AddToTrainLoader:
    """The callback of :func:`add_to_trainer`: add the transform to the training dataset."""

    def __init__(self, transform: Callable[[dict], dict]) -> None:
        self.transform = transform

    def __call__(self, trainer: Any) -> None:
        loader = getattr(trainer, "train_loader", None)
        if loader is None:
            return
        if add_to_dataset(loader.dataset, self.transform):
            # Workers started before this copied the dataset: start them again (Ultralytics'
            # own way after changing a dataset), so that they load with the transform.
            if getattr(loader, "iterator", None) is not None and hasattr(loader, "reset"):
                loader.reset()


def _insert_before_format(pipeline: Any, transform: Callable[[dict], dict]) -> bool:
    """Insert ``transform`` before the first ``Format`` of ``pipeline``; False if it is there."""
    steps = pipeline.transforms
    if any(step is transform for step in steps):
        return False
    for i, step in enumerate(steps):
        if isinstance(step, Format):
            steps.insert(i, transform)
            return True
    raise ValueError(
        f"the dataset's pipeline has no Format step to insert the transform before: {pipeline!r}"
    )


# -- helpers -----------------------------------------------------------------------------------


def _pixel_instances(
    instances: Instances | None, shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray | None]:
    """Return the boxes (N, 4) ``x0, y0, x1, y1`` and keypoints (N, K, 2) in pixels of the image.

    Read through Ultralytics' own conversions (``convert_bbox``, ``denormalize``) on a copy,
    so that the instances passed in keep their format, normalisation and arrays.
    """
    if instances is None:
        return np.zeros((0, 4)), None
    if len(instances) == 0:
        if instances.keypoints is None:
            return np.zeros((0, 4)), None
        k = np.shape(instances.keypoints)[1] if np.ndim(instances.keypoints) == 3 else 0
        return np.zeros((0, 4)), np.zeros((0, k, 2))
    bboxes = np.asarray(instances.bboxes)
    if bboxes.ndim != 2 or bboxes.shape[1] != 4:
        raise ValueError(
            f"labels['instances'] must hold (N, 4) boxes; got shape {bboxes.shape} (oriented "
            f"boxes are not supported)"
        )
    keypoints = instances.keypoints
    if keypoints is not None:
        keypoints = np.asarray(keypoints)
        if keypoints.ndim != 3 or keypoints.shape[-1] < 2 or len(keypoints) != len(bboxes):
            raise ValueError(
                f"labels['instances'].keypoints must be (N, K, 2) or (N, K, 3) with N = "
                f"{len(bboxes)}; got shape {keypoints.shape}"
            )
        keypoints = keypoints[..., :2].astype(np.float64)
    view = Instances(
        np.array(bboxes, np.float64),
        segments=np.zeros((0, 0, 2)),  # Ultralytics 8.3.0 keeps None, which denormalize refuses
        keypoints=keypoints,
        bbox_format=instances._bboxes.format,  # Instances keeps its format only there
        normalized=instances.normalized,
    )
    view.convert_bbox("xyxy")
    view.denormalize(shape[1], shape[0])
    return np.asarray(view.bboxes, np.float64), view.keypoints


def _clipped_boxes(rows: np.ndarray, shape: tuple[int, ...]) -> list[Box | None]:
    """Return each row clipped to the image (see :func:`~occluders.clip_box`); None if empty."""
    boxes: list[Box | None] = []
    for i, row in enumerate(rows.tolist()):
        if not all(math.isfinite(v) for v in row):
            raise ValueError(
                f"labels['instances'] box {i} = {row} (x0, y0, x1, y1 in pixels) has a "
                f"coordinate that is not finite"
            )
        if row[2] < row[0] or row[3] < row[1]:
            raise ValueError(
                f"labels['instances'] box {i} = {row} (x0, y0, x1, y1 in pixels) is reversed: "
                f"it needs a width and height of at least 0"
            )
        try:
            boxes.append(clip_box(row, shape))
        except ValueError:
            boxes.append(None)  # empty, or outside the image: nothing to occlude
    return boxes


def _check_classes(classes: Sequence[int] | None) -> tuple[int, ...] | None:
    if classes is None:
        return None
    if isinstance(classes, str) or not isinstance(classes, Sequence):
        raise TypeError(f"classes must be a sequence of ints or None; got {classes!r}")
    for c in classes:
        if isinstance(c, bool) or not isinstance(c, numbers.Integral):
            raise TypeError(f"classes must be a sequence of ints or None; got {classes!r}")
    return tuple(int(c) for c in classes)


__all__ = [
    "BOXES_KEY",
    "COCO_OCCLUDED",
    "DEGREE_KEY",
    "FLAGS_KEY",
    "OCCLUSION_MASK_KEY",
    "TARGET_KEY",
    "Occlude",
    "add_to_dataset",
    "add_to_trainer",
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
