"""A dataset wrapper that occludes each item, and DataLoader seeding.

Reproducibility model
---------------------
:class:`OccludedDataset` draws item ``index`` of epoch ``epoch`` from its own generator,
:func:`item_generator` ``(seed, epoch, index)``. The result of an item therefore depends on the
base seed, the epoch and the index only: not on ``num_workers``, on which worker loads it, on
batch order or on ``persistent_workers``. Call :meth:`OccludedDataset.set_epoch` before each
epoch (it reaches persistent workers too) so that epochs differ.

Transforms that keep their own random state, like albumentations', are a different matter: in
albumentations 2.0.8 every DataLoader worker starts from a copy of the same state, so all
workers repeat the same augmentations. :func:`worker_init_fn` gives each worker's copies a
stream of their own, derived from the DataLoader's seed (``generator=torch.Generator()
.manual_seed(seed)``), and new streams each epoch.
"""

from __future__ import annotations

import numbers
import operator
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

try:
    import torch
    from torch.utils.data import Dataset, get_worker_info
except ImportError as e:  # pragma: no cover - exercised in a subprocess test
    raise ImportError(
        "occluders.torch needs PyTorch; install it with: pip install 'occluders[torch]'"
    ) from e

from ..adapters import (
    AIMED_KEY,
    BOX_DEGREE_KEY,
    CLIP_SEED_HIGH,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    check_aim,
    clip_boxes,
    clip_occluder,
    joint_neighbourhood,
    lower_visibility,
)
from ..core.aim import Aim, targets
from ..core.occluder import Occluding
from ..core.occlusion import (
    Occlusion,
    as_region,
    check_image,
    clip_box,
    empty_occlusion,
)
from ..core.policy import RandomOcclusion
from ..video import ClipDegree, ClipOccluder, ClipOcclusion
from .tensors import WIDENED_DTYPES, check_channels_first, check_no_grad, like_input

_SEED_BITS = 64
_EPOCH_LIMIT = 2**63
"""Epochs are shared with the DataLoader's workers as an int64."""


def item_generator(seed: int, epoch: int, index: int) -> np.random.Generator:
    """Return the generator of item ``index`` in epoch ``epoch`` under base seed ``seed``.

    Distinct ``(seed, epoch, index)`` give independent streams (``numpy.random.SeedSequence``
    with ``spawn_key=(epoch, index)``); the same triple always gives the same stream.

    Raises
    ------
    TypeError
        If an argument is not an integer.
    ValueError
        If an argument is negative.
    """
    for name, value in (("seed", seed), ("epoch", epoch), ("index", index)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise TypeError(f"{name} must be a non-negative int; got {value!r}")
        if value < 0:
            raise ValueError(f"{name} must be a non-negative int; got {value}")
    sequence = np.random.SeedSequence(int(seed), spawn_key=(int(epoch), int(index)))
    return np.random.default_rng(sequence)


def item_seed(seed: int, epoch: int, index: int) -> int:
    """Return a 32-bit seed for item ``index`` of ``epoch``, e.g. for an albumentations pipeline.

    ``pipeline.set_random_seed(item_seed(seed, epoch, index))`` at the start of
    ``__getitem__`` makes an albumentations pipeline's result independent of the DataLoader's
    workers, like :class:`OccludedDataset`'s.
    """
    return int(item_generator(seed, epoch, index).integers(0, 2**32))


@dataclass(frozen=True)
class Occluded:
    """What :class:`OccludedDataset` adds to an item; adapters write it into their item type.

    Attributes
    ----------
    image : Any
        The occluded image, in the input's type (numpy array, PIL image or CHW tensor), or a
        CHW tensor when the dataset converts to tensors. For a clip, the occluded clip: (T, H,
        W[, C]) numpy or a (T, C, H, W) tensor (``tv_tensors.Video`` stays one).
    mask : numpy.ndarray or torch.Tensor
        Bool (H, W), True where occluded; for a clip (T, H, W), one mask per frame.
    degree : float, numpy.ndarray or torch.Tensor
        The achieved degree of occlusion (0 when the item was not occluded): of the item's
        region where it has one, else of its box. For a clip, float64 (T,), frame ``t``'s in
        its own box (or region).
    keypoints_occluded : numpy.ndarray, torch.Tensor or None
        Bool per keypoint ((T, K) for a clip), or None when the item has no keypoints.
    box_degree : float, numpy.ndarray, torch.Tensor or None
        The degree of the box, where the adapter read a region or the dataset measures on the
        aimed joints' neighbourhood (then ``degree`` is the region's); None otherwise. (T,)
        for a clip.
    aimed : numpy.ndarray, torch.Tensor or None
        With the dataset's ``aim``: bool per keypoint (the keypoints' shape without the last
        axis), True at each joint a shape was centred on; None without an aim.
    keypoints : numpy.ndarray, torch.Tensor or None
        For a clip whose keypoints (T, K, 3+) have a visibility column and some are covered:
        a copy of them, in their type and dtype, each covered visibility ``v`` lowered to
        ``min(v, 1)`` (COCO's rule: 0 stays 0). The adapters write it where they read the
        keypoints. None otherwise (the keypoints stay as they are).
    """

    image: Any
    mask: Any
    degree: Any
    keypoints_occluded: Any
    box_degree: Any = None
    aimed: Any = None
    keypoints: Any = None


class ItemAdapter(Protocol):
    """Reads an image, a person box and keypoints from an item, and writes the results back.

    An adapter may also have a method ``read_region(item)`` returning the person's region (a
    bool (H, W) array or tensor, see "The degree of a region" in the concepts) or None:
    :class:`OccludedDataset` then measures the degree on it (:class:`DictItems` has one).
    """

    def read(self, item: Any) -> tuple[Any, Any, Any]:
        """Return ``(image, bbox, keypoints)``; bbox and keypoints may be None."""

    def write(self, item: Any, result: Occluded) -> Any:
        """Return a new item holding ``result``; ``item`` itself is not modified."""


def _xyxy(bbox: Any, bbox_format: str) -> Any:
    """Return ``bbox`` as x0, y0, x1, y1 (checked later, by the occluders' ``clip_box``)."""
    if bbox is None:
        return None
    if hasattr(bbox, "tolist"):  # numpy array or tensor
        bbox = bbox.tolist()
    if bbox_format == "xywh":
        if _is_rows(bbox):  # a clip's boxes, one row per frame
            return [_xywh_row(row) for row in bbox]
        return _xywh_row(bbox)
    return bbox


def _is_rows(bbox: Any) -> bool:
    """Tell whether ``bbox`` is a sequence of boxes (rows) rather than one box."""
    return (
        isinstance(bbox, Sequence)
        and not isinstance(bbox, str | bytes)
        and len(bbox) > 0
        and all(isinstance(r, Sequence) and not isinstance(r, str | bytes) for r in bbox)
    )


def _xywh_row(bbox: Any) -> tuple[Any, ...]:
    if (
        isinstance(bbox, str | bytes)
        or not isinstance(bbox, Sequence)
        or len(bbox) != 4
        or not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in bbox)
    ):
        raise TypeError(
            f"bbox must be 4 numbers (x, y, w, h) with bbox_format='xywh'; got {bbox!r}"
        )
    x, y, w, h = bbox
    return (x, y, x + w, y + h)


