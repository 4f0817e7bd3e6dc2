"""Samples, kinds and the seeded cases of the occluded test set.

Case ``(sample, kind, repeat)`` draws all its randomness from
``numpy.random.default_rng(case_seed(seed, sample, kind, repeat))``, whatever the degree: the
same layout of shapes grows with the degree (a paired design that makes curves smooth), and
adding samples, kinds, degrees or repeats never changes the other cases.
"""

from __future__ import annotations

import numbers
import os
import sys
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import params
from ..core.aim import Aim, check_joint_radius
from ..core.occluder import Occluder, prepare_region, region_occlusion
from ..core.occlusion import (
    _NO_VALUE,
    Box,
    Occlusion,
    _deprecated_keyword,
    check_fraction,
    check_image,
    check_region,
    clip_box,
    empty_occlusion,
    region_box,
)
from ..core.policy import Mixture, RandomOcclusion, build_occluder
from ..kinds.geometric import GEOMETRIC_KINDS

DEFAULT_DEGREES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
"""Requested degrees evaluated by default: 0 to 70 %, the range of the paper's Fig. 4."""

KindSpec = str | Occluder | Mixture
"""A kind: a registered kind name, ``"mixture"``, an occluder or a :class:`~occluders.Mixture`."""

MIXTURE_KINDS = {
    "mixture": (*GEOMETRIC_KINDS, "objects"),
    "mixture+objects": (*GEOMETRIC_KINDS, "objects"),
}
"""The mixtures available by name and the kinds they draw from, one per case: the geometric
kinds, plus ``"objects"`` when the run has a bank (as :func:`occluders.build_occluder` and the
transforms mean ``"mixture"``). ``"mixture+objects"`` is a deprecated name of ``"mixture"`` with a
bank (it needs one); it keeps its label, and so the seeds of its cases."""

SAMPLE_KEYS = ("image", "bbox", "keypoints", "target", "scale", "region")
"""Keys of a sample mapping (``"box"`` is accepted for ``"bbox"``)."""


