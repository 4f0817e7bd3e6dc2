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
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    check_aim,
    joint_neighbourhood,
)
from ..core.aim import Aim
from ..core.occluder import Occluding
from ..core.occlusion import Occlusion, check_image, clip_box, empty_occlusion
from ..core.policy import RandomOcclusion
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
        CHW tensor when the dataset converts to tensors.
    mask : numpy.ndarray or torch.Tensor
        Bool (H, W), True where occluded.
    degree : float
        The achieved degree of occlusion (0 when the item was not occluded): of the item's
        region where it has one, else of its box.
    keypoints_occluded : numpy.ndarray, torch.Tensor or None
        Bool per keypoint, or None when the item has no keypoints.
    box_degree : float or None
        The degree of the box, where the adapter read a region or the dataset measures on the
        aimed joints' neighbourhood (then ``degree`` is the region's); None otherwise.
    aimed : numpy.ndarray, torch.Tensor or None
        With the dataset's ``aim``: bool per keypoint (the keypoints' shape without the last
        axis), True at each joint a shape was centred on; None without an aim.
    """

    image: Any
    mask: Any
    degree: float
    keypoints_occluded: Any
    box_degree: float | None = None
    aimed: Any = None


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
    return bbox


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
        box its bounding box places the shapes. A missing key or None value: the degree is the
        box's (``box_degree_key`` holds it too). Default None: no region.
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
    """Wrap a map-style dataset so that each item's image is occluded in its person box.

    Parameters
    ----------
    dataset : map-style dataset
        Anything with ``__getitem__(int)`` and ``__len__``, whose items hold an image (numpy
        (H, W[, C]), PIL image, or (C, H, W) / (H, W) tensor, any dtype the occluders accept)
        and optionally a person box and keypoints in pixels. A tensor image comes back on its
        device, in its dtype and memory layout; one that looks (H, W, C) is refused, as are
        tensors that require grad.
    occlusion : RandomOcclusion, Occluding, str or list of str
        What to apply. An occluder (any :class:`~occluders.Occluding`: an ``Occluder``, a
        ``Mixture``, a kind of one's own) or kind names are wrapped in
        ``RandomOcclusion(occlusion)`` (degree uniform in [0, 0.7], p = 0.5, the paper's policy).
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
        occlusion: RandomOcclusion | Occluding | str | Sequence[str],
        *,
        seed: int | None = None,
        adapter: ItemAdapter | None = None,
        to_tensor: bool = False,
        aim: Aim | None = None,
        joint_radius: float | None = None,
    ) -> None:
        if not (hasattr(dataset, "__getitem__") and hasattr(dataset, "__len__")):
            raise TypeError(
                f"dataset must be map-style (__getitem__ and __len__); got {type(dataset).__name__}"
            )
        if not isinstance(occlusion, RandomOcclusion):
            occlusion = RandomOcclusion(occlusion)
        if seed is None:
            seed = int(torch.randint(0, 2**63 - 1, (), dtype=torch.int64).item())
        item_generator(seed, 0, 0)  # validates the seed
        self.dataset = dataset
        self.occlusion = occlusion
        self.seed = int(seed)
        self.adapter = adapter
        self.to_tensor = bool(to_tensor)
        self.aim, self.joint_radius = check_aim(aim, joint_radius, occlusion.occluder)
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
        """Occlude one item: on its box, its region, or its aimed joints' neighbourhood."""
        kwargs: dict[str, Any] = {}
        if region is not None:
            kwargs["region"] = region
        if self.aim is not None:
            kwargs.update(aim=self.aim, keypoints=points)
        if self.aim is not None and self.joint_radius is not None:
            if region is not None:
                raise ValueError(
                    "the item has a region and joint_radius measures the degree on the aimed "
                    "joints' neighbourhood: give one of them (the adapter's region, or "
                    "OccludedDataset(joint_radius=))"
                )
            image = check_image(array)
            box = clip_box(bbox, image.shape)
            neighbourhood = joint_neighbourhood(
                self.aim, image.shape, points, box, self.joint_radius
            )
            if neighbourhood is None:  # no chosen joint labelled in the box: nothing to cover
                return empty_occlusion(image, box)
            kwargs["region"] = neighbourhood
        return self.occlusion(array, bbox, rng=rng, **kwargs)

    def __repr__(self) -> str:
        return (
            f"OccludedDataset({type(self.dataset).__name__} of {len(self)}, {self.occlusion!r}, "
            f"seed={self.seed}, epoch={self.epoch}, to_tensor={self.to_tensor})"
        )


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