def _check_bbox_format(bbox_format: str) -> None:
    if bbox_format not in ("xyxy", "xywh"):
        raise ValueError(f"bbox_format must be 'xyxy' or 'xywh'; got {bbox_format!r}")


_RENAMED_FIELDS = {"image": "image_key", "bbox": "bbox_key", "keypoints": "keypoints_key"}
"""DictItems' 0.1.0 argument names -> their names now (they name keys)."""


@dataclass(frozen=True, init=False)
class DictItems:
    """Adapter for items that are dicts (or mappings).

    Every argument names a key of the item (``*_key``), as the adapters' keyword names do
    (``bbox`` is a box, ``bbox_key`` the key it is under).

    Parameters
    ----------
    image_key : str
        Key of the image. Default ``"image"``.
    bbox_key : str or None
        Key of the person box in pixels; a missing key or None value means the whole image.
        Default ``"bbox"``.
    keypoints_key : str or None
        Key of the keypoints, (K, 2+) or (..., K, 2+) such as (persons, joints, 3), ``x, y`` in
        pixels first, if any. Default ``"keypoints"``.
    bbox_format : str
        ``"xyxy"`` (x0, y0, x1, y1; x1, y1 exclusive) or ``"xywh"`` (COCO). Default ``"xyxy"``.
    region_key : str or None
        Key of the person's *region*, a bool (or 0/1 integer) (H, W) numpy array or tensor of
        the person's pixels: the degree returned under ``degree_key`` is then the region's
        (``mask[region].mean()``), and the box's is returned under ``box_degree_key``. The
        region must lie inside the box (else a ``ValueError`` naming ``region``); without a
        box its bounding box places the shapes. An empty region (a person cropped away) leaves
        the item unoccluded (degree 0), as the transforms skip such a person. A missing key or
        None value: the degree is the box's (``box_degree_key`` holds it too). Default None: no
        region.
    mask_key : str
        Key of the occlusion mask written into the returned dict. Default ``"occlusion_mask"``
        (:data:`occluders.adapters.OCCLUSION_MASK_KEY`).
    degree_key : str
        Key of the achieved degree written into the returned dict. Default
        ``"occlusion_degree"`` (:data:`occluders.adapters.DEGREE_KEY`).
    flags_key : str
        Key of the keypoint flags written into the returned dict, only when the item has
        keypoints. Default ``"keypoints_occluded"`` (:data:`occluders.adapters.FLAGS_KEY`).
    box_degree_key : str
        Key of the box's degree, written only with ``region_key`` or the dataset's
        ``joint_radius``. Default ``"occlusion_box_degree"``
        (:data:`occluders.adapters.BOX_DEGREE_KEY`).
    aimed_key : str
        Key of the aimed joints (:attr:`Occluded.aimed`), written only with the dataset's
        ``aim``. Default ``"keypoints_aimed"`` (:data:`occluders.adapters.AIMED_KEY`).
    **renamed : str or None
        ``image=``, ``bbox=`` and ``keypoints=``, the deprecated spellings of ``image_key``,
        ``bbox_key`` and ``keypoints_key``: they warn
        with a ``DeprecationWarning`` and go in 0.3.0 (so do the attributes of those names).
    """

    image_key: str = "image"
    bbox_key: str | None = "bbox"
    keypoints_key: str | None = "keypoints"
    bbox_format: str = "xyxy"
    mask_key: str = OCCLUSION_MASK_KEY
    degree_key: str = DEGREE_KEY
    flags_key: str = FLAGS_KEY
    region_key: str | None = None
    box_degree_key: str = BOX_DEGREE_KEY
    aimed_key: str = AIMED_KEY

    def __init__(
        self,
        image_key: str = "image",
        bbox_key: str | None = "bbox",
        keypoints_key: str | None = "keypoints",
        bbox_format: str = "xyxy",
        mask_key: str = OCCLUSION_MASK_KEY,
        degree_key: str = DEGREE_KEY,
        flags_key: str = FLAGS_KEY,
        *,
        region_key: str | None = None,
        box_degree_key: str = BOX_DEGREE_KEY,
        aimed_key: str = AIMED_KEY,
        **renamed: str | None,
    ) -> None:
        values = {"image_key": image_key, "bbox_key": bbox_key, "keypoints_key": keypoints_key}
        for old, value in renamed.items():
            new = _RENAMED_FIELDS.get(old)
            if new is None:
                raise TypeError(f"DictItems() got an unexpected keyword argument {old!r}")
            warnings.warn(
                f"DictItems({old}=...) is deprecated: it names a key, so it is spelled "
                f"DictItems({new}=...) now ({old}= goes in 0.3.0)",
                DeprecationWarning,
                stacklevel=2,
            )
            values[new] = value
        values.update(bbox_format=bbox_format, mask_key=mask_key, degree_key=degree_key)
        values["flags_key"] = flags_key
        values.update(region_key=region_key, box_degree_key=box_degree_key, aimed_key=aimed_key)
        if region_key is not None and not isinstance(region_key, str):
            raise TypeError(f"region_key must be a str (an item key) or None; got {region_key!r}")
        written = (values["image_key"], mask_key, degree_key, flags_key, box_degree_key, aimed_key)
        if region_key is not None and region_key in written:
            raise ValueError(
                f"region_key={region_key!r} names a key the dataset writes; name the key of the "
                "person's mask"
            )
        for name, value in values.items():
            object.__setattr__(self, name, value)  # frozen: set once, here
        _check_bbox_format(self.bbox_format)

    def __getattr__(self, name: str) -> Any:
        # Only reached for names that are not attributes: the deprecated field names.
        new = _RENAMED_FIELDS.get(name)
        if new is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        warnings.warn(
            f"DictItems.{name} is deprecated: it is spelled DictItems.{new} now ({name} goes "
            f"in 0.3.0)",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(self, new)

    def read(self, item: Mapping[str, Any]) -> tuple[Any, Any, Any]:
        """Return ``(image, bbox, keypoints)`` from the dict."""
        if self.image_key not in item:
            raise KeyError(
                f"dataset item has no image under {self.image_key!r}; keys: {list(item)}"
            )
        bbox = item.get(self.bbox_key) if self.bbox_key is not None else None
        keypoints = item.get(self.keypoints_key) if self.keypoints_key is not None else None
        return item[self.image_key], _xyxy(bbox, self.bbox_format), keypoints

    def read_region(self, item: Mapping[str, Any]) -> Any:
        """Return the item's region under ``region_key``, or None (no key, or a None value)."""
        return None if self.region_key is None else item.get(self.region_key)

    def write(self, item: Mapping[str, Any], result: Occluded) -> dict[str, Any]:
        """Return a new dict: the item with the occluded image, mask, degree (and flags)."""
        out = dict(item)
        out[self.image_key] = result.image
        if result.keypoints is not None and self.keypoints_key is not None:
            out[self.keypoints_key] = result.keypoints
        out[self.mask_key] = result.mask
        out[self.degree_key] = result.degree
        if self.region_key is not None or result.box_degree is not None:
            box_degree = result.degree if result.box_degree is None else result.box_degree
            out[self.box_degree_key] = box_degree
        if result.keypoints_occluded is not None:
            out[self.flags_key] = result.keypoints_occluded
        if result.aimed is not None:
            out[self.aimed_key] = result.aimed
        return out


@dataclass(frozen=True)
class TupleItems:
    """Adapter for items that are tuples or lists, e.g. ``(image, bbox)`` or ``(image, target)``.

    The returned item is the input with the image replaced, followed by the mask, the degree,
    when ``keypoints`` is set the keypoint flags, when ``region`` is set (or the dataset has a
    ``joint_radius``) the box's degree, and with the dataset's ``aim`` the aimed joints:
    ``(image, bbox, ..., mask, degree[, flags][, box_degree][, aimed])``.

    Parameters
    ----------
    image : int
        Position of the image. Default 0.
    bbox : int or None
        Position of the person box in pixels; a None value, or an item too short to have that
        position (``(image,)``), means the whole image. Default 1.
    keypoints : int or None
        Position of the keypoints, (K, 2+) or (..., K, 2+), if any. Default None.
    bbox_format : str
        ``"xyxy"`` or ``"xywh"``. Default ``"xyxy"``.
    region : int or None
        Position of the person's region (a bool or 0/1 (H, W) array or tensor), if any: the
        degree is then the region's (see :class:`DictItems`' ``region_key``). Default None.
    """

    image: int = 0
    bbox: int | None = 1
    keypoints: int | None = None
    bbox_format: str = "xyxy"
    region: int | None = None

    def __post_init__(self) -> None:
        _check_bbox_format(self.bbox_format)

    def read(self, item: Sequence[Any]) -> tuple[Any, Any, Any]:
        """Return ``(image, bbox, keypoints)`` from the tuple.

        Raises
        ------
        ValueError
            If the item has no value at the image's or the keypoints' position.
        """
        image = item[self._position(item, "image")]
        bbox = None  # a missing box is the whole image
        if self.bbox is not None and -len(item) <= self.bbox < len(item):
            bbox = item[self.bbox]
        keypoints = None if self.keypoints is None else item[self._position(item, "keypoints")]
        return image, _xyxy(bbox, self.bbox_format), keypoints

    def read_region(self, item: Sequence[Any]) -> Any:
        """Return the item's region at position ``region``, or None without one."""
        return None if self.region is None else item[self._position(item, "region")]

    def _position(self, item: Sequence[Any], field: str) -> int:
        position = getattr(self, field)
        if not -len(item) <= position < len(item):
            raise ValueError(
                f"TupleItems({field}={position}) reads position {position}, but the dataset "
                f"item has {len(item)} values"
            )
        return int(position)

    def write(self, item: Sequence[Any], result: Occluded) -> tuple[Any, ...]:
        """Return the item with the occluded image, then what :class:`TupleItems` appends."""
        out = list(item)
        out[self.image] = result.image
        if result.keypoints is not None and self.keypoints is not None:
            out[self.keypoints] = result.keypoints
        out += [result.mask, result.degree]
        if self.keypoints is not None:
            out.append(result.keypoints_occluded)
        if self.region is not None or result.box_degree is not None:
            out.append(result.degree if result.box_degree is None else result.box_degree)
        if result.aimed is not None:
            out.append(result.aimed)
        return tuple(out)


def default_adapter(item: Any) -> ItemAdapter:
    """Return :class:`DictItems` for mappings and :class:`TupleItems` for tuples and lists.

    Raises
    ------
    TypeError
        For any other item type.
    """
    if isinstance(item, Mapping):
        return DictItems()
    if isinstance(item, tuple | list):
        return TupleItems()
    raise TypeError(
        f"cannot read an image and a box from a {type(item).__name__} item; pass "
        "adapter=DictItems(...), TupleItems(...) or your own object with read() and write()"
    )


_PIL_MODES = ("L", "LA", "RGB", "RGBA", "I;16")
"""PIL modes occluded as they are (8-bit, or 16-bit grey)."""


def _to_numpy(image: Any) -> tuple[np.ndarray, str]:
    """Return the image as an (H, W[, C]) array and the name of its original type."""
    if isinstance(image, np.ndarray):
        return image, "numpy"
    if isinstance(image, torch.Tensor):
        if image.ndim not in (2, 3):
            raise ValueError(f"tensor images must be (C, H, W) or (H, W); got {tuple(image.shape)}")
        check_channels_first(image, "image")
        check_no_grad(image)
        array = image.detach().cpu()
        if array.dtype in WIDENED_DTYPES:
            array = array.float()
        array = array.permute(1, 2, 0) if array.ndim == 3 else array
        return np.ascontiguousarray(array.numpy()), "tensor"
    pil = sys.modules.get("PIL.Image")
    if pil is not None and isinstance(image, pil.Image):
        # Modes whose pixels are not a dtype the occluders take (palette indices, 1-bit,
        # 32-bit integer or float) are occluded, and returned, as RGB.
        if image.mode not in _PIL_MODES:
            image = image.convert("RGB")
        return np.asarray(image), "pil"
    raise TypeError(
        f"dataset images must be numpy arrays, PIL images or (C, H, W) tensors; "
        f"got {type(image).__name__}"
    )


def _chw_tensor(image: np.ndarray) -> torch.Tensor:
    tensor = torch.from_numpy(np.ascontiguousarray(image))
    return tensor.permute(2, 0, 1).contiguous() if tensor.ndim == 3 else tensor[None]


def _keypoint_array(keypoints: Any) -> np.ndarray:
    """Return the item's keypoints as a float64 array, or say why they are not one."""
    if isinstance(keypoints, torch.Tensor):
        if keypoints.is_complex():
            raise TypeError(f"keypoints must be real numbers; got dtype {keypoints.dtype}")
        return keypoints.detach().cpu().to(torch.float64).numpy()
    try:
        array = np.asarray(keypoints)
    except ValueError as e:  # a ragged nest of lists
        raise ValueError(
            "keypoints must be a rectangular array of numbers, (K, 2+) or (..., K, 2+); got a "
            f"ragged {type(keypoints).__name__}: {e}"
        ) from e
    if array.dtype.kind not in "iuf":
        raise TypeError(
            f"keypoints must be numbers; got {type(keypoints).__name__} of dtype {array.dtype}"
        )
    return array.astype(np.float64, copy=False)


def _person_points(keypoints: Any) -> np.ndarray:
    """Return the one person's (K, D) keypoints an aim reads from an item."""
    if keypoints is None:
        raise TypeError(
            "OccludedDataset(aim=...) centres the shapes on the item's keypoints, and the "
            "adapter read none: give the items keypoints (DictItems(keypoints_key=...), "
            "TupleItems(keypoints=...)), (K, 2) or (K, 3) x, y[, visibility] in pixels"
        )
    array = _keypoint_array(keypoints)
    if array.ndim == 3 and len(array) == 1:
        array = array[0]
    if array.ndim != 2 or array.shape[-1] < 2:
        raise ValueError(
            f"keypoints must be one person's for aim, (K, 2) or (K, 3) x, y[, visibility] (or "
            f"(1, K, D)); got shape {tuple(array.shape)}"
        )
    return array


def _aimed_flags(aimed: tuple[int, ...] | None, keypoints: Any) -> np.ndarray:
    """Return bool flags of the keypoints' shape without its last axis, True at aimed joints."""
    shape = tuple(keypoints.shape[:-1]) if hasattr(keypoints, "shape") else None
    if shape is None:
        shape = np.shape(np.asarray(keypoints))[:-1]
    flags = np.zeros(shape, np.bool_)
    flat = flags.reshape(-1)
    for j in aimed or ():
        flat[j] = True
    return flags


def _region_array(region: Any) -> np.ndarray | None:
    """Return an item's region as a numpy array (checked by the occluder), or None."""
    if region is None or isinstance(region, np.ndarray):
        return region
    if isinstance(region, torch.Tensor):
        if region.is_complex() or region.is_floating_point():
            raise TypeError(
                f"region must be of dtype bool or an integer dtype holding 0 and 1; got "
                f"{region.dtype}"
            )
        return region.detach().cpu().numpy()
    raise TypeError(
        f"region must be a bool (H, W) numpy array or tensor (or 0/1 integers); got "
        f"{type(region).__name__}"
    )


def _from_numpy(image: np.ndarray, kind: str, like: Any) -> Any:
    if kind == "tensor":
        tensor = torch.from_numpy(np.ascontiguousarray(image))
        if like.ndim == 3:
            tensor = tensor.permute(2, 0, 1)
        return like_input(tensor, like)
    if kind == "pil":
        from PIL import Image

        return Image.fromarray(image)
    return image


class OccludedDataset(Dataset):
    """Wrap a map-style dataset so that each item's image (or clip) is occluded in its person box.

    Parameters
    ----------
    dataset : map-style dataset
        Anything with ``__getitem__(int)`` and ``__len__``, whose items hold an image (numpy
        (H, W[, C]), PIL image, or (C, H, W) / (H, W) tensor, any dtype the occluders accept)
        and optionally a person box and keypoints in pixels. A tensor image comes back on its
        device, in its dtype and memory layout; one that looks (H, W, C) is refused, as are
        tensors that require grad.
    occlusion : RandomOcclusion, ClipOccluder, Occluding, str or list of str
        What to apply. An occluder (any :class:`~occluders.Occluding`: an ``Occluder``, a
        ``Mixture``, a kind of one's own) or kind names are wrapped in
        ``RandomOcclusion(occlusion)`` (degree uniform in [0, 0.7], p = 0.5, the paper's policy).
        A :class:`~occluders.ClipOccluder` occludes clip items (see ``clip``).
    seed : int, optional
        Base seed; see :func:`item_generator`. Default: drawn once, at construction, from
        torch's default generator, so ``torch.manual_seed(s)`` before building the dataset
        reproduces a run (as it does DataLoader's shuffling and worker seeds); items never
        repeat across workers either way.
    adapter : ItemAdapter, optional
        Reads and writes items; default :func:`default_adapter` (dicts and tuples).
    to_tensor : bool
        Return the image as a contiguous (C, H, W) tensor of the image's dtype (convert with
        ``torchvision.transforms.v2.ToDtype(torch.float32, scale=True)`` if needed), and the
        mask and keypoint flags as bool tensors. Default False: the image keeps its input type,
        mask and flags are numpy arrays (the default collate turns them into tensors).
    aim : occluders.Aim, optional
        Centre the shapes on chosen joints of the item's keypoints (see
        :class:`~occluders.Aim`), the degree met as on the box. The keypoints the adapter
        reads are the person's, (K, 2) or (K, 3) ``x, y[, visibility]`` in pixels (or one
        block, (1, K, D)); a visibility of 0 is never aimed at, and where no chosen joint is
        labelled inside the box the shapes are placed over the box, as the occluders do. An
        item without keypoints raises a ``TypeError``, keypoints of several people or with
        fewer joints than the aim needs a ``ValueError``. The aimed joints are returned
        (:attr:`Occluded.aimed`: ``DictItems``' ``aimed_key``, the last value of a
        ``TupleItems`` item). Default None.
    joint_radius : float, optional
        With ``aim``: measure the degree on the aimed joints' neighbourhood, discs of this
        radius in units of the box's height (:meth:`Aim.region <occluders.Aim.region>`),
        instead of on the box; the box's degree is returned too (as for a region). An item
        none of whose chosen joints is labelled inside the box has no neighbourhood and is
        not occluded; one whose adapter reads a region is refused (a ``ValueError``: give one
        of them). Default None.
    clip : bool, optional
        Occlude items whose image is a *clip*, as one coherent clip with
        :class:`occluders.ClipOccluder` (see "Clip datasets" in the PyTorch page): numpy (T,
        H, W, C) or (T, H, W) frames, or a (T, C, H, W) tensor (a ``tv_tensors.Video`` stays
        one), with one person box per frame (T, 4) or one box for every frame (none: the
        whole frame), and keypoints (T, K, 2) or (T, K, 3) if any. Frame ``t`` meets its
        degree in its own box (or region, (T, H, W)), and the item gets the masks (T, H, W),
        the degrees float64 (T,), the keypoint flags (T, K) and, for keypoints with a
        visibility column, the keypoints with each covered visibility lowered to ``min(v, 1)``
        (:attr:`Occluded.keypoints`). With a :class:`~occluders.RandomOcclusion`, ``p`` is
        drawn per clip and its degree (a number, or a range drawn once per clip) is every
        frame's. Default None: clips when ``occlusion`` is a ``ClipOccluder``, else images.
        ``aim`` and ``joint_radius`` are for images.
    motion : str, optional
        With ``clip``: how the shapes move, ``"static"``, ``"drift"`` (default), ``"enter"``,
        ``"pass"`` or ``"follow"`` (see :mod:`occluders.video`).
    speed : float or (float, float), optional
        With ``clip``: speed bounds in pixels per frame, drawn per clip. Default (1, 4).

    Notes
    -----
    A clip item draws from its stream :func:`item_generator` ``(seed, epoch, index)``, first
    ``rng.random() < p`` (``p`` of the ``RandomOcclusion``; 1 for a ``ClipOccluder``, whose
    own ``p`` applies), then the clip's seed ``rng.integers(0, 2**63 - 1)``; the clip is
    ``ClipOccluder(...)(frames, boxes, degree=degree, rng=that_seed)``. A ``ClipOccluder``
    given as the occlusion brings its motion, speed, degree (required: ramps and one degree
    per frame are given so) and options.

    Examples
    --------
    >>> import numpy as np, occluders as occ
    >>> from occluders.torch import OccludedDataset
    >>> items = [{"image": np.full((64, 48, 3), 200, np.uint8), "bbox": (8, 8, 40, 60)}]
    >>> ds = OccludedDataset(items, occ.RandomOcclusion("circles", degree=0.3, p=1.0), seed=0)
    >>> round(ds[0]["occlusion_degree"], 2)
    0.3
    """

    def __init__(
        self,
        dataset: Any,
        occlusion: RandomOcclusion | ClipOccluder | Occluding | str | Sequence[str],
        *,
        seed: int | None = None,
        adapter: ItemAdapter | None = None,
        to_tensor: bool = False,
        aim: Aim | None = None,
        joint_radius: float | None = None,
        clip: bool | None = None,
        motion: str | None = None,
        speed: float | Sequence[float] | None = None,
    ) -> None:
        if not (hasattr(dataset, "__getitem__") and hasattr(dataset, "__len__")):
            raise TypeError(
                f"dataset must be map-style (__getitem__ and __len__); got {type(dataset).__name__}"
            )
        self._clipper: ClipOccluder | None = None
        self._clip_degree: ClipDegree | None = None
        self._clip_p = 1.0
        if _clip_mode(occlusion, clip, motion, speed, aim, joint_radius):
            self._clipper, self._clip_degree, self._clip_p = _clip_setup(occlusion, motion, speed)
        kept: RandomOcclusion | ClipOccluder
        if isinstance(occlusion, RandomOcclusion | ClipOccluder):
            kept = occlusion
        else:
            kept = RandomOcclusion(occlusion)
        if seed is None:
            seed = int(torch.randint(0, 2**63 - 1, (), dtype=torch.int64).item())
        item_generator(seed, 0, 0)  # validates the seed
        self.dataset = dataset
        self.occlusion = kept
        self.seed = int(seed)
        self.adapter = adapter
        self.to_tensor = bool(to_tensor)
        self.aim, self.joint_radius = check_aim(aim, joint_radius, kept.occluder)
        self.clip = self._clipper is not None
        self.motion = None if self._clipper is None else self._clipper.motion
        self.speed = None if self._clipper is None else self._clipper.speed
        # Shared memory: set_epoch() in the main process reaches persistent workers too.
        self._epoch = torch.zeros((), dtype=torch.int64).share_memory_()

    @property
    def epoch(self) -> int:
        """The current epoch (set with :meth:`set_epoch`), part of every item's seed."""
        return int(self._epoch.item())

    def set_epoch(self, epoch: int) -> None:
        """Set the epoch, so that each epoch draws new occlusions; call it before iterating.

        Raises
        ------
        TypeError, ValueError
            If ``epoch`` is not a non-negative int below 2**63.
        """
        item_generator(self.seed, epoch, 0)  # validates
        if epoch >= _EPOCH_LIMIT:
            raise ValueError(
                f"epoch must be a non-negative int below 2**63; got {epoch} (the epoch is "
                f"shared with the DataLoader's workers as an int64)"
            )
        self._epoch.fill_(int(epoch))

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> Any:
        """Return item ``index`` of the wrapped dataset, occluded."""
        index = operator.index(index)
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"index {index} out of range for a dataset of {n} items")
        index %= n
        item = self.dataset[index]
        adapter = self.adapter if self.adapter is not None else default_adapter(item)
        if self._clipper is not None:
            return self._clip_item(item, adapter, index)
        image, bbox, keypoints = adapter.read(item)
        array, kind = _to_numpy(image)
        read_region = getattr(adapter, "read_region", None)
        region = None if read_region is None else _region_array(read_region(item))
        rng = item_generator(self.seed, self.epoch, index)
        points = None if self.aim is None else _person_points(keypoints)
        res = self._occlude(array, bbox, rng, region, points)
        flags: np.ndarray | None = None
        if keypoints is not None:
            flags = res.occluded(_keypoint_array(keypoints))
        aimed = None if points is None else _aimed_flags(res.aimed, keypoints)
        if self.to_tensor:
            out_image: Any = _chw_tensor(res.image)
            if isinstance(image, torch.Tensor):
                out_image = out_image.to(image.dtype)
            mask: Any = torch.from_numpy(res.mask.copy())
            out_flags: Any = None if flags is None else torch.from_numpy(flags)
            out_aimed: Any = None if aimed is None else torch.from_numpy(aimed)
        else:
            out_image, mask = _from_numpy(res.image, kind, image), res.mask
            out_flags, out_aimed = flags, aimed
        measured = region is not None or self.joint_radius is not None
        box_degree = float(res.box_degree) if measured else None
        result = Occluded(out_image, mask, float(res.degree), out_flags, box_degree, out_aimed)
        return adapter.write(item, result)

    def _occlude(
        self,
        array: np.ndarray,
        bbox: Any,
        rng: np.random.Generator,
        region: np.ndarray | None,
        points: np.ndarray | None,
    ) -> Occlusion:
        """Occlude one item: on its box, its region, or its aimed joints' neighbourhood.

        An item with nothing to measure (an empty region, or no chosen joint labelled in the
        box with ``joint_radius``) is left unoccluded, as the transforms leave such a person;
        it draws nothing from ``rng``.
        """
        kwargs: dict[str, Any] = {}
        if region is not None:
            kwargs["region"] = region
        if self.aim is not None:
            kwargs.update(aim=self.aim, keypoints=points)
        if self.aim is not None and self.joint_radius is not None and region is not None:
            raise ValueError(
                "the item has a region and joint_radius measures the degree on the aimed "
                "joints' neighbourhood: give one of them (the adapter's region, or "
                "OccludedDataset(joint_radius=))"
            )
        if region is not None:
            image = check_image(array)
            if not as_region(region, image.shape).any():
                # A person cropped away: its box and keypoints are still checked, then skipped.
                box = clip_box(bbox, image.shape)
                if self.aim is not None:
                    targets(self.aim, points, box)
                return empty_occlusion(image, box)
        if self.aim is not None and self.joint_radius is not None:
            image = check_image(array)
            box = clip_box(bbox, image.shape)
            neighbourhood = joint_neighbourhood(
                self.aim, image.shape, points, box, self.joint_radius
            )
            if neighbourhood is None:  # no chosen joint labelled in the box: nothing to cover
                return empty_occlusion(image, box)
            kwargs["region"] = neighbourhood
        assert isinstance(self.occlusion, RandomOcclusion)  # a ClipOccluder means clip items
        return self.occlusion(array, bbox, rng=rng, **kwargs)

    def _clip_item(self, item: Any, adapter: ItemAdapter, index: int) -> Any:
        """Occlude an item whose image is a clip, as one clip, from the item's stream."""
        assert self._clipper is not None
        image, bbox, keypoints = adapter.read(item)
        frames, kind = _clip_to_numpy(image)
        t, size = len(frames), (int(frames.shape[1]), int(frames.shape[2]))
        boxes = clip_boxes(_box_rows(bbox), t, size, "bbox")
        points = None if keypoints is None else _clip_keypoints(keypoints, t)
        read_region = getattr(adapter, "read_region", None)
        region = None if read_region is None else _region_array(read_region(item))
        rng = item_generator(self.seed, self.epoch, index)
        result: ClipOcclusion | None = None
        if rng.random() < self._clip_p:
            clip_seed = int(rng.integers(0, CLIP_SEED_HIGH))
            try:
                result = self._clipper(
                    frames, boxes, degree=self._clip_degree, rng=clip_seed, region=region
                )
            except ValueError as e:
                if str(e).startswith("boxes"):  # the clip occluder's name for them
                    raise ValueError(f"bbox (one box per frame): {e}") from None
                raise
        if result is None:
            images, masks = frames.copy(), np.zeros((t, *size), np.bool_)
            degrees, box_degrees = np.zeros(t), np.zeros(t)
        else:
            images, masks = result.images, result.masks
            degrees, box_degrees = result.degrees, result.box_degrees
        flags = None if points is None else np.zeros(points.shape[:2], np.bool_)
        if result is not None and points is not None:
            flags = result.occluded(points)
        lowered = None
        if flags is not None and flags.any() and points is not None and points.shape[2] >= 3:
            lowered = _lowered_keypoints(keypoints, flags)
        out_image = _clip_from_numpy(images, kind, image, self.to_tensor)
        if self.to_tensor:
            mask: Any = torch.from_numpy(masks.copy())
            degree: Any = torch.from_numpy(np.array(degrees, np.float64))
            box_degree: Any = torch.from_numpy(np.array(box_degrees, np.float64))
            out_flags: Any = None if flags is None else torch.from_numpy(flags)
        else:
            mask, out_flags = masks, flags
            degree, box_degree = np.array(degrees, np.float64), np.array(box_degrees, np.float64)
        measured = box_degree if region is not None else None
        return adapter.write(
            item, Occluded(out_image, mask, degree, out_flags, measured, None, lowered)
        )

    def __repr__(self) -> str:
        clip = f", clip=True, motion={self.motion!r}, speed={self.speed}" if self.clip else ""
        return (
            f"OccludedDataset({type(self.dataset).__name__} of {len(self)}, {self.occlusion!r}, "
            f"seed={self.seed}, epoch={self.epoch}, to_tensor={self.to_tensor}{clip})"
        )


