"""Occluders aimed at joints: shapes centred on chosen keypoints, and a joint's neighbourhood.

An :class:`Aim` names the joints to occlude (indices, joint names or groups of a skeleton), a
prior over them and a jitter. Given to an occluder's call with the person's keypoints, each
shape's centre becomes a joint drawn from the prior (independently per shape), moved by the
jitter: ``centre = joint + jitter * box height * N(0, I)``, clipped to the box. That is a
transformation of the kind's declared random numbers (its ``DRAWS`` columns ``"x"`` and ``"y"``,
the centre as a fraction of the box), so the controller, the fills and the degree are those of
the box: only where the shapes are changes.

:func:`joint_region` turns chosen joints into a region, the union of discs around them, so that
``region=`` measures the degree on a joint's neighbourhood ("cover the left knee 80%").
"""

from __future__ import annotations

import bisect
import itertools
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .occlusion import Box, clip_box
from .skeletons import SKELETONS, Skeleton

JointSpec = int | str | Sequence[int | str]
"""Joints to aim at: a joint index, a joint or group name, or a sequence of them."""

CENTRE_COLUMNS = ("x", "y")
"""The ``DRAWS`` columns an aim replaces: a shape's centre across and down the box, in [0, 1)."""

_BELOW_ONE = math.nextafter(1.0, 0.0)  # the largest uniform a kind's draws may hold


