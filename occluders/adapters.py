"""What the adapters share: output keys, the occluder argument, people, settings, randomness.

Output keys
-----------
Every adapter writes its results under the keys defined here, and only here:
:data:`OCCLUSION_MASK_KEY`, :data:`DEGREE_KEY`, :data:`BOX_DEGREE_KEY`, :data:`TARGET_KEY`,
:data:`BOXES_KEY` and :data:`FLAGS_KEY`. The occlusion mask is True (or 1) where a pixel is
occluded, in the pixels of the image the adapter returns. Its dtype is ``bool`` (a numpy array,
or a bool tensor in torch), so that ``image[mask]`` selects the occluded pixels, as
:attr:`occluders.Occlusion.mask` does; the one exception is albumentations, whose mask targets
must be ``uint8`` for its geometric transforms (OpenCV warps) to move them:
``occluders.albumentations.Occlude`` returns a uint8 mask of 0 and 1.

The occluder argument
---------------------
Every adapter's ``kind`` takes kind names (built by
:func:`~occluders.core.policy.build_occluder` with ``bank``, ``fill`` and ``kind_params``) or an
occluder object (any :class:`~occluders.Occluding`: an ``Occluder``, a ``Mixture``, a kind of
one's own), which is used as it is; :func:`check_kind` refuses an object together with the
arguments that only build kinds from names.

People and visibility
---------------------
Several people of one image are occluded in two steps that every adapter shares:
:func:`choose_people` picks the boxes to occlude (the first, a random one, or all), and
:func:`occlude_people` occludes them in turn, each box to its own requested degree with its own
seed, so that a second image of the same call (a video frame, another view) gets exactly the
same layouts. :func:`lower_visibility` lowers the visibility of the keypoints an occlusion
covers, by COCO's rule.

Regions
-------
Where an adapter is given a *region* per person (a bool (H, W) mask of the person, see
:func:`occluders.core.occlusion.check_region`), each person's degree is measured on its region
instead of its box: :func:`split_regions` reads the (H, W) or (N, H, W) masks a sample holds,
:func:`pair_regions` gives each person box its region (or, without boxes, makes each region a
person, placed over its bounding box), and :class:`PersonStep` carries the region into
:func:`occlude_people`. :data:`DEGREE_KEY` then holds the regions' degrees and
:data:`BOX_DEGREE_KEY` the boxes'.

Aiming at joints
----------------
Where an adapter is given an :class:`~occluders.Aim`, each person's shapes are centred on
chosen joints of that person's keypoints, as the occluders do per call: :class:`PersonStep`
carries the aim and the person's keypoints into :func:`occlude_people`, which resolves them on
the person's box and reports each shape's joint in :attr:`~occluders.Occlusion.aimed`.
:func:`person_keypoints` gives each person its rows of a sample's keypoints,
:func:`check_aim` checks the options (``aim``, and ``joint_radius``, which measures the degree
on the aimed joints' neighbourhood, :func:`joint_neighbourhood`), and :func:`aim_config` /
:func:`aim_from_config` give an aim the plain form a saved configuration holds.

Pasted people as rows
---------------------
Where an adapter appends the people that :class:`~occluders.People` pasted to its targets
(``add_people=True``), :func:`occlude_people_rows` occludes as :func:`occlude_people` does and
gathers them as :class:`PastedRows`: boxes, keypoints with their visibility in the final image,
masks and degrees, in depth order, back to front (each step's people after the earlier steps',
each in front of the rows before it).

Clips
-----
Where an adapter occludes a clip as one (``occluders.torch.OccludeClip``,
``occluders.albumentations.Occlude(clip=True)``), :func:`clip_occluder` builds the
:class:`~occluders.ClipOccluder` of its options, :func:`clip_boxes` reads one person box per
frame (or one box for every frame), :func:`occlude_clip_frames` occludes the clip from one
integer seed, so that ``ClipOccluder`` called directly with that seed gives the same masks, and
:func:`clip_keypoint_flags` flags each frame's keypoints on that frame's mask.

Plug-ins
--------
The framework plug-ins (MMPose, Ultralytics) are transforms of a framework's data pipeline that
check the same settings (:func:`check_settings`), build their occluder (:class:`PolicyOwner`,
:func:`build_policy`) and draw from one numpy generator per process (:class:`ProcessRng`):
DataLoader workers and distributed ranks each get their own stream, reproducibly, without the
global random states.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .core.aim import Aim, check_joint_radius, targets
from .core.fill import Fill
from .core.occluder import _KINDS, Occluder, Occluding, forward
from .core.occlusion import (
    Box,
    Occlusion,
    as_region,
    check_region,
    degree_of_occlusion,
    region_box,
)
from .core.params import check_fits
from .core.policy import Mixture, RandomOcclusion, _kind_names, build_occluder
from .core.skeletons import SKELETONS, Skeleton
from .kinds.people import PeopleOcclusion
from .video import ClipOccluder, ClipOcclusion

OCCLUSION_MASK_KEY = "occlusion_mask"
"""Key of the occlusion mask: (H, W), True (1 in albumentations' uint8) where occluded."""

DEGREE_KEY = "occlusion_degree"
"""Key of the achieved degrees: float32, one per person box (the mask's degree in the box, or in
the person's region where the adapter was given regions)."""

BOX_DEGREE_KEY = "occlusion_box_degree"
"""Key of the boxes' degrees where the adapter was given regions: float32, one per person, the
fraction of the person box's pixels occluded (of the region's bounding box without a box)."""

TARGET_KEY = "occlusion_target"
"""Key of the requested degrees: float32, one per person box, 0 where a box was not occluded."""

BOXES_KEY = "occlusion_boxes"
"""Key of the boxes the degrees refer to: int64 (N, 4) ``x0, y0, x1, y1`` in pixels of the
returned image, ends exclusive; ``(0, 0, 0, 0)`` for a box with no pixel in the image."""

FLAGS_KEY = "keypoints_occluded"
"""Key of the keypoint flags: bool, True where the occlusion covers a keypoint."""

AIMED_KEY = "keypoints_aimed"
"""Key of the aimed joints where the adapter was given an aim: bool, one per keypoint (the
keypoints' shape without the coordinate axis), True at each joint a shape was centred on."""

OUTPUT_KEYS = (
    OCCLUSION_MASK_KEY, DEGREE_KEY, BOX_DEGREE_KEY, TARGET_KEY, BOXES_KEY, FLAGS_KEY, AIMED_KEY,
)  # fmt: skip
"""Every key an adapter may add to a sample."""

CLIP_SEED_HIGH = 2**63 - 1
"""The (exclusive) bound of the integer seeds a clip is occluded from."""

COCO_OCCLUDED = 1.0
"""Default visibility of a covered keypoint: COCO's "labelled, not visible" (a joint stays in a
loss that weights joints by ``v > 0``)."""

KindSpec = str | Sequence[str] | Occluding
"""What an adapter's ``kind`` takes: a kind name, a list of names, or an occluder object."""

CHANNEL_ORDERS = ("bgr", "rgb")
"""Values of the plug-ins' ``channel_order`` option."""


def check_settings(
    channel_order: object, occluded_value: object, kind_params: object, seed: object
) -> tuple[float | None, int | np.random.Generator | None]:
    """Check the settings every plug-in takes; return ``occluded_value`` and ``seed`` as stored.

    Raises
    ------
    TypeError, ValueError
        Naming the argument and what it allows.
    """
    if not isinstance(channel_order, str) or channel_order not in CHANNEL_ORDERS:
        raise ValueError(
            f"channel_order must be one of {', '.join(map(repr, CHANNEL_ORDERS))}; "
            f"got {channel_order!r}"
        )
    if occluded_value is not None:
        if isinstance(occluded_value, bool) or not isinstance(occluded_value, numbers.Real):
            raise TypeError(f"occluded_value must be a number or None; got {occluded_value!r}")
        if not math.isfinite(occluded_value):
            raise ValueError(f"occluded_value must be finite; got {occluded_value!r}")
        occluded_value = float(occluded_value)
    if kind_params is not None and not isinstance(kind_params, dict):
        raise TypeError(f"kind_params must be a dict or None; got {kind_params!r}")
    if seed is not None and not isinstance(seed, np.random.Generator):
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise TypeError(
                f"seed must be a non-negative int, a numpy.random.Generator or None; got {seed!r}"
            )
        if seed < 0:
            raise ValueError(f"seed must be a non-negative int; got {seed!r}")
        seed = int(seed)
    return occluded_value, seed


PEOPLE = ("first", "random", "all")
"""Values of the ``people`` option: which of a sample's person boxes are occluded."""


def check_people(people: str) -> str:
    """Return ``people`` if it is one of :data:`PEOPLE`.

    Raises
    ------
    ValueError
        For any other value.
    """
    if not isinstance(people, str) or people not in PEOPLE:
        raise ValueError(f"people must be one of {', '.join(map(repr, PEOPLE))}; got {people!r}")
    return people


def choose_people(count: int, people: str, rng: np.random.Generator) -> list[int]:
    """Return the indices of the boxes to occlude among ``count`` person boxes.

    ``"first"``: ``[0]``; ``"random"``: one index drawn uniformly from ``rng`` (the only case
    that uses it); ``"all"``: every index. No boxes give an empty list.
    """
    people = check_people(people)
    if count <= 0:
        return []
    if people == "first":
        return [0]
    if people == "random":
        return [int(rng.integers(count))]
    return list(range(count))


@dataclass(frozen=True, slots=True, eq=False)
class PersonStep:
    """One person's occlusion: the clipped box, the requested degree, the occluder's seed.

    ``region``, if given, is the person's checked read-only bool (H, W) region, inside ``box``
    (see :func:`pair_regions`): the degree is then measured on it. ``aim``, if given, centres
    the shapes on joints of ``keypoints``, the person's (K, 2) or (K, 3) rows ``x, y[,
    visibility]`` in pixels (see :func:`person_keypoints`).
    """

    box: Box
    requested: float
    seed: int
    region: np.ndarray | None = None
    aim: Aim | None = None
    keypoints: np.ndarray | None = None


def occlude_people(
    occluder: Occluding, image: np.ndarray, steps: Sequence[PersonStep]
) -> tuple[np.ndarray, np.ndarray, list[Occlusion]]:
    """Occlude each step's box in turn and return the image, the union mask and one result each.

    Parameters
    ----------
    occluder : Occluding
        What to apply (an :class:`~occluders.Occluder`, a :class:`~occluders.Mixture`, a kind
        of one's own).
    image : numpy.ndarray
        A validated (H, W[, C]) image (see :func:`occluders.core.occlusion.check_image`); never
        modified.
    steps : sequence of PersonStep
        Clipped boxes inside the image, targets in [0, 1] (0 skips the box), integer seeds,
        each person's region or None (see :func:`pair_regions`), and each person's aim and
        keypoints or None.

    Returns
    -------
    image : numpy.ndarray
        The occluded image (a new array, also when nothing was occluded).
    mask : numpy.ndarray
        Bool (H, W), the union of every step's occlusion.
    occlusions : list of Occlusion
        One per step, in order. Each holds the returned image and union mask, its own box, target
        and kind (``"none"`` when the step occluded nothing), and the degree of the union mask in
        its box, or in its region where the step has one (then
        :attr:`~occluders.Occlusion.box_degree` is the box's and
        :attr:`~occluders.Occlusion.region` the region): where people overlap, another person's
        occlusion counts too, so a degree can exceed its target. With an aim,
        :attr:`~occluders.Occlusion.aimed` names each shape's joint (None where no chosen joint
        of the person was usable and the shapes were placed over the box, as the occluders do).

    Raises
    ------
    TypeError, ValueError
        Where a step's aim cannot be resolved on its keypoints (see :class:`~occluders.Aim`):
        keypoints missing, of the wrong shape, or with fewer rows than the aim's joints.
    """
    out, mask, occlusions, _ = _occlude_steps(occluder, image, steps)
    return out, mask, occlusions


def _occlude_steps(
    occluder: Occluding, image: np.ndarray, steps: Sequence[PersonStep]
) -> tuple[np.ndarray, np.ndarray, list[Occlusion], list[Occlusion | None]]:
    """:func:`occlude_people`, and each step's own result (None where it occluded nothing)."""
    out = image
    mask = None
    raw: list[Occlusion | None] = []
    for step in steps:
        found = None
        if step.aim is not None:
            found = targets(step.aim, step.keypoints, step.box)
            occluder._check_aim()
        if step.requested == 0.0:
            raw.append(None)
            continue
        rng = np.random.default_rng(step.seed)
        # forward() passes region= and aim= only where given: a kind of one's own that
        # measures boxes only need not take them.
        res = forward(occluder, out, step.box, step.requested, rng, step.region, found)
        out = res.image
        if mask is None:
            mask = res.mask
        else:
            mask = mask | res.mask
        raw.append(res)
    if mask is None:
        out, mask = image.copy(), np.zeros(image.shape[:2], np.bool_)
    results = [_result(out, mask, s, r) for s, r in zip(steps, raw, strict=True)]
    return out, mask, results, raw


def _result(
    image: np.ndarray, mask: np.ndarray, step: PersonStep, raw: Occlusion | None
) -> Occlusion:
    """Return one person's result, measured on the call's union mask.

    A step that pasted people (:class:`~occluders.People`) keeps them: its result is a
    :class:`~occluders.PeopleOcclusion` whose ``pasted`` is the step's own.
    """
    kind = "none" if raw is None else raw.kind
    aimed = None if raw is None else raw.aimed
    box_degree = degree_of_occlusion(mask, step.box)
    if step.region is None:
        res = Occlusion(image, mask, box_degree, step.box, step.requested, kind, aimed=aimed)
    else:
        degree = degree_of_occlusion(mask, step.box, step.region)
        res = Occlusion(
            image, mask, degree, step.box, step.requested, kind,
            box_degree=box_degree, region=step.region, aimed=aimed,
        )  # fmt: skip
    if isinstance(raw, PeopleOcclusion):
        return PeopleOcclusion.of(res, raw.pasted, raw.skeleton)
    return res


@dataclass(frozen=True, slots=True, eq=False)
class PastedRows:
    """The people a call pasted (:class:`~occluders.People`), as rows to append to its targets.

    One entry per pasted person that covers a pixel of the image, in depth order, back to
    front: the people pasted over the first occluded person (its
    :attr:`~occluders.PeopleOcclusion.pasted`, back to front), then those pasted over the next
    one, and so on; each is in front of every entry before it, and all are in front of the
    call's own people. Coordinates are pixels of the occluded image.

    Attributes
    ----------
    keypoints : numpy.ndarray
        float64 (P, K, 3) ``x, y, v`` in the skeleton's order (COCO visibility, as
        :attr:`~occluders.PastedPerson.keypoints`), with two changes that make them rows of a
        dataset: a keypoint covered by a person or shape drawn after its person (in a later step
        of the call too) has ``v`` at most 1, and an unlabelled keypoint (NaN) is ``0, 0, 0``,
        COCO's way of writing it.
    boxes : numpy.ndarray
        float64 (P, 4), each person's tight box ``x0, y0, x1, y1`` (ends exclusive).
    masks : numpy.ndarray
        bool (P, H, W), each person's pixels (amodal: whether or not a later person covers them).
    covered : numpy.ndarray
        bool (P, K), True for each labelled keypoint in the image whose pixel a person or shape
        drawn after its person covers.
    degrees : numpy.ndarray
        float64 (P,), each person's degree of occlusion as a region: the fraction of its
        :attr:`masks` pixels covered by what was drawn after it.
    box_degrees : numpy.ndarray
        float64 (P,), the fraction of each person's box covered by what was drawn after it.
    owners : numpy.ndarray
        int64 (P,), the index of the step (the occluded person, in the order of the steps) each
        person was pasted over.
    """

    keypoints: np.ndarray
    boxes: np.ndarray
    masks: np.ndarray
    covered: np.ndarray
    degrees: np.ndarray
    box_degrees: np.ndarray
    owners: np.ndarray

    def __len__(self) -> int:
        return len(self.boxes)

    @property
    def joints(self) -> int:
        """K, the number of keypoints per person (0 when nobody was pasted)."""
        return int(self.keypoints.shape[1])

    def __repr__(self) -> str:
        return f"PastedRows(<{len(self)} people, {self.joints} keypoints each>)"


def occlude_people_rows(
    occluder: Occluding, image: np.ndarray, steps: Sequence[PersonStep]
) -> tuple[np.ndarray, np.ndarray, list[Occlusion], PastedRows]:
    """:func:`occlude_people`, and the people the steps pasted as :class:`PastedRows`.

    Steps whose kind pastes no people (any kind but :class:`~occluders.People`, a
    :class:`~occluders.Mixture` that drew another kind) add no rows, but what they draw covers
    the people pasted before them.
    """
    out, mask, occlusions, raw = _occlude_steps(occluder, image, steps)
    return out, mask, occlusions, pasted_rows(raw, image.shape[:2])


def pasted_rows(raw: Sequence[Occlusion | None], shape: tuple[int, ...]) -> PastedRows:
    """Return the people of each step's own result (None: nothing drawn) as :class:`PastedRows`.

    ``raw`` holds the results of the steps of one call in the order they were drawn, each
    drawn over the one before; ``shape`` is the image's (H, W).
    """
    h, w = int(shape[0]), int(shape[1])
    ahead = np.zeros((h, w), np.bool_)  # everything drawn after the person looked at
    # Walked front to back, so that what lies ahead of each person is known when it is reached.
    rows: list[tuple[int, np.ndarray, Box, np.ndarray, np.ndarray, np.ndarray]] = []
    joints = 0
    for s in range(len(raw) - 1, -1, -1):
        res = raw[s]
        if res is None:
            continue
        if isinstance(res, PeopleOcclusion):
            joints = len(res.skeleton)
            for person in reversed(res.pasted):
                if person.box is not None:
                    points, covered = _person_rows(person.keypoints, ahead)
                    rows.append((s, points, person.box, person.mask, covered, ahead))
                ahead = ahead | person.mask
        ahead = ahead | res.mask
    rows.reverse()
    if not rows:
        return PastedRows(
            np.zeros((0, joints, 3)), np.zeros((0, 4)), np.zeros((0, h, w), np.bool_),
            np.zeros((0, joints), np.bool_), np.zeros(0), np.zeros(0), np.zeros(0, np.int64),
        )  # fmt: skip
    degrees = [float(front[mask].mean()) for _, _, _, mask, _, front in rows]
    box_degrees = [degree_of_occlusion(front, box) for _, _, box, _, _, front in rows]
    return PastedRows(
        keypoints=_frozen(np.stack([r[1] for r in rows])),
        boxes=_frozen(np.array([r[2] for r in rows], np.float64)),
        masks=_frozen(np.stack([r[3] for r in rows])),
        covered=_frozen(np.stack([r[4] for r in rows])),
        degrees=_frozen(np.array(degrees)),
        box_degrees=_frozen(np.array(box_degrees)),
        owners=_frozen(np.array([r[0] for r in rows], np.int64)),
    )


def _person_rows(keypoints: np.ndarray, ahead: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return one pasted person's (K, 3) rows and (K,) flags, given what is drawn ahead of it."""
    out = np.array(keypoints, np.float64, copy=True)
    x, y, v = out[:, 0], out[:, 1], out[:, 2]
    h, w = ahead.shape
    inside = (v > 0) & (x >= 0) & (x < w) & (y >= 0) & (y < h)  # False for NaN
    covered = np.zeros(len(out), np.bool_)
    where = np.flatnonzero(inside)
    covered[where] = ahead[np.floor(y[where]).astype(np.intp), np.floor(x[where]).astype(np.intp)]
    out[covered, 2] = np.minimum(v[covered], COCO_OCCLUDED)
    unlabelled = ~np.isfinite(out[:, :2]).all(axis=1)
    out[unlabelled] = 0.0  # COCO writes an unlabelled keypoint as 0, 0, 0
    return out, covered


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


_AIM_FIELDS = ("joints", "skeleton", "names", "prior", "jitter")
"""The arguments of :class:`~occluders.Aim`, the keys of its saved form (:func:`aim_config`)."""


def check_aim(
    aim: object, joint_radius: object, occluder: Occluding | None = None, *, region: object = None
) -> tuple[Aim | None, float | None]:
    """Check an adapter's ``aim`` and ``joint_radius``; return them as the adapter keeps them.

    Parameters
    ----------
    aim : Aim, mapping or None
        An :class:`~occluders.Aim`, or its saved form (:func:`aim_config`), which is rebuilt.
    joint_radius : float or None
        Measure the degree on the aimed joints' neighbourhood, discs of this radius in units
        of the person box's height (:func:`joint_neighbourhood`); None: on the box.
    occluder : Occluding, optional
        What the adapter applies: it must be aimable (every kind and ``Mixture`` is).
    region : object, optional
        The adapter's region option; ``joint_radius`` is another region, so both are refused.

    Raises
    ------
    TypeError
        If ``aim`` is neither an Aim, its saved form nor None, ``joint_radius`` is not a
        number, or the occluder cannot be aimed.
    ValueError
        If ``joint_radius`` is not positive and finite, is given without ``aim`` or with a
        region, or the saved form is not one.
    """
    if isinstance(aim, Mapping):
        aim = aim_from_config(aim)
    elif aim is not None and not isinstance(aim, Aim):
        raise TypeError(
            f"aim must be an occluders.Aim, its dict form ({', '.join(_AIM_FIELDS)}) or None; "
            f"got {type(aim).__name__}"
        )
    if joint_radius is not None and region is not None:  # name the region the caller gave
        raise ValueError(
            f"joint_radius and region both say what the degree counts (the joints' "
            f"neighbourhood, or region={region!r}): give one of them"
        )
    joint_radius = check_joint_radius(joint_radius, aim)
    if aim is not None and occluder is not None:
        occluder._check_aim()
    return aim, joint_radius


def aim_config(aim: Aim) -> dict[str, Any]:
    """Return ``aim`` as plain data (a JSON or YAML file can hold it): its arguments.

    :func:`aim_from_config` (or ``Aim(**config)`` for a built-in skeleton) rebuilds it. Keys:
    ``joints`` (an index, a name or a list), ``skeleton`` (a built-in skeleton's name, a
    skeleton's :meth:`~occluders.Skeleton.as_dict`, or None), ``names`` (only when given),
    ``prior`` (None, a list, or a mapping of joint names or indices to weights) and
    ``jitter``.
    """
    joints = aim.joints
    if isinstance(joints, str) or not isinstance(joints, Sequence):
        joints_out: Any = _plain(joints)
    else:
        joints_out = [_plain(j) for j in joints]
    skeleton = aim.skeleton
    skeleton_out: Any = None
    if skeleton is not None:
        builtin = SKELETONS.get(skeleton.name)
        same = builtin is not None and builtin.as_dict() == skeleton.as_dict()
        skeleton_out = skeleton.name if same else skeleton.as_dict()
    prior = aim.prior
    if isinstance(prior, Mapping):
        prior = {_plain(k): float(v) for k, v in prior.items()}
    elif prior is not None:
        prior = [float(v) for v in prior]
    out: dict[str, Any] = {"joints": joints_out, "skeleton": skeleton_out}
    if aim.names:
        out["names"] = {k: list(v) for k, v in aim.names.items()}
    out.update(prior=prior, jitter=aim.jitter)
    return out


def _plain(value: Any) -> Any:
    """Return a joint index as an int (numpy's too) and anything else as it is."""
    return int(value) if isinstance(value, numbers.Integral) else value


def aim_from_config(config: Mapping[str, Any]) -> Aim:
    """Return the :class:`~occluders.Aim` that :func:`aim_config` describes.

    A saved JSON file turns a prior's joint indices into strings (``{"9": 3}``): such keys
    are read back as indices, unless they name a joint.

    Raises
    ------
    ValueError
        If ``config`` holds other keys than the Aim's arguments, or no ``joints``; as
        :class:`~occluders.Aim` for bad values.
    """
    unknown = sorted(set(map(str, config)) - set(_AIM_FIELDS))
    if unknown or "joints" not in config:
        raise ValueError(
            f"aim as a dict holds the arguments of occluders.Aim ({', '.join(_AIM_FIELDS)}; "
            f"joints is required); got the keys {sorted(map(str, config))}"
        )
    kwargs = dict(config)
    skeleton = kwargs.get("skeleton", "coco")
    if isinstance(skeleton, Mapping):
        kwargs["skeleton"] = Skeleton.from_dict(skeleton)
    prior = kwargs.get("prior")
    if isinstance(prior, Mapping):
        probe = Aim(kwargs["joints"], skeleton=kwargs.get("skeleton", "coco"),
                    names=kwargs.get("names"))  # fmt: skip
        known = {**(probe.skeleton.names() if probe.skeleton else {}), **probe.names}
        kwargs["prior"] = {
            int(k) if isinstance(k, str) and k.isdigit() and k not in known else k: v
            for k, v in prior.items()
        }
    return Aim(**kwargs)


def person_keypoints(
    points: np.ndarray,
    count: int,
    people: str,
    name: str,
    *,
    flat: bool = False,
    joints: int = 0,
) -> list[np.ndarray]:
    """Return each person's keypoints, (K, D) rows ``x, y[, visibility]``, for ``count`` people.

    Parameters
    ----------
    points : numpy.ndarray
        The sample's keypoints, float: (N, K, D), one block per person in the order of the
        person boxes; (K, D), the first person's; or, with ``flat``, (N * K, D), the people's
        rows one after the other (albumentations' layout).
    count : int
        The number of people (person boxes, or regions without boxes; 1 for the whole image).
    people : str
        The adapter's ``people`` option: one person's keypoints with several people are
        refused unless it is ``"first"``.
    name : str
        Names the keypoints in the errors.
    joints : int
        The rows an aim reads (its largest joint index plus one): a sample with no keypoint
        rows at all (an image without people) gives each person that many unlabelled (NaN)
        rows, so that it is aimed at nothing and occluded as without an aim.

    Raises
    ------
    ValueError
        If the keypoints cannot be split among the people so.
    """
    if len(points) == 0 and (points.ndim == 3 or flat or count == 1):
        return [np.full((joints, points.shape[-1]), np.nan) for _ in range(count)]
    if points.ndim == 2 and flat and count > 1:
        if len(points) % count:
            raise ValueError(
                f"{name}: aim reads K keypoints per person, the people's rows one after "
                f"another in the order of the person boxes, but {len(points)} rows do not split "
                f"among {count} boxes"
            )
        return list(points.reshape(count, len(points) // count, points.shape[1]))
    if points.ndim == 2:
        if count > 1 and people != "first":
            raise ValueError(
                f"{name} are one person's, (K, {points.shape[1]}), but there are {count} "
                f"person boxes and people={people!r}; give (N, K, {points.shape[1]}), one "
                "block per box in the boxes' order, or people='first'"
            )
        return [points]
    if points.ndim == 3:
        if len(points) != count:
            raise ValueError(
                f"{name} hold {len(points)} people's keypoints, (N, K, D) = "
                f"{tuple(points.shape)}, but there are {count} person boxes; give one block "
                "per box, in the boxes' order"
            )
        return list(points)
    raise ValueError(
        f"{name} must be (K, D) or (N, K, D) for aim, x, y[, visibility] per joint; got "
        f"shape {tuple(points.shape)}"
    )


def joint_neighbourhood(
    aim: Aim, shape: tuple[int, ...], keypoints: Any, box: Box, radius: float
) -> np.ndarray | None:
    """Return the aimed joints' neighbourhood in ``box`` as a read-only region, or None.

    The region of :meth:`Aim.region <occluders.Aim.region>`: discs of ``radius`` box heights
    around the person's chosen joints, clipped to the box. None where none of the chosen joints
    is labelled inside the box: the region would be empty, and the person is not occluded (as
    a person whose region is empty).

    Raises
    ------
    TypeError, ValueError
        As :func:`occluders.core.aim.targets` for missing or malformed keypoints.
    """
    targets(aim, keypoints, box)  # checks the keypoints: a ValueError below means no joint
    try:
        region = aim.region(shape, keypoints, box, radius=radius)
    except ValueError:
        return None
    region.flags.writeable = False
    return region


def split_regions(value: Any, shape: tuple[int, ...], name: str) -> tuple[list[np.ndarray], bool]:
    """Return the regions a sample holds, as read-only bool (H, W) arrays, and if it held one.

    Parameters
    ----------
    value : numpy.ndarray or sequence of numpy.ndarray
        One region, (H, W) or (H, W, 1), or one per person, (N, H, W) or (N, H, W, 1), or a
        list of (H, W) or (H, W, 1) arrays (the layouts of albumentations' ``mask`` and
        ``masks``). Bool, or integers holding only 0 and 1; never modified. A region may be
        empty (all False): that person has no pixel to occlude.
    shape : tuple of int
        The image's shape; only (H, W) is used.
    name : str
        Names the argument in the errors, e.g. ``"region='masks'"``.

    Returns
    -------
    regions : list of numpy.ndarray
        One read-only bool (H, W) array per person, in order.
    single : bool
        True when ``value`` was one (H, W) region rather than a stack of them.

    Raises
    ------
    TypeError
        If ``value`` is not a numpy array (or a list of them) of dtype bool or integer.
    ValueError
        If its shape is none of the above for the image's (H, W), or integers other than 0
        and 1 appear.
    """
    hw = tuple(shape[:2])
    if isinstance(value, list | tuple):
        if not value:
            return [], False
        parts = [_one_region(v, hw, f"{name}[{i}]") for i, v in enumerate(value)]
        return parts, False
    if not isinstance(value, np.ndarray):
        raise TypeError(
            f"{name} must be a numpy array of dtype bool (or 0/1 integers), (H, W) or "
            f"(N, H, W); got {type(value).__name__}"
        )
    if value.shape == hw or value.shape == (*hw, 1):
        return [_one_region(value, hw, name)], True
    if value.ndim in (3, 4) and value.shape[1:] in (hw, (*hw, 1)):
        return [_one_region(v, hw, f"{name}[{i}]") for i, v in enumerate(value)], False
    raise ValueError(
        f"{name} must be one region of the image's (H, W) = {hw}, or one per person, "
        f"(N, H, W) (a trailing axis of 1 is allowed); got shape {tuple(value.shape)}"
    )


def _one_region(value: Any, hw: tuple[int, ...], name: str) -> np.ndarray:
    """Return one (H, W) region as a read-only bool array; it may be empty."""
    if isinstance(value, np.ndarray) and value.shape == (*hw, 1):
        value = value[..., 0]  # a mask target with a channel axis
    return as_region(value, hw, name)


def pair_regions(
    boxes: Sequence[Box | None] | None,
    regions: Sequence[np.ndarray],
    single: bool,
    people: str,
    name: str,
) -> list[tuple[Box | None, np.ndarray | None]]:
    """Give each person its placement box and region; ``(None, ...)`` where nothing is occluded.

    Parameters
    ----------
    boxes : sequence of (Box or None), or None
        The sample's person boxes, clipped to the image (None for a box with no pixel in it);
        None when the sample has no boxes: each region is then a person, placed over its
        bounding box.
    regions : sequence of numpy.ndarray
        The regions from :func:`split_regions`: one per box, in the boxes' order, or ``single``.
    single : bool
        True for one (H, W) region: the first person's. With several boxes it is refused
        unless ``people`` is ``"first"`` (the other boxes keep ``None`` regions).
    people : str
        The adapter's ``people`` option (:data:`PEOPLE`).
    name : str
        Names the argument in the errors.

    Returns
    -------
    list of (box, region)
        One pair per person. The box is None where there is nothing to occlude (a box outside
        the image, or an empty region), so the person is skipped.

    Raises
    ------
    ValueError
        If the number of regions does not match the boxes, or a region has pixels outside its
        person's box.
    """
    if boxes is None:
        return [(None, r) if not r.any() else (region_box(r), r) for r in regions]
    if single and len(boxes) > 1 and people != "first":
        raise ValueError(
            f"{name} is one person's region, (H, W), but there are {len(boxes)} person boxes "
            f"and people={people!r}; give one region per box, (N, H, W) in the boxes' order, or "
            "people='first'"
        )
    if not single and len(regions) != len(boxes):
        raise ValueError(
            f"{name} holds {len(regions)} regions but there are {len(boxes)} person boxes; give "
            "one region per box, in the boxes' order"
        )
    pairs: list[tuple[Box | None, np.ndarray | None]] = []
    for i, box in enumerate(boxes):
        region = regions[i] if i < len(regions) else None
        where = name if single else f"{name}[{i}]"
        if box is not None and region is not None:
            if not region.any():
                box = None  # the person has no pixel left to occlude (after a crop, say)
            else:
                _check_inside(region, box, where)
        pairs.append((box, region))
    return pairs


def _check_inside(region: np.ndarray, box: Box, name: str) -> None:
    """Refuse a region with pixels outside its person's box, naming the argument."""
    try:
        check_region(region, region.shape, box)
    except ValueError as e:
        message = str(e)
        if message.startswith("region "):
            message = message.removeprefix("region ")
        raise ValueError(f"{name} (the region of the person box {box}) {message}") from None


def clip_occluder(occluder: Occluding, motion: object, speed: object) -> ClipOccluder:
    """Return the :class:`~occluders.ClipOccluder` that moves ``occluder`` by ``motion``.

    ``p`` is left to the adapter (the clip occluder always occludes).

    Raises
    ------
    TypeError
        Naming ``kind`` for a kind clips do not take (people, a kind of one's own).
    ValueError
        Naming ``motion`` or ``speed`` (see :class:`~occluders.ClipOccluder`).
    """
    try:
        return ClipOccluder(occluder, motion, speed)  # type: ignore[arg-type]
    except TypeError as e:
        if str(e).startswith("occluder:"):
            raise TypeError(f"kind: {str(e).removeprefix('occluder: ')}") from None
        raise


def clip_boxes(
    rows: np.ndarray | None, frames: int, size: tuple[int, int], name: str
) -> np.ndarray:
    """Return the ``(T, 4)`` float pixel box of each frame of a clip.

    Parameters
    ----------
    rows : numpy.ndarray or None
        ``(T, 4)`` boxes ``x0, y0, x1, y1`` in pixels (ends exclusive), one per frame; ``(1,
        4)``, one box for every frame; None or ``(0, 4)``: the whole frame.
    frames : int
        The clip's number of frames, T.
    size : (int, int)
        The frames' (H, W).
    name : str
        Names the boxes in the error.

    Raises
    ------
    ValueError
        For boxes that are neither one per frame nor one for all frames.
    """
    h, w = size
    if rows is None or len(rows) == 0:
        return np.tile(np.array([0.0, 0.0, w, h]), (frames, 1))
    arr = np.asarray(rows, np.float64)
    if arr.ndim != 2 or arr.shape[1] < 4:
        raise ValueError(f"{name} must be rows x0, y0, x1, y1; got shape {arr.shape}")
    arr = arr[:, :4]
    if len(arr) == 1:
        return np.repeat(arr, frames, axis=0)
    if len(arr) != frames:
        raise ValueError(
            f"{name} must hold one person box per frame of the clip ({frames} rows, in frame "
            f"order) or one box for every frame; got {len(arr)} rows"
        )
    return arr


def occlude_clip_frames(
    clipper: ClipOccluder, clip: np.ndarray, boxes: np.ndarray, degree: Any, seed: int
) -> ClipOcclusion:
    """Occlude ``clip`` (T, H, W[, C]) with ``clipper`` from the integer ``seed``.

    The same as ``clipper(clip, boxes, degree=degree, rng=seed)``: an adapter's clip is the one
    :class:`~occluders.ClipOccluder` gives with the seed it reports.

    Raises
    ------
    TypeError, ValueError
        Naming the argument, as :class:`~occluders.ClipOccluder` does (``boxes[t]`` for a box
        with no pixel in its frame).
    """
    return clipper(clip, boxes, degree=degree, rng=int(seed))


def clip_keypoint_flags(result: ClipOcclusion, keypoints: np.ndarray, name: str) -> np.ndarray:
    """Return bool ``(T, K)``: whether frame ``t``'s mask covers keypoint ``k`` of frame ``t``.

    ``keypoints`` is ``(T, K, 2+)``, ``x, y`` in pixels first.

    Raises
    ------
    ValueError
        Naming ``name`` for keypoints that are not one block of K per frame.
    """
    kp = np.asarray(keypoints, np.float64)
    frames = len(result)
    if kp.ndim != 3 or kp.shape[0] != frames or kp.shape[2] < 2:
        raise ValueError(
            f"{name} must hold one block of K keypoints per frame of the clip, (T, K, 2) with T "
            f"= {frames}; got shape {kp.shape}"
        )
    return result.occluded(kp)


def lower_visibility(
    values: np.ndarray, covered: np.ndarray, occluded_value: float | None, where: str
) -> np.ndarray:
    """Return ``values`` with the covered entries lowered (a new array; ``values`` is kept).

    A numeric field becomes ``min(v, occluded_value)`` where covered, :data:`COCO_OCCLUDED`
    (1, "labelled, not visible") by default, so a value only ever decreases and an unlabelled 0
    stays 0; a boolean field becomes ``v and bool(occluded_value)`` (False by default).

    Parameters
    ----------
    values : numpy.ndarray
        The visibility, of ``covered``'s shape.
    covered : numpy.ndarray
        Bool, True where the occlusion covers the keypoint.
    occluded_value : float or None
        The value covered keypoints take; None for COCO's.
    where : str
        Names the field in the error for a value its dtype cannot hold (0.5 in an int field).

    Raises
    ------
    ValueError
        If ``occluded_value`` does not fit ``values``' dtype.
    """
    out = np.array(values, copy=True)
    if out.dtype.kind == "b":
        value = False if occluded_value is None else bool(occluded_value)
        out[covered] &= value
        return out
    limit = COCO_OCCLUDED if occluded_value is None else occluded_value
    check_fits(limit, out.dtype, "occluded_value", where)
    out[covered] = np.minimum(out[covered], limit)
    return out


def check_kind(
    kind: object, *, bank: object = None, kind_params: object = None, fill: object = "black"
) -> None:
    """Check an adapter's ``kind`` against the arguments that build kinds from names.

    An occluder object brings its own parameters, bank and fill, so ``bank``, ``kind_params``
    and a ``fill`` other than the default ``"black"`` contradict it.

    Raises
    ------
    TypeError
        If ``kind`` is neither a kind name, a non-empty list of names nor an occluder.
    ValueError
        If ``kind`` is an occluder and ``bank``, ``kind_params`` or ``fill`` is given too.
    """
    if not isinstance(kind, Occluding):
        try:
            _kind_names(kind)  # type: ignore[arg-type]
        except TypeError:
            raise TypeError(
                f"kind must be a kind name, a non-empty list of kind names or an occluder object "
                f"(e.g. occluders.Circles()); got {kind!r}. A config file gives kind by name, "
                f"with its arguments in kind_params"
            ) from None
        return
    given = [
        name
        for name, value, unset in (
            ("bank", bank, None),
            ("kind_params", kind_params, None),
            ("fill", fill, "black"),
        )
        if not (value is unset or (name == "kind_params" and value == {}))
    ]
    if given:
        raise ValueError(
            f"kind={kind!r} is an occluder object, which carries its own parameters; "
            f"{' and '.join(given)} apply only to kinds given by name: pass them to the "
            f"occluder (e.g. occluders.Circles(fill=...), occluders.Objects(bank)) or give kind "
            f"by name"
        )


def occluder_config(occluder: Occluding) -> dict[str, Any]:
    """Return the name form of an occluder: ``kind``, ``bank``, ``kind_params`` that rebuild it.

    :func:`~occluders.core.policy.build_occluder` of the returned arguments gives an equal
    occluder (the same ``repr``). What a saved configuration (albumentations' ``to_dict``, a
    config file) can hold: a registered kind with its constructor arguments, and a mixture of
    distinct registered kinds with uniform weights. Fills are given by their dict form.

    Raises
    ------
    ValueError
        For an occluder that has no name form (a weighted or nested mixture, a kind listed
        twice, an unregistered class, a fill of one's own), saying what to pass instead.
    """
    leaves = list(occluder.kinds) if isinstance(occluder, Mixture) else [occluder]
    why = None
    if isinstance(occluder, Mixture) and occluder.weights is not None:
        if len(set(occluder.weights)) > 1:
            why = "a weighted Mixture"
    names: list[str] = []
    kind_params: dict[str, dict[str, Any]] = {}
    bank = None
    for leaf in leaves:
        if why is not None:
            break
        if not isinstance(leaf, Occluder):
            why = f"a nested {type(leaf).__name__}"
        elif _KINDS.get(leaf.name) is not type(leaf):
            why = f"the unregistered kind {type(leaf).__name__}"
        elif leaf.name in names:
            why = f"a Mixture listing the kind {leaf.name!r} twice"
        else:
            params = _plain_params(leaf)
            if leaf.name == "objects":
                bank = params.pop("bank")
            names.append(leaf.name)
            kind_params[leaf.name] = params
    if why is None:
        kind: str | list[str] = names if isinstance(occluder, Mixture) else names[0]
        try:
            rebuilt = build_occluder(kind, bank, "black", kind_params)
        except (TypeError, ValueError) as e:
            why = f"given arguments that do not rebuild it ({e})"
        else:
            again = list(rebuilt.kinds) if isinstance(rebuilt, Mixture) else [rebuilt]
            if all(_same(a, b) for a, b in zip(leaves, again, strict=True)):
                return {"kind": kind, "bank": bank, "kind_params": kind_params}
            why = "given a fill or parameter without a dict form"
    raise ValueError(
        f"{occluder!r} cannot be saved by name: it is {why}. Give the kind by name "
        f"(kind='circles', kind_params={{'circles': {{...}}}}), or build the transform in code"
    )


def _plain_params(occluder: Occluder) -> dict[str, Any]:
    """Return the constructor arguments as a saved configuration holds them (fills as dicts)."""
    return {k: v.spec if isinstance(v, Fill) else v for k, v in occluder._params().items()}


def _same(a: Occluding, b: Occluding) -> bool:
    """Tell whether two kinds have the same class, arguments and fill class."""
    if type(a) is not type(b) or not isinstance(a, Occluder) or not isinstance(b, Occluder):
        return False
    if type(getattr(a, "_fill", None)) is not type(getattr(b, "_fill", None)):
        return False
    return repr(_plain_params(a)) == repr(_plain_params(b))


def build_policy(
    kind: KindSpec,
    bank: str | None,
    fill: Any,
    kind_params: Mapping[str, Mapping[str, Any] | None] | None,
    degree: Any,
    channel_order: str,
) -> RandomOcclusion:
    """Return the policy of a plug-in: its occluder and degree distribution (``p`` is 1).

    Kind names are built by :func:`~occluders.core.policy.build_occluder`; the objects kind
    gets ``bgr=True`` for a ``"bgr"`` pipeline unless ``kind_params`` says otherwise. An
    occluder object is used as it is (an ``Objects`` keeps its own ``bgr``). The plug-in draws
    its own probability.
    """
    check_kind(kind, bank=bank, kind_params=kind_params, fill=fill)
    if isinstance(kind, Occluding):
        return RandomOcclusion(kind, degree=degree, p=1.0)
    params = {k: dict(v or {}) for k, v in (kind_params or {}).items()}
    names = _kind_names(kind)
    if "objects" in names or (names == ("mixture",) and bank is not None):
        params.setdefault("objects", {}).setdefault("bgr", channel_order == "bgr")
    occluder = build_occluder(kind, bank, fill, params or None)
    return RandomOcclusion(occluder, degree=degree, p=1.0)


class PolicyOwner:
    """The occluder of a plug-in, built from its settings and rebuilt after unpickling.

    Pickling drops the built policy (an objects bank reopens in the worker instead of being
    copied). A subclass's ``__init__`` checks its own options, then calls :meth:`_configure`.
    """

    kind: KindSpec
    bank: str | None
    fill: Any
    kind_params: Mapping[str, Mapping[str, Any] | None] | None
    degree: Any
    channel_order: str
    seed: int | np.random.Generator | None

    def _configure(
        self,
        kind: KindSpec,
        bank: str | os.PathLike[str] | None,
        fill: Any,
        kind_params: Mapping[str, Mapping[str, Any] | None] | None,
        degree: Any,
        channel_order: str,
        seed: int | np.random.Generator | None,
    ) -> None:
        """Store the shared settings (checked by :func:`check_settings`) and build the policy."""
        listed = isinstance(kind, Sequence) and not isinstance(kind, str)
        self.kind = tuple(kind) if listed else kind  # type: ignore[arg-type]
        self.bank = None if bank is None else os.fspath(bank)
        self.fill = fill
        self.kind_params = kind_params
        self.channel_order = channel_order
        self.seed = seed
        self.degree = degree
        self._build()
        self.degree = self._policy.degree  # validated and normalised to (lo, hi)
        self._rng = ProcessRng(seed)

    def _build(self) -> None:
        # Only the policy's degree distribution is used; the plug-in draws its probability.
        self._policy = build_policy(
            self.kind, self.bank, self.fill, self.kind_params, self.degree, self.channel_order
        )

    @property
    def occluder(self) -> Any:
        """The occluder (an :class:`~occluders.Occluder` or :class:`~occluders.Mixture`)."""
        return self._policy.occluder

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_policy", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._build()


def torch_context() -> tuple[int, int, int | None]:
    """Return (DataLoader worker id, distributed rank, torch's initial seed) where torch is loaded.

    torch is never imported here: without it in ``sys.modules`` this is ``(0, rank, None)``.
    The rank is ``torch.distributed``'s where a process group is initialised, else the ``RANK``
    environment variable that launchers set (0 without it).
    """
    try:
        rank = int(os.environ.get("RANK", "0"))
    except ValueError:
        rank = 0
    torch = sys.modules.get("torch")
    if torch is None:
        return 0, rank, None
    data = sys.modules.get("torch.utils.data")
    info = None if data is None else data.get_worker_info()
    dist = sys.modules.get("torch.distributed")
    if dist is not None and dist.is_available() and dist.is_initialized():
        rank = int(dist.get_rank())
    return (0 if info is None else int(info.id)), max(rank, 0), int(torch.initial_seed())


class ProcessRng:
    """One numpy generator per process, made on first use (and again after a fork).

    Parameters
    ----------
    seed : int, numpy.random.Generator or None
        An int: each process's stream is ``SeedSequence(seed, spawn_key=(rank, worker))``, so
        every DataLoader worker and distributed rank draws its own, reproducibly. A Generator:
        used as it is, in every process it is copied to. None: torch's initial seed where torch
        is loaded (the DataLoader gives each worker its own, from ``torch.manual_seed`` and the
        trainer's seed), mixed with the rank; else fresh entropy from the OS.
    """

    def __init__(self, seed: int | np.random.Generator | None) -> None:
        self.seed = seed
        self._rng: np.random.Generator | None = (
            seed if isinstance(seed, np.random.Generator) else None
        )
        self._pid = os.getpid()

    def __call__(self) -> np.random.Generator:
        """Return this process's generator."""
        if isinstance(self.seed, np.random.Generator):
            return self.seed
        pid = os.getpid()
        if self._rng is None or self._pid != pid:
            worker, rank, torch_seed = torch_context()
            if self.seed is not None:
                sequence = np.random.SeedSequence(self.seed, spawn_key=(rank, worker))
            elif torch_seed is not None:
                # Each DataLoader worker has its own torch seed already (base seed + worker id).
                sequence = np.random.SeedSequence(torch_seed, spawn_key=(rank,))
            else:
                sequence = np.random.SeedSequence()
            self._rng, self._pid = np.random.default_rng(sequence), pid
        return self._rng

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if not isinstance(self.seed, np.random.Generator):
            state["_rng"] = None  # each process derives its own generator
        return state


__all__ = [
    "AIMED_KEY",
    "BOXES_KEY",
    "BOX_DEGREE_KEY",
    "CHANNEL_ORDERS",
    "CLIP_SEED_HIGH",
    "COCO_OCCLUDED",
    "DEGREE_KEY",
    "FLAGS_KEY",
    "OCCLUSION_MASK_KEY",
    "OUTPUT_KEYS",
    "PEOPLE",
    "TARGET_KEY",
    "KindSpec",
    "PastedRows",
    "PersonStep",
    "PolicyOwner",
    "ProcessRng",
    "aim_config",
    "aim_from_config",
    "build_policy",
    "check_aim",
    "check_kind",
    "check_people",
    "check_settings",
    "choose_people",
    "clip_boxes",
    "clip_keypoint_flags",
    "clip_occluder",
    "joint_neighbourhood",
    "lower_visibility",
    "occlude_clip_frames",
    "occlude_people",
    "occlude_people_rows",
    "occluder_config",
    "pair_regions",
    "pasted_rows",
    "person_keypoints",
    "split_regions",
    "torch_context",
]