def _clip_mode(
    occlusion: object,
    clip: object,
    motion: object,
    speed: object,
    aim: object,
    joint_radius: object,
) -> bool:
    """Return whether the dataset occludes clips, refusing options that do not fit together."""
    if clip is not None and not isinstance(clip, bool):
        raise TypeError(f"clip must be True, False or None; got {clip!r}")
    given = isinstance(occlusion, ClipOccluder)
    if given and clip is False:
        raise ValueError(
            "clip=False, but the occlusion is a ClipOccluder, which occludes clips: leave clip "
            "out (or pass clip=True), or give an image occlusion such as a RandomOcclusion"
        )
    on = given or bool(clip)
    if not on and (motion is not None or speed is not None):
        raise ValueError(
            "motion and speed move the shapes through a clip: pass clip=True (or a "
            "ClipOccluder as the occlusion)"
        )
    if given and (motion is not None or speed is not None):
        raise ValueError(
            "motion and speed are the ClipOccluder's own, ClipOccluder(occluder, motion, "
            "speed): leave out the dataset's motion= and speed="
        )
    if on and (aim is not None or joint_radius is not None):
        raise ValueError(
            "aim and joint_radius are for images: a clip is occluded over each frame's box "
            "(or region); leave out aim= and joint_radius= with clips"
        )
    return on