@dataclass(frozen=True, eq=False, init=False)
class Sample:
    """One test sample.

    Parameters
    ----------
    image : numpy.ndarray
        (H, W) or (H, W, C) image that the occluders accept (uint8, uint16, float32, float64).
    bbox : sequence of 4 numbers or None
        Person box ``(x0, y0, x1, y1)`` in pixels, ``x1``, ``y1`` exclusive; None is the whole
        image. The degree of occlusion refers to it (clipped to the image).
    keypoints : numpy.ndarray or None
        (K, 2+) keypoint positions ``x, y`` in image pixels (further columns ignored; NaN for
        unlabelled ones). When given and the error is per keypoint, errors are split into
        occluded and visible keypoints with :meth:`Occlusion.occluded`.
    target : object
        Ground truth handed to the ``error`` function (anything it understands).
    scale : float or None
        A per-sample length in pixels (e.g. head or torso size) for ``normalize="scale"``.
    region : numpy.ndarray or None
        Bool (or 0/1 integer) ``(H, W)`` mask of the person (keyword only): the degree of
        occlusion of every case is then the fraction of the region's pixels occluded
        (``Occlusion.degree``; ``Occlusion.box_degree`` is the box's), the shapes placed over
        ``bbox`` (which the region must lie inside) or, without one, over the region's
        bounding box. None (default): the degree refers to the box.
    box : sequence of 4 numbers, optional
        Deprecated spelling of ``bbox`` (keyword only); warns with a DeprecationWarning.
    """

    image: np.ndarray
    bbox: Sequence[float] | None
    keypoints: np.ndarray | None
    target: Any
    scale: float | None
    region: np.ndarray | None

    def __init__(
        self,
        image: np.ndarray,
        bbox: Sequence[float] | None = None,
        keypoints: np.ndarray | None = None,
        target: Any = None,
        scale: float | None = None,
        *,
        region: np.ndarray | None = None,
        box: Sequence[float] | None = None,
    ) -> None:
        if box is not None:
            if bbox is not None:
                raise TypeError("Sample takes bbox or box (its deprecated name), not both")
            warnings.warn(
                "Sample(box=...) is deprecated; the person box is called bbox",
                DeprecationWarning,
                stacklevel=2,
            )
            bbox = box
        for name, value in zip(
            ("image", "bbox", "keypoints", "target", "scale", "region"),
            (image, bbox, keypoints, target, scale, region),
            strict=True,
        ):
            object.__setattr__(self, name, value)

    @property
    def box(self) -> Sequence[float] | None:
        """Deprecated name of :attr:`bbox`."""
        warnings.warn(
            "Sample.box is deprecated; the person box is called bbox",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.bbox


def sample_box(sample: Sample) -> Box:
    """Return the box a sample's shapes are placed over, ``(x0, y0, x1, y1)``, ends exclusive.

    Its ``bbox`` clipped to the image; without one, its region's bounding box; without either,
    the whole image.
    """
    if sample.bbox is None and sample.region is not None:
        return region_box(sample.region)
    return clip_box(sample.bbox, sample.image.shape)


def as_samples(items: Iterable[Any]) -> list[Sample]:
    """Return ``items`` as :class:`Sample` objects; an error names the sample's index."""
    out = []
    for k, item in enumerate(items):
        try:
            out.append(as_sample(item))
        except (TypeError, ValueError) as e:
            raise type(e)(f"sample {k}: {e}") from None
    return out


def as_sample(item: Sample | Mapping[str, Any] | Sequence[Any]) -> Sample:
    """Return ``item`` as a :class:`Sample`.

    Accepted: a :class:`Sample`; a mapping with the key ``image`` and optionally ``bbox`` (or
    ``box``), ``keypoints``, ``target``, ``scale``, ``region``; or a tuple
    ``(image, bbox[, keypoints[, target[, scale]]])``.

    Raises
    ------
    TypeError
        For anything else, an image that is not an image array, or a bbox that is not four
        numbers.
    ValueError
        For keypoints that are not (K, 2+), a mapping with both ``bbox`` and ``box``, a
        bbox that is reversed, empty or outside the image (:func:`~occluders.clip_box`), or a
        region that is not a non-empty 0/1 mask of the image's shape inside the bbox.
    """
    if isinstance(item, Sample):
        sample = item
    elif isinstance(item, Mapping):
        unknown = set(item) - {*SAMPLE_KEYS, "box"}
        if "image" not in item or unknown:
            raise TypeError(
                "a sample mapping needs the key 'image' and may have 'bbox' (or 'box'), "
                f"'keypoints', 'target', 'scale', 'region'; got keys {sorted(item)}"
            )
        if "bbox" in item and "box" in item:
            raise ValueError("a sample mapping has 'bbox' or 'box' (the same thing), not both")
        values = dict(item)
        if "box" in values:
            values["bbox"] = values.pop("box")
        sample = Sample(**values)
    elif isinstance(item, tuple | list) and 1 <= len(item) <= 5:
        sample = Sample(*item)
    else:
        raise TypeError(
            "a sample must be an occluders.robustness.Sample, a mapping with 'image' or a tuple "
            f"(image, bbox[, keypoints[, target[, scale]]]); got {type(item).__name__}"
        )
    check_image(sample.image)
    box = clip_box(sample.bbox, sample.image.shape)  # a bad box is named now, not at occlusion
    kp, region = sample.keypoints, sample.region
    if kp is not None:
        kp = np.asarray(kp, dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] < 2:
            raise ValueError(f"sample keypoints must have shape (K, 2+); got {kp.shape}")
    if region is not None:
        region, _ = check_region(region, sample.image.shape, None if sample.bbox is None else box)
    if kp is not sample.keypoints or region is not sample.region:
        sample = Sample(sample.image, sample.bbox, kp, sample.target, sample.scale, region=region)
    return sample


def resolve_kinds(
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    bank: str | os.PathLike[str] | None = None,
    fill: Any = "black",
) -> list[tuple[str, Occluder | Mixture]]:
    """Turn a kinds specification into ``(label, occluder)`` pairs.

    Parameters
    ----------
    kinds : kind, sequence of kinds, mapping label -> kind, or None
        A kind is a registered name (``"circles"``, ``"objects"``, ...), ``"mixture"`` (a
        :class:`~occluders.Mixture` of the geometric kinds, plus objects when ``bank`` is given,
        one drawn per case), an occluder or a Mixture. ``"mixture+objects"`` is a deprecated
        name of ``"mixture"`` with a bank. Names are built with
        :func:`occluders.build_occluder`. An object's label is its ``name``; use a mapping to
        give several occluders of one kind distinct labels.
        None: the geometric kinds, plus ``"objects"`` when ``bank`` is given.
    bank : path, optional
        Segment bank directory for the objects kind given by name; its **test** split is used,
        so a model trained on the train split is tested on unseen objects. (For another split
        or bank object, pass an ``occluders.Objects`` occluder as the kind.)
    fill : fill spec
        Fill of the non-objects kinds given by name (see :mod:`occluders.core.fill`).

    Returns
    -------
    list of (str, occluder)

    Raises
    ------
    TypeError
        If a kind is of the wrong type (a RandomOcclusion is refused: it draws its own degree).
    ValueError
        If a name is unknown, objects have no bank, or two kinds share a label.
    """
    if kinds is None:
        kinds = [*GEOMETRIC_KINDS, *(["objects"] if bank is not None else [])]
    if isinstance(kinds, str | Occluder | Mixture):
        kinds = [kinds]
    items: list[tuple[str | None, object]]
    if isinstance(kinds, Mapping):
        items = list(kinds.items())
    elif isinstance(kinds, Sequence):
        items = [(None, k) for k in kinds]
    else:
        raise TypeError(f"kinds must be a kind, a sequence or a mapping of kinds; got {kinds!r}")
    if not items:
        raise ValueError("kinds must not be empty")

    def build(name: str) -> Occluder | Mixture:
        if name == "mixture+objects":
            warnings.warn(
                "the kind 'mixture+objects' is deprecated; 'mixture' draws objects too when "
                "the run has a bank",
                DeprecationWarning,
                stacklevel=3,
            )
            if bank is None:
                raise ValueError("kind 'mixture+objects' needs a segment bank: pass bank=PATH")
            name = "mixture"
        uses_objects = bank is not None and name in ("objects", "mixture")
        params = {"objects": {"split": "test"}} if uses_objects else None
        return build_occluder(name, bank=bank, fill=fill, kind_params=params)

    out: list[tuple[str, Occluder | Mixture]] = []
    for label, kind in items:
        if isinstance(kind, RandomOcclusion):
            raise TypeError(
                "kinds must be occluders, Mixtures or kind names; a RandomOcclusion draws its own "
                "degree, pass its .occluder instead"
            )
        if isinstance(kind, str):
            occluder = build(kind)
        elif isinstance(kind, Occluder | Mixture):
            occluder = kind
        else:
            raise TypeError(
                f"a kind must be a kind name, an occluder or a Mixture; got {type(kind).__name__}"
            )
        label = str(label) if label is not None else (kind if isinstance(kind, str) else kind.name)
        if any(label == lab for lab, _ in out):
            raise ValueError(f"two kinds share the label {label!r}; give kinds as a mapping")
        out.append((label, occluder))
    return out


def check_degrees(degrees: float | Iterable[float]) -> tuple[float, ...]:
    """Validate requested degrees; return them sorted, without duplicates.

    Raises
    ------
    TypeError
        If a degree is not a number.
    ValueError
        If a degree is outside [0, 1] or none is given.
    """
    if isinstance(degrees, str | bytes):
        raise TypeError(
            f"degrees must be a number in [0, 1] or an iterable of them; got {degrees!r}"
        )
    values = degrees if isinstance(degrees, Iterable) else (degrees,)
    out = sorted({check_fraction(d, "degrees") for d in values})
    if not out:
        raise ValueError("degrees must not be empty")
    return tuple(out)


def check_count(value: int, name: str) -> int:
    """Validate a positive int argument (``repeats``, ``batch_size``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be a positive int; got {value!r}")
    if value < 1:
        raise ValueError(f"{name} must be a positive int; got {value}")
    return int(value)


def check_seed(seed: int) -> int:
    """Validate a seed: a non-negative int."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise TypeError(f"seed must be a non-negative int; got {seed!r}")
    return int(seed)


def check_shard(shard: tuple[int, int] | Sequence[int] | str) -> tuple[int, int]:
    """Return a shard ``(i, n)`` (:func:`occluders.core.params.shard`), or resolve ``"auto"``.

    ``"auto"``: an initialised ``torch.distributed`` gives its rank and world size; else the
    ``RANK`` and ``WORLD_SIZE`` environment variables (set by torchrun) are read.

    Raises
    ------
    TypeError
        If ``shard`` is neither a pair of ints nor ``"auto"``.
    ValueError
        Unless ``0 <= i < n``, or for ``"auto"`` with neither available.
    """
    if isinstance(shard, str):
        if shard != "auto":
            raise TypeError(f"shard must be a pair (i, n) of ints, or 'auto'; got {shard!r}")
        return shard_from_environment()
    return params.shard(shard)


def shard_from_environment() -> tuple[int, int]:
    """Return ``(rank, world size)``: of ``torch.distributed``, or of torchrun's variables.

    An initialised ``torch.distributed`` is asked first; else the ``RANK`` and ``WORLD_SIZE``
    environment variables are read.

    Raises
    ------
    ValueError
        If neither is there, or the variables are not ``0 <= RANK < WORLD_SIZE``.
    """
    dist = sys.modules.get("torch.distributed")  # only if the program imported torch
    if dist is not None and dist.is_available() and dist.is_initialized():
        return check_shard((dist.get_rank(), dist.get_world_size()))
    rank, world = os.environ.get("RANK"), os.environ.get("WORLD_SIZE")
    if rank is None or world is None:
        raise ValueError(
            "shard='auto' needs an initialised torch.distributed, or the RANK and WORLD_SIZE "
            "environment variables (torchrun sets them); give shard=(i, n) otherwise"
        )
    try:
        return check_shard((int(rank), int(world)))
    except ValueError:
        raise ValueError(
            f"shard='auto': RANK={rank!r} and WORLD_SIZE={world!r} are not 0 <= RANK < WORLD_SIZE"
        ) from None


def case_seed(seed: int, sample: int, kind: str, repeat: int = 0) -> int:
    """Return the seed of the occlusions of sample ``sample`` by kind ``kind`` (at any degree).

    A deterministic function of the base ``seed``, the sample index, the kind label (through
    its CRC-32) and the repeat (``repeat`` 0 is the layout of an evaluation without repeats),
    so that the occluded test set does not depend on the order or number of kinds, samples,
    degrees and repeats. Reproduce one case with
    ``occluder(image, bbox, degree=requested, rng=numpy.random.default_rng(case_seed(...)))``.
    """
    key = zlib.crc32(kind.encode("utf-8"))
    entropy = [seed, sample, key] + ([repeat] if repeat else [])
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0])