def _is_index(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _as_skeleton(skeleton: object) -> Skeleton | None:
    if skeleton is None or isinstance(skeleton, Skeleton):
        return skeleton
    if isinstance(skeleton, str) and skeleton in SKELETONS:
        return SKELETONS[skeleton]
    raise ValueError(
        f"skeleton must be one of {', '.join(map(repr, SKELETONS))}, an occluders.Skeleton or "
        f"None; got {skeleton!r}"
    )


def _user_names(names: object) -> dict[str, tuple[int, ...]]:
    """Check ``names=`` (name -> index or indices) and return it with tuples of indices."""
    if names is None:
        return {}
    if not isinstance(names, Mapping):
        raise TypeError(f"names must be a mapping of names to joint indices; got {names!r}")
    out = {}
    for key, value in names.items():
        if not isinstance(key, str):
            raise TypeError(f"names must map strings to joint indices; got the key {key!r}")
        values = (value,) if _is_index(value) else value
        if (
            isinstance(values, str)
            or not isinstance(values, Sequence)
            or not values
            or not all(_is_index(v) and v >= 0 for v in values)
        ):
            raise TypeError(
                f"names[{key!r}] must be a non-negative joint index or a non-empty sequence "
                f"of them; got {value!r}"
            )
        out[key] = tuple(sorted({int(v) for v in values}))
    return out


def _known_names(
    skeleton: Skeleton | None, names: dict[str, tuple[int, ...]]
) -> dict[str, tuple[int, ...]]:
    return {**(skeleton.names() if skeleton is not None else {}), **names}


def _unknown(name: str, skeleton: Skeleton | None, names: dict[str, tuple[int, ...]]) -> str:
    own = f"; names= gives {', '.join(names)}" if names else ""
    if skeleton is None:
        return (
            f"joints: unknown name {name!r}: with skeleton=None, joints are indices or names "
            f"given in names={own}"
        )
    return (
        f"joints: unknown joint or group name {name!r}; skeleton {skeleton.name!r} has the "
        f"groups {', '.join(skeleton.groups)} and the joints {', '.join(skeleton.joints)}{own}"
    )


def resolve_joints(
    joints: object, skeleton: Skeleton | None, names: dict[str, tuple[int, ...]]
) -> tuple[int, ...]:
    """Return the sorted, unique joint indices that ``joints`` names (see :class:`Aim`)."""
    items = (joints,) if isinstance(joints, str) or not isinstance(joints, Sequence) else joints
    if len(items) == 0:
        raise ValueError("joints must name at least one joint; got an empty sequence")
    known = _known_names(skeleton, names)
    out: set[int] = set()
    for item in items:
        if isinstance(item, numbers.Integral) and not isinstance(item, bool):
            if item < 0:
                raise ValueError(f"joints must be non-negative indices; got {item}")
            out.add(int(item))
        elif isinstance(item, str):
            if item not in known:
                raise ValueError(_unknown(item, skeleton, names))
            out.update(known[item])
        else:
            raise TypeError(
                f"joints must be joint indices, joint or group names, or a sequence of them; "
                f"got {item!r}"
            )
    return tuple(sorted(out))


def _check_weight(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"prior must hold numbers; got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"prior weights must be finite; got {value!r}")
    if v < 0:
        raise ValueError(f"prior weights must be non-negative; got {value!r}")
    return v


def _prior_weights(
    prior: object,
    indices: tuple[int, ...],
    joints: object,
    skeleton: Skeleton | None,
    names: dict[str, tuple[int, ...]],
) -> tuple[float, ...]:
    """Return the chosen joints' weights of ``prior``, normalised to sum 1."""
    if prior is None:
        raw = [1.0] * len(indices)
    elif isinstance(prior, Mapping):
        known = _known_names(skeleton, names)
        given: dict[int, float] = {}
        for key, value in prior.items():
            if _is_index(key):
                keys: tuple[int, ...] = (int(key),)
            elif isinstance(key, str) and key in known:
                keys = known[key]
            else:
                raise ValueError(f"prior: {_unknown(str(key), skeleton, names)}")
            outside = [k for k in keys if k not in indices]
            if outside:
                raise ValueError(
                    f"prior names {key!r}, which is not among the chosen joints {joints!r} "
                    f"(indices {', '.join(map(str, indices))})"
                )
            for k in keys:
                given[k] = _check_weight(value)
        missing = [i for i in indices if i not in given]
        if missing:
            raise ValueError(
                f"prior has no weight for the chosen joints {', '.join(map(str, missing))}; "
                f"give one for each of {', '.join(map(str, indices))}"
            )
        raw = [given[i] for i in indices]
    elif isinstance(prior, Sequence | np.ndarray) and not isinstance(prior, str):
        values = list(prior)
        if skeleton is not None:
            if len(values) != len(skeleton.joints):
                raise ValueError(
                    f"prior as a sequence holds one weight per joint of the skeleton "
                    f"({len(skeleton.joints)} for {skeleton.name!r}); got {len(values)}"
                )
        elif len(values) <= indices[-1]:
            raise ValueError(
                f"prior as a sequence holds one weight per joint index, at least "
                f"{indices[-1] + 1} for these joints; got {len(values)}"
            )
        checked = [_check_weight(v) for v in values]
        raw = [checked[i] for i in indices]
    else:
        raise TypeError(
            f"prior must be None (uniform), a sequence of one weight per joint, or a mapping "
            f"of joints to weights; got {prior!r}"
        )
    total = sum(raw)
    if not total > 0:
        raise ValueError(
            f"prior must give the chosen joints a positive total weight; got {prior!r}"
        )
    return tuple(v / total for v in raw)


class Aim:
    """Where to aim an occluder's shapes: chosen joints, a prior over them and a jitter.

    Pass it to any occluder's call with the person's keypoints,
    ``occluder(image, bbox, degree=0.3, rng=rng, aim=Aim("legs"), keypoints=kp)``: each shape
    is then centred on one of the chosen joints, drawn from ``prior`` independently per shape,
    plus the jitter. The degree is met as on the box (or on ``region=``); the result's
    :attr:`~occluders.Occlusion.aimed` names each shape's joint.

    Parameters
    ----------
    joints : int, str or sequence of int and str
        The joints to aim at: indices (rows of the keypoints), joint names (``"left_knee"``)
        or group names (``"head"``, ``"torso"``, ``"arms"``, ``"left_arm"``, ``"right_arm"``,
        ``"legs"``, ``"left_leg"``, ``"right_leg"``, ``"all"``) of ``skeleton`` or of
        ``names``. Their union is used.
    skeleton : {"coco", "h36m"}, Skeleton or None
        The names of the joints (:data:`~occluders.SKELETONS`). Default ``"coco"``. None:
        indices and ``names`` only.
    names : mapping of str to int or sequence of int, optional
        Names of one's own, e.g. ``{"feet": [15, 16]}``; they take precedence over the
        skeleton's.
    prior : sequence of float or mapping, optional
        Relative weight of each chosen joint: one number per joint of the skeleton, by index
        (e.g. measured occlusion frequencies; the other joints' weights are ignored), or a
        mapping from joint index or name to weight covering every chosen joint. Non-negative,
        with a positive sum over the chosen joints. Default: uniform over them.
    jitter : float
        Standard deviation of the shift of a shape's centre from its joint, in units of the
        box's height, along x and y independently (0: centred on the joint). Default 0.

    Attributes
    ----------
    indices : tuple of int
        The chosen joints, sorted.
    weights : tuple of float
        The prior of each of :attr:`indices`, summing to 1.

    Notes
    -----
    A shape's centre is ``joint + jitter * h * N(0, I)`` with ``h`` the (clipped) box's height,
    clipped to the box. The centre is where each kind places a shape's position: a circle's
    and a bar's centre, a rectangle's centre (pushed back inside the box where it would stick
    out, so it still covers the joint), an object segment's anchor (its deepest opaque pixel).
    Joints that are missing (visibility 0, a non-finite coordinate) or outside the box are never
    aimed at; the prior is renormalised over those left. Where no chosen joint is left, the
    shapes are placed over the box as without an aim, and the result's ``aimed`` is None.
    """

    __slots__ = ("_weight", "indices", "jitter", "joints", "names", "prior", "skeleton",
                 "weights")  # fmt: skip

    joints: JointSpec
    skeleton: Skeleton | None
    names: dict[str, tuple[int, ...]]
    prior: Any
    jitter: float
    indices: tuple[int, ...]
    weights: tuple[float, ...]
    _weight: dict[int, float]

    def __init__(
        self,
        joints: JointSpec,
        *,
        skeleton: str | Skeleton | None = "coco",
        names: Mapping[str, int | Sequence[int]] | None = None,
        prior: Sequence[float] | Mapping[int | str, float] | None = None,
        jitter: float = 0.0,
    ) -> None:
        skel = _as_skeleton(skeleton)
        own = _user_names(names)
        self.joints = joints
        self.skeleton = skel
        self.names = own
        self.indices = resolve_joints(joints, skel, own)
        self.weights = _prior_weights(prior, self.indices, joints, skel, own)
        self.prior = prior
        if isinstance(jitter, bool) or not isinstance(jitter, numbers.Real):
            raise TypeError(
                f"jitter must be a number (a fraction of the box height); got {jitter!r}"
            )
        if not (math.isfinite(jitter) and jitter >= 0):
            raise ValueError(f"jitter must be finite and non-negative; got {jitter!r}")
        self.jitter = float(jitter)
        self._weight = dict(zip(self.indices, self.weights, strict=True))

    def region(
        self,
        shape: tuple[int, ...],
        keypoints: np.ndarray | Sequence[Sequence[float]],
        bbox: Sequence[float] | np.ndarray | None = None,
        *,
        radius: float = 0.1,
    ) -> np.ndarray:
        """Return the chosen joints' neighbourhood: :func:`joint_region` of :attr:`indices`."""
        indices = list(self.indices)
        return joint_region(shape, keypoints, indices, bbox, radius=radius, skeleton=None)

    def __repr__(self) -> str:
        skel = None if self.skeleton is None else self.skeleton.name
        extra = "" if not self.names else f", names={self.names!r}"
        return (
            f"Aim(joints={self.joints!r}, skeleton={skel!r}{extra}, prior={self.prior!r}, "
            f"jitter={self.jitter!r})"
        )


def check_keypoints(keypoints: object) -> np.ndarray:
    """Return ``keypoints`` as a float64 (K, D) array, D >= 2 (never written to).

    Raises
    ------
    TypeError
        If they are not numbers.
    ValueError
        If their shape is not (K, 2) or (K, 3) (more columns are ignored).
    """
    try:
        kp = np.asarray(keypoints, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            f"keypoints must be numbers, (K, 2) or (K, 3) x, y[, visibility] in pixels; "
            f"got {type(keypoints).__name__}"
        ) from None
    if kp.ndim != 2 or kp.shape[1] < 2:
        raise ValueError(
            f"keypoints must have shape (K, 2) or (K, 3): x, y[, visibility] in pixels, one "
            f"row per joint; got {kp.shape}"
        )
    return kp


def _usable(kp: np.ndarray, indices: tuple[int, ...], box: Box) -> list[tuple[int, float, float]]:
    """Return ``(index, x, y)`` of the joints of ``indices`` labelled and inside ``box``."""
    if indices[-1] >= len(kp):
        bad = [i for i in indices if i >= len(kp)]
        raise ValueError(
            f"aim's joints go up to index {indices[-1]}, but the keypoints have {len(kp)} rows "
            f"(joints {', '.join(map(str, bad))} are missing from them)"
        )
    x0, y0, x1, y1 = box
    rows = kp.tolist()  # a few joints: Python floats beat numpy's per-call cost
    out = []
    for i in indices:
        row = rows[i]
        x, y = row[0], row[1]
        # NaN compares False, so an unlabelled coordinate is missing too.
        if x0 <= x < x1 and y0 <= y < y1 and (len(row) < 3 or row[2] > 0):
            out.append((i, x, y))
    return out


@dataclass(frozen=True, slots=True)
class Targets:
    """An aim resolved for one person: the joints left, where they are, the prior, the jitter.

    Attributes
    ----------
    indices : tuple of int
        The usable chosen joints.
    xy : tuple of (float, float)
        Their positions in pixels.
    cumulative : tuple of float
        The prior renormalised over them, cumulated (the last is 1).
    jitter : float
        Standard deviation of a centre's shift, in pixels.
    """

    indices: tuple[int, ...]
    xy: tuple[tuple[float, float], ...]
    cumulative: tuple[float, ...]
    jitter: float

    def place(
        self, draws: np.ndarray, columns: tuple[int, int], box: Box, rng: np.random.Generator
    ) -> tuple[np.ndarray, tuple[int, ...]]:
        """Return ``draws`` with each shape's centre on a drawn joint, and each shape's joint.

        ``columns`` are the centre's columns (across, down) of the ``(n, k)`` uniforms; the
        new values are ``(joint + jitter * N(0, I) - box origin) / box side``, clipped to
        [0, 1). ``draws`` is not modified. The joints are drawn first (``rng.random(n)``, one
        per shape, against the cumulated prior), then the jitter (``rng.standard_normal((n,
        2))``, if the jitter is not 0).
        """
        n = len(draws)
        cumulative, last = self.cumulative, len(self.indices) - 1
        picks = [min(bisect.bisect_right(cumulative, u), last) for u in rng.random(n).tolist()]
        x0, y0, x1, y1 = box
        bw, bh = x1 - x0, y1 - y0
        xs = [self.xy[k][0] - x0 for k in picks]
        ys = [self.xy[k][1] - y0 for k in picks]
        if self.jitter > 0:
            shift = (self.jitter * rng.standard_normal((n, 2))).tolist()
            xs = [x + d[0] for x, d in zip(xs, shift, strict=True)]
            ys = [y + d[1] for y, d in zip(ys, shift, strict=True)]
        out = np.array(draws, np.float64, copy=True)
        out[:, columns[0]] = [min(max(x / bw, 0.0), _BELOW_ONE) for x in xs]
        out[:, columns[1]] = [min(max(y / bh, 0.0), _BELOW_ONE) for y in ys]
        return out, tuple(self.indices[k] for k in picks)


def targets(aim: object, keypoints: object, box: Box) -> Targets | None:
    """Resolve ``aim`` on one person's ``keypoints`` in ``box``; None where no joint is left.

    Raises
    ------
    TypeError
        If ``aim`` is not an :class:`Aim`, or ``keypoints`` are missing or not numbers.
    ValueError
        If the keypoints' shape is not (K, 2) or (K, 3), or they have fewer rows than the
        aim's joints need.
    """
    if not isinstance(aim, Aim):
        raise TypeError(f"aim must be an occluders.Aim or None; got {aim!r}")
    if keypoints is None:
        raise TypeError(
            "aim= needs the person's keypoints: pass keypoints=, a (K, 2) or (K, 3) array "
            "x, y[, visibility] in pixels"
        )
    usable = _usable(check_keypoints(keypoints), aim.indices, box)
    weight = aim._weight
    w = [weight[i] for i, _, _ in usable]
    total = sum(w)
    if not total > 0:  # no joint left, or those left all have weight 0
        return None
    cumulative = [c / total for c in itertools.accumulate(w)]
    cumulative[-1] = 1.0
    return Targets(
        tuple(i for i, _, _ in usable),
        tuple((x, y) for _, x, y in usable),
        tuple(cumulative),
        aim.jitter * (box[3] - box[1]),
    )


def check_joint_radius(joint_radius: object, aim: object, region: object = None) -> float | None:
    """Check a call's ``joint_radius`` (the degree on the aimed joints' neighbourhood).

    Returns it as a float, or None. ``aim`` must be given with it, and ``region`` not: both
    say what the degree counts.

    Raises
    ------
    TypeError
        If ``joint_radius`` is not a number or None.
    ValueError
        If it is not positive and finite, or is given without ``aim`` or with ``region``.
    """
    if joint_radius is None:
        return None
    if isinstance(joint_radius, bool) or not isinstance(joint_radius, numbers.Real):
        raise TypeError(
            f"joint_radius must be a number (a fraction of the box height) or None; "
            f"got {joint_radius!r}"
        )
    if not 0 < float(joint_radius) < math.inf:
        raise ValueError(
            f"joint_radius must be a positive finite fraction of the box height, or None; "
            f"got {joint_radius!r}"
        )
    if aim is None:
        raise ValueError("joint_radius measures the degree on the aim's joints: give aim too")
    if region is not None:
        raise ValueError(
            "joint_radius and region both say what the degree counts (the joints' "
            "neighbourhood, or the region): give one of them"
        )
    return float(joint_radius)


def joint_region(
    shape: tuple[int, ...],
    keypoints: np.ndarray | Sequence[Sequence[float]],
    joints: JointSpec,
    bbox: Sequence[float] | np.ndarray | None = None,
    *,
    radius: float = 0.1,
    skeleton: str | Skeleton | None = "coco",
    names: Mapping[str, int | Sequence[int]] | None = None,
) -> np.ndarray:
    """Return the neighbourhood of joints as a region: discs around them, clipped to the box.

    Given to a call as ``region=``, the degree is measured on it: ``degree=0.8`` with this
    region of the left knee covers 80% of the knee's neighbourhood.

    Parameters
    ----------
    shape : tuple of int
        The image's shape; only ``(H, W)`` is used.
    keypoints : array_like
        (K, 2) or (K, 3): x, y[, visibility] in pixels, one row per joint.
    joints : int, str or sequence of int and str
        The joints, as :class:`Aim` takes them.
    bbox : sequence of 4 numbers, optional
        The person box ``(x0, y0, x1, y1)``, exclusive ends, clipped to the image. Default:
        the whole image.
    radius : float
        The discs' radius in units of the (clipped) box's height. Default 0.1.
    skeleton, names
        The names of ``joints``, as for :class:`Aim`.

    Returns
    -------
    numpy.ndarray
        Bool (H, W): True at the pixels of the box whose centre ``(i + 1/2, j + 1/2)`` lies
        within ``radius * box height`` of a chosen joint, and at each joint's own pixel.
        Joints that are missing (visibility 0, non-finite) or outside the box have no disc.

    Raises
    ------
    ValueError
        If ``radius`` is not positive and finite, or none of the joints is labelled inside
        the box (the region would be empty); as :class:`Aim` for bad ``joints``.
    """
    if isinstance(radius, bool) or not isinstance(radius, numbers.Real):
        raise TypeError(f"radius must be a number (a fraction of the box height); got {radius!r}")
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be positive and finite; got {radius!r}")
    skel = _as_skeleton(skeleton)
    indices = resolve_joints(joints, skel, _user_names(names))
    box = clip_box(bbox, shape)
    kp = check_keypoints(keypoints)
    usable = _usable(kp, indices, box)
    if len(usable) == 0:
        raise ValueError(
            f"keypoints: none of the joints ({', '.join(map(str, indices))}) is labelled "
            f"inside the box {box}, so their neighbourhood is empty"
        )
    x0, y0, x1, y1 = box
    r = float(radius) * (y1 - y0)
    region = np.zeros(tuple(shape[:2]), np.bool_)
    for _, x, y in usable:
        # The disc's bounding rows and columns, within the box.
        c0, c1 = max(math.floor(x - r), x0), min(math.ceil(x + r) + 1, x1)
        r0, r1 = max(math.floor(y - r), y0), min(math.ceil(y + r) + 1, y1)
        dx = np.arange(c0, c1) + 0.5 - x
        dy = np.arange(r0, r1)[:, None] + 0.5 - y
        region[r0:r1, c0:c1] |= dx * dx + dy * dy <= r * r
        region[math.floor(y), math.floor(x)] = True
    return region