def _clip_setup(
    occlusion: Any, motion: str | None, speed: float | Sequence[float] | None
) -> tuple[ClipOccluder, ClipDegree, float]:
    """Return the clip occluder, the clips' degree and the probability of occluding a clip."""
    if isinstance(occlusion, ClipOccluder):
        if occlusion.degree is None:
            raise TypeError(
                "occlusion: a ClipOccluder given as the occlusion needs its degree, "
                "ClipOccluder(..., degree=...)"
            )
        return occlusion, occlusion.degree, 1.0  # its own p applies, in its call
    policy = occlusion if isinstance(occlusion, RandomOcclusion) else RandomOcclusion(occlusion)
    if callable(policy.degree):
        raise TypeError(
            "occlusion: a clip takes a number or a range (lo, hi) drawn once per clip as the "
            "RandomOcclusion's degree, not a function; for ramps or one degree per frame give "
            "a ClipOccluder(..., degree=...)"
        )
    try:
        clipper = clip_occluder(
            policy.occluder,
            "drift" if motion is None else motion,
            (1.0, 4.0) if speed is None else speed,
        )
    except TypeError as e:
        if str(e).startswith("kind:"):
            raise TypeError(f"occlusion: {str(e).removeprefix('kind: ')}") from None
        raise
    return clipper, tuple(policy.degree), policy.p  # type: ignore[arg-type]