@dataclass(frozen=True, slots=True, init=False)
class Case:
    """One entry of the occluded test set (a manifest row).

    Attributes
    ----------
    index : int
        Position in the test set.
    sample : int
        Index of the sample.
    kind : str
        Label of the occluder kind.
    requested : float
        Requested degree of occlusion (the ``target`` column of the manifest).
    degree : float
        Achieved degree (0 for the unoccluded cases, requested degree 0).
    seed : int
        Seed of the case's generator, :func:`case_seed`.
    box : tuple of int
        Clipped person box ``(x0, y0, x1, y1)``, exclusive ends.
    repeat : int
        Which of the sample's independent layouts this is (0 without repeats).
    drawn : str
        The kind a :class:`~occluders.Mixture` drew for this case (``Occlusion.kind``);
        ``""`` for a kind that is not a mixture.
    target : float
        Deprecated name of :attr:`requested` (also as a constructor keyword); warns with a
        DeprecationWarning.
    """

    index: int
    sample: int
    kind: str
    requested: float
    degree: float
    seed: int
    box: Box
    repeat: int
    drawn: str

    def __init__(
        self,
        index: int,
        sample: int,
        kind: str,
        requested: float = _NO_VALUE,
        degree: float = _NO_VALUE,
        seed: int = _NO_VALUE,
        box: Box = _NO_VALUE,
        repeat: int = 0,
        drawn: str = "",
        *,
        target: float = _NO_VALUE,
    ) -> None:
        if target is not _NO_VALUE:
            requested = _deprecated_keyword("Case", requested, target)
        values = {"requested": requested, "degree": degree, "seed": seed, "box": box}
        missing = [name for name, v in values.items() if v is _NO_VALUE]
        if missing:
            raise TypeError(f"Case() missing argument(s): {', '.join(missing)}")
        for name, value in (("index", index), ("sample", sample), ("kind", kind), *values.items(),
                            ("repeat", repeat), ("drawn", drawn)):  # fmt: skip
            object.__setattr__(self, name, value)

    @property
    def target(self) -> float:
        """Deprecated name of :attr:`requested`."""
        warnings.warn(
            "Case.target is deprecated; the requested degree is Case.requested",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.requested


def aimed_samples(
    samples: list[Any],
    aim: Aim | None,
    joint_radius: float | None,
    neighbourhood: Callable[[int, Any, Aim, float], Any] | None = None,
) -> list[Any]:
    """Check ``aim`` and ``joint_radius`` for ``samples``; return the samples the cases use.

    With ``joint_radius``, each sample's region becomes its aimed joints' neighbourhood
    (:meth:`~occluders.Aim.region`), computed once per sample: ``neighbourhood(k, sample, aim,
    radius)`` returns sample ``k`` with it (default: an image :class:`Sample`'s; clips give
    their own, frame by frame). Errors name the argument and the sample.
    """
    if aim is not None and not isinstance(aim, Aim):
        raise TypeError(f"aim must be an occluders.Aim or None; got {type(aim).__name__}")
    joint_radius = check_joint_radius(joint_radius, aim)
    if aim is None:
        return samples
    build = _image_neighbourhood if neighbourhood is None else neighbourhood
    out = []
    for k, sample in enumerate(samples):
        what = type(sample).__name__
        if sample.keypoints is None:
            raise ValueError(f"sample {k}: aim needs the sample's keypoints ({what}(keypoints=))")
        if joint_radius is None:
            out.append(sample)
            continue
        if sample.region is not None:
            raise ValueError(
                f"sample {k}: the sample has a region and joint_radius asks for the joints' "
                f"neighbourhood: give one of them"
            )
        out.append(build(k, sample, aim, joint_radius))
    return out


def _image_neighbourhood(k: int, sample: Sample, aim: Aim, radius: float) -> Sample:
    """Return image sample ``k`` whose region is its aimed joints' neighbourhood."""
    assert sample.keypoints is not None  # aimed_samples checked them
    try:
        region = aim.region(sample.image.shape, sample.keypoints, sample_box(sample), radius=radius)
    except ValueError as e:
        raise ValueError(f"sample {k}: no joint of the aim to measure on: {e}") from None
    return Sample(
        sample.image, sample.bbox, sample.keypoints, sample.target, sample.scale, region=region
    )


def occluded_test_set(
    samples: Sequence[Sample | Any],
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    *,
    seed: int = 0,
    bank: Any = None,
    repeats: int = 1,
    aim: Aim | None = None,
    joint_radius: float | None = None,
) -> Iterator[tuple[Case, Occlusion]]:
    """Yield the occluded test set on the fly: one ``(case, occlusion)`` per sample, kind, degree.

    Order: kinds, then degrees (ascending), then samples, then repeats. A requested degree of 0
    yields the unoccluded image once per sample (kind ``"none"`` in the
    :class:`~occluders.Occlusion`, the kind label in the case).

    Parameters
    ----------
    samples : sequence of Sample (or what :func:`as_sample` accepts)
    kinds, bank
        See :func:`resolve_kinds`.
    degrees : float or iterable of float
        Requested degrees in [0, 1]. Default :data:`DEFAULT_DEGREES`.
    seed : int
        Base seed; see :func:`case_seed`.
    repeats : int
        Independent layouts per sample, kind and positive degree, as in
        :func:`~occluders.robustness.evaluate` (the same cases, seed for seed). Default 1.
    aim : occluders.Aim, optional
        Centre the shapes on these joints of each sample's ``keypoints`` (see
        :class:`~occluders.Aim`); the cases keep their seeds, and the kinds' own random
        numbers, so an aimed run is paired with an unaimed one.
    joint_radius : float, optional
        With ``aim``: measure each case's degree on the aimed joints' neighbourhood, discs of
        this radius in box heights (:meth:`~occluders.Aim.region`), instead of the box (or
        the sample's region).
    """
    samples = aimed_samples(as_samples(samples), aim, joint_radius)
    resolved = resolve_kinds(kinds, bank)
    degrees = check_degrees(degrees)
    seed = check_seed(seed)
    repeats = check_count(repeats, "repeats")
    index = 0
    for label, occluder in resolved:
        for requested in degrees:
            for i, sample in enumerate(samples):
                for r in range(repeats if requested > 0 else 1):
                    yield occlude_case(
                        occluder, sample, i, label, requested, seed, index, r, aim=aim
                    )
                    index += 1


def occlude_case(
    occluder: Occluder | Mixture,
    sample: Sample,
    i: int,
    label: str,
    requested: float,
    seed: int,
    index: int,
    repeat: int = 0,
    *,
    aim: Aim | None = None,
) -> tuple[Case, Occlusion]:
    """Occlude one case: sample ``i`` by the kind labelled ``label`` at degree ``requested``.

    With ``aim``, the shapes are centred on those joints of the sample's keypoints.
    """
    s = case_seed(seed, i, label, repeat)
    region = sample.region
    if requested > 0.0:
        rng = np.random.default_rng(s)
        keypoints = None if aim is None else sample.keypoints
        res = occluder(
            sample.image, sample.bbox, degree=requested, rng=rng, region=region, aim=aim,
            keypoints=keypoints,
        )  # fmt: skip
    elif region is None:
        res = empty_occlusion(sample.image, clip_box(sample.bbox, sample.image.shape))
    else:
        box, region = prepare_region(sample.image, sample.bbox, region)
        res = region_occlusion(sample.image, box, region)
    drawn = res.kind if isinstance(occluder, Mixture) and requested > 0 else ""
    return Case(index, i, label, requested, float(res.degree), s, res.box, repeat, drawn), res


__all__ = [
    "DEFAULT_DEGREES",
    "GEOMETRIC_KINDS",
    "MIXTURE_KINDS",
    "Case",
    "KindSpec",
    "Sample",
    "aimed_samples",
    "as_sample",
    "case_seed",
    "check_degrees",
    "occluded_test_set",
    "resolve_kinds",
    "sample_box",
]