def _clip_to_numpy(image: Any) -> tuple[np.ndarray, str]:
    """Return a clip as (T, H, W[, C]) numpy frames and the name of its original type."""
    if isinstance(image, np.ndarray):
        if image.ndim not in (3, 4):
            raise ValueError(
                f"image must be a clip, numpy (T, H, W, C) or (T, H, W); got shape {image.shape}"
            )
        if image.ndim == 3 and image.shape[-1] in (1, 3, 4) and image.shape[0] > 4:
            raise ValueError(
                f"image of shape {image.shape} looks like one (H, W, C) image, not a clip: clips "
                f"are numpy (T, H, W, C) or (T, H, W) (pass a grey clip this narrow as "
                f"clip[..., None])"
            )
        return image, "numpy"
    if isinstance(image, torch.Tensor):
        if image.ndim != 4:
            raise ValueError(
                f"image must be a clip, a (T, C, H, W) tensor; got shape {tuple(image.shape)}"
            )
        check_channels_first(image, "image")
        check_no_grad(image)
        array = image.detach().cpu()
        if array.dtype in WIDENED_DTYPES:
            array = array.float()
        array = array.permute(0, 2, 3, 1)
        array = array[..., 0] if array.shape[-1] == 1 else array
        return np.ascontiguousarray(array.numpy()), "tensor"
    raise TypeError(
        f"image must be a clip: a numpy array (T, H, W[, C]) or a (T, C, H, W) tensor "
        f"(tv_tensors.Video); got {type(image).__name__}"
    )


def _clip_from_numpy(images: np.ndarray, kind: str, like: Any, to_tensor: bool) -> Any:
    """Return occluded frames (T, H, W[, C]) in the input's type, or as a (T, C, H, W) tensor."""
    if kind == "numpy" and not to_tensor:
        return images
    tensor = torch.from_numpy(np.ascontiguousarray(images))
    tensor = tensor.permute(0, 3, 1, 2) if tensor.ndim == 4 else tensor[:, None]
    if to_tensor:
        tensor = tensor.contiguous()
        return tensor.to(like.dtype) if isinstance(like, torch.Tensor) else tensor
    out = like_input(tensor, like)
    return out if type(like) is torch.Tensor else out.as_subclass(type(like))


def _box_rows(bbox: Any) -> np.ndarray | None:
    """Return an item's box or boxes as a 2-D float array (one row per frame), or None."""
    if bbox is None:
        return None
    try:
        rows = np.asarray(bbox, np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"bbox must be one box x0, y0, x1, y1 or one per frame, (T, 4), in pixels; got "
            f"{bbox!r} ({e})"
        ) from None
    return rows[None] if rows.ndim == 1 else rows


def _clip_keypoints(keypoints: Any, frames: int) -> np.ndarray:
    """Return a clip's keypoints as float64 (T, K, D), or say why they are not."""
    points = _keypoint_array(keypoints)
    if points.ndim != 3 or points.shape[0] != frames or points.shape[2] < 2:
        raise ValueError(
            f"keypoints must hold one block of K keypoints per frame of the clip, (T, K, 2) or "
            f"(T, K, 3) x, y[, visibility] in pixels with T = {frames}; got shape "
            f"{tuple(points.shape)}"
        )
    return points


def _lowered_keypoints(keypoints: Any, flags: np.ndarray) -> Any:
    """Return a copy of (T, K, 3+) keypoints, in their type, the covered visibilities lowered."""
    where = "keypoints' visibility"
    if isinstance(keypoints, torch.Tensor):
        values = keypoints.detach().cpu().numpy().copy()
        values[..., 2] = lower_visibility(values[..., 2], flags, None, where)
        return torch.from_numpy(values).to(keypoints.device)
    values = np.array(keypoints, copy=True)
    values[..., 2] = lower_visibility(values[..., 2], flags, None, where)
    return values


_NESTED = ("transform", "transforms", "target_transform", "dataset", "datasets")


def reseed_albumentations(obj: Any, seed: int) -> int:
    """Give every albumentations transform reachable from ``obj`` the random seed ``seed``.

    Searches ``obj`` itself and, recursively, its attributes named ``transform``,
    ``transforms``, ``target_transform``, ``dataset`` and ``datasets`` (and lists or tuples of
    them), which covers torchvision-style datasets, ``Subset``, ``ConcatDataset`` and
    :class:`OccludedDataset`. A ``Compose`` passes the seed on to its children.

    Returns
    -------
    int
        How many top-level transforms or pipelines were reseeded.
    """
    if "albumentations" not in sys.modules:
        return 0  # nothing can hold an albumentations transform
    from albumentations.core.composition import BaseCompose
    from albumentations.core.transforms_interface import BasicTransform

    seen: set[int] = set()

    def visit(o: Any, depth: int) -> int:
        if o is None or id(o) in seen or depth > 8:
            return 0
        seen.add(id(o))
        if isinstance(o, BasicTransform | BaseCompose):
            o.set_random_seed(seed)
            return 1
        if isinstance(o, list | tuple):
            return sum(visit(v, depth + 1) for v in o)
        if isinstance(o, str | bytes | np.ndarray | torch.Tensor | Mapping):
            return 0
        return sum(visit(getattr(o, name, None), depth + 1) for name in _NESTED)

    return visit(obj, 0)


def worker_init_fn(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: give each worker's albumentations transforms their own seed.

    Uses the worker's seed from PyTorch (``get_worker_info().seed``: the DataLoader's base seed,
    drawn from its ``generator`` at each epoch's start, plus ``worker_id``), so with
    ``DataLoader(..., generator=torch.Generator().manual_seed(s))`` two runs match, workers
    differ, and each epoch differs. :class:`OccludedDataset` needs no such help; this is for
    albumentations pipelines inside your dataset (found by :func:`reseed_albumentations`).
    """
    info = get_worker_info()
    if info is None:
        return
    reseed_albumentations(info.dataset, info.seed % 2**32)


__all__ = [
    "DictItems",
    "ItemAdapter",
    "Occluded",
    "OccludedDataset",
    "TupleItems",
    "default_adapter",
    "item_generator",
    "item_seed",
    "reseed_albumentations",
    "worker_init_fn",
]
