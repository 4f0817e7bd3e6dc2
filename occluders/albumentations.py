"""The albumentations plug-in: :class:`Occlude`, a ``DualTransform`` for albumentations.

Two distributions install that module, and ``Occlude`` works with either (tested with
albumentations 2.0.8 and AlbumentationsX 2.5.x): albumentations 2.0.8 (MIT), the default, is
installed by ``pip install "occluders[albumentations]"``; AlbumentationsX (AGPL-3.0), its
maintained successor, by ``pip install "occluders[albumentationsx]"``, or kept as you installed
it. occluders itself never requires AlbumentationsX.

``Occlude`` occludes a requested *degree* of the person box (the fraction of its pixels) with one
of the library's kinds, leaves every geometric target where it is, lowers the visibility label of
the keypoints it covers, and can return the occlusion mask. Import this module before
``albumentations.load`` / ``from_dict`` so that the name ``occluders.albumentations.Occlude``
is registered::

    import albumentations as A
    import occluders.albumentations  # registers Occlude for A.load / A.from_dict

Conventions (albumentations' own, summarised):

* Inside ``A.Compose(bbox_params=...)`` albumentations hands every transform the boxes in its
  internal format: ``x_min, y_min, x_max, y_max`` normalised to [0, 1], whatever the declared
  format (``BboxParams(format=...)`` in albumentations, ``coord_format=`` in AlbumentationsX;
  given positionally, ``A.BboxParams("pascal_voc")`` works with both) says. Called on its own
  (outside ``A.Compose``) a transform gets the boxes exactly as passed, and albumentations'
  convention for that case is the same normalised format; ``Occlude`` rejects a standalone box
  outside [0, 1] instead of misreading pixels.
* Keypoints reach a transform as ``x, y, z, angle, scale`` in pixels, then any extra columns,
  then one column per label field of ``keypoint_params``.
"""

from __future__ import annotations

import math
import numbers
import os
import threading
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .adapters import (
    COCO_OCCLUDED,
    OCCLUSION_MASK_KEY,
    KindSpec,
    PastedRows,
    PersonStep,
    aim_config,
    check_aim,
    check_kind,
    check_people,
    choose_people,
    clip_boxes,
    clip_keypoint_flags,
    clip_occluder,
    joint_neighbourhood,
    lower_visibility,
    occlude_clip_frames,
    occlude_people,
    occlude_people_rows,
    occluder_config,
    pair_regions,
    person_keypoints,
    split_regions,
)
from .core.aim import Aim
from .core.fill import Fill, FillSpec, parse_fill
from .core.occluder import Occluding
from .core.occlusion import (
    Box,
    Occlusion,
    check_image,
    clip_box,
    empty_occlusion,
    keypoints_occluded,
)
from .core.params import check_fits
from .core.policy import RandomOcclusion, build_occluder

_INSTALL_HINT = (
    "install one of the two distributions of the albumentations module: "
    "pip install 'occluders[albumentations]' (albumentations 2.0.8, MIT; the default) or "
    "pip install 'occluders[albumentationsx]' (AlbumentationsX 2.5, AGPL-3.0, needs torch)"
)

try:
    from albumentations.core.transforms_interface import (
        BaseTransformInitSchema,
        BasicTransform,
        DualTransform,
    )
    from albumentations.core.type_definitions import ALL_TARGETS
except ModuleNotFoundError as e:  # without either distribution
    if e.name != "albumentations":
        raise  # e.g. AlbumentationsX without torch, which explains that itself
    raise ModuleNotFoundError(
        f"occluders.albumentations needs albumentations, which is not installed; {_INSTALL_HINT}",
        name=e.name,
    ) from e

ALBUMENTATIONSX = hasattr(BasicTransform, "sample_parameters")
"""True when the installed ``albumentations`` module is AlbumentationsX's (2.5.x).

AlbumentationsX samples through ``sample_parameters(params, data, targets, sampling)`` and keeps
each call's parameters out of the transform; albumentations 2.0.8 samples through
``get_params`` / ``get_params_dependent_on_data`` and stores them on it. ``Occlude`` branches on
this flag only where the two differ.
"""

if ALBUMENTATIONSX:
    from albumentations.core.transform_params import SampledParams

_UNSET: Any = object()  # the default of a deprecated argument: tells "not given" from None

_STANDARD_KEYS = frozenset(
    {
        "image",
        "images",
        "mask",
        "masks",
        "mask3d",
        "masks3d",
        "bboxes",
        "keypoints",
        "volume",
        "volumes",
        "labels",
        "applied_transforms",
        OCCLUSION_MASK_KEY,
    }
)

# A standalone box may exceed [0, 1] by float rounding (e.g. 1.0000001 after a division).
_NORMALISED_SLACK = 1e-3


def _serialisable_fill(fill: Any) -> Any:
    """``fill`` as ``A.to_dict`` can save it: a list as a tuple, a library Fill as its spec.

    A fill object whose spec does not parse back to its own class (one's own Fill subclass) is
    kept as the object: it works, but a saved pipeline cannot hold it.
    """
    if isinstance(fill, list):
        return tuple(fill)
    if isinstance(fill, Fill):
        spec = fill.spec
        try:
            same = type(parse_fill(spec)) is type(fill)
        except (TypeError, ValueError):
            same = False
        return spec if same else fill
    return fill


class Occlude(DualTransform):
    """Occlude a degree of the person box: the library's occluders as an albumentations transform.

    With probability ``p``, a target degree is drawn from ``degree`` and that fraction of the
    person box's pixels is covered by the chosen kind (the achieved degree is exact up to the
    kind's tolerance). Geometric targets keep their positions: bboxes, keypoints and masks are
    returned unchanged, except that

    * keypoints covered by the occlusion are marked "labelled, not visible" in the keypoint label
      field named ``visibility``: COCO's 1 in a 0/1/2 field (``min(v, 1)``, so an unlabelled 0
      stays 0), False in a boolean field (nothing is deleted, whatever ``remove_invisible``
      says);
    * masks are painted with ``fill_mask`` under the occlusion if it is not None;
    * with ``return_mask=True`` the call's output holds the occlusion mask under
      ``"occlusion_mask"`` (uint8 (H, W), 1 where occluded; all zero when not applied).

    Parameters
    ----------
    kind : str, list of str or occluder
        ``"circles"``, ``"rectangle"``, ``"rectangles"``, ``"bars"``, ``"objects"`` (needs
        ``bank``), ``"mixture"`` (the geometric kinds, and objects when ``bank`` is given, one
        drawn uniformly per image), any user-registered kind, or a list of names to mix.
        Or an occluder object, used as it is, e.g. ``Occlude(occ.Circles(count=(2, 4)))`` or
        ``Occlude(occ.Mixture([occ.Bars(), occ.Objects(bank)]))``: it carries its own
        parameters, so ``bank``, ``kind_params`` and ``fill`` are refused with it (a
        ``ValueError``). ``A.to_dict`` saves an object as its kind names and ``kind_params``
        (:func:`occluders.adapters.occluder_config`); one with no such form (a weighted
        mixture, a kind of one's own that is not registered) makes ``A.to_dict`` raise a
        ``ValueError``. Default ``"mixture"``.
    degree : float or (float, float)
        Target degree of occlusion in [0, 1], or a range drawn uniformly. Default (0.0, 0.7),
        the range of Sárándi et al. (2018).
    p : float
        Probability of applying the transform. Default 0.5.
    bank : str or path, optional
        Segment bank directory for the ``objects`` kind; stored as a path string, so the
        transform serializes.
    fill : str, number, sequence of numbers, dict or Fill
        What the geometric kinds paint: a name (``"black"``, ``"white"``, ``"mean"``,
        ``"box_mean"``, ``"random"``, ``"random_per_shape"``, ``"noise"``, ``"gaussian"``,
        ``"blur"``), values in the image's units, or a fill object such as
        ``occluders.Normalized(0)``; see :mod:`occluders.core.fill`. The library's fill
        objects
        are stored as their dict form (:attr:`occluders.core.fill.Fill.spec`), so the transform
        serializes. Default ``"black"``, which is the same for every dtype.
    bbox_key : str or None
        Where the person box comes from. ``"bboxes"`` (default): the first box of the
        ``bboxes`` target, in whatever format ``bbox_params`` declares (albumentations converts
        it); any other name: a pixel box ``(x0, y0, x1, y1)``, ``x1``, ``y1`` exclusive, passed
        under that keyword in the call, e.g. ``Occlude(bbox_key="person_box")`` and
        ``pipeline(image=im, person_box=(10, 5, 90, 200))`` (it is not moved by earlier
        geometric transforms). No box, an empty ``bboxes``, or ``None`` means the whole image.
    visibility : str or None
        Name of the keypoint label field (in ``KeypointParams(label_fields=[...])``) that holds
        visibility. Called standalone, a keyword of that name in the call (one number per
        keypoint) is updated instead. Default ``"visibility"``; None turns this off. Keypoints
        whose label fields do not include this name cannot be flagged: the transform warns
        (``UserWarning``) the first time it sees them, naming this field and those declared.
    occluded_value : float, optional
        Visibility given to occluded keypoints; a keypoint's value only ever decreases
        (``min(v, occluded_value)``). Default None: COCO's convention, 1 ("labelled, not
        visible") for numeric fields and False for boolean ones, so that a COCO-style loss
        (which weights joints by ``v > 0``) keeps training on the joints the occlusion hides.
        0 removes occluded joints from such a loss.
    return_mask : bool
        Add ``"occlusion_mask"`` to the output. Declare
        ``additional_targets={"occlusion_mask": "mask"}`` in ``A.Compose`` so that later
        geometric transforms move it with the image. Default False.
    fill_mask : float, optional
        Value painted into ``mask``/``masks`` under the occlusion. Default None: masks are not
        changed (amodal masks).
    kind_params : dict, optional
        Extra constructor arguments per kind, e.g. ``{"circles": {"count": [2, 4]}}``.
    people : {"first", "random", "all"}
        Which boxes of ``bboxes`` are people to occlude: the first (default), one drawn
        uniformly, or every box, each to its own degree drawn from ``degree``. Boxes are
        occluded in turn; circles and bars reach beyond their box, so where people are near
        each other one person's occluder can add to another's degree. A box passed under
        another keyword is one person.
    region : str or None
        Where each person's *region* comes from, a mask of the person whose pixels the degree
        counts instead of the box's (``mask[region].mean()``; see "The degree of a region" in
        the concepts). ``"mask"``: the call's ``mask`` target is one person's region (the
        first box's). ``"masks"``: the ``masks`` target holds one instance mask per person,
        in the order of the ``bboxes`` rows (as many masks as rows); ``people`` picks which
        are occluded, each on its own region. Any other name: a keyword of the call holding
        one (H, W) region or (N, H, W) regions, one per box (declare it
        ``additional_targets={name: "mask"}`` in ``A.Compose`` for earlier geometric
        transforms to move it). A region is bool or 0/1 integers, may have a trailing axis of
        1, and must lie inside its person's box (else a ``ValueError`` naming ``region``);
        without boxes, each region is a person, its bounding box placing the shapes. A person
        whose region is empty (cropped away) is not occluded. Default None: the degree of the
        box.
    aim : occluders.Aim, dict or None
        Centre each occluded person's shapes on chosen joints of that person's keypoints (see
        :class:`~occluders.Aim`), the degree met as on the box. The ``keypoints`` target holds
        K rows per person, the people one after another in the order of the ``bboxes`` rows
        (all rows are the one person's with a single box, a box under ``bbox_key`` or the
        whole image); ``x, y`` in pixels, and the ``visibility`` label field (or the keyword
        of that name in a standalone call), if there is one, says which joints are labelled:
        0 (or False) is never aimed at. A person none of whose chosen joints is labelled
        inside its box is occluded over the box, as the occluders do. Without keypoints the
        call raises a ``TypeError``; keypoints that do not split evenly among the boxes, or
        have fewer rows per person than the aim's joints need, a ``ValueError``. Keep
        ``KeypointParams(remove_invisible=False)`` so that no row is dropped. A dict is the
        form ``A.to_dict`` saves (:func:`occluders.adapters.aim_config`). Default None.
    joint_radius : float or None
        With ``aim``: measure each person's degree on its aimed joints' neighbourhood, discs of
        this radius in units of the box's height around the chosen joints (:meth:`Aim.region
        <occluders.Aim.region>`), instead of on the box, e.g. ``degree=0.8`` covers 80% of the
        knee's neighbourhood. A person none of whose chosen joints is labelled inside its box
        has no neighbourhood and is not occluded. Excludes ``region``. Default None.
    add_people : bool
        Append the people that :class:`~occluders.People` pastes (the ``"people"`` kind, alone
        or drawn by a mixture) to the call's targets, so that they become annotations of their
        own. Default False: the targets keep their rows. With True, each pasted person that
        covers a pixel of the image adds, after the existing rows, in depth order (back to
        front: the people pasted over the first occluded person, then those over the next; each
        in front of the rows before it, all in front of the call's own people):

        * one row of ``bboxes``: its tight box, in the pipeline's format (albumentations
          converts it), its label fields filled as ``people_label`` says;
        * K rows of ``keypoints``, the people's skeleton's (COCO's 17 for a COCO people bank),
          in the layout ``aim`` reads: K rows per person, the people one after another. ``x, y``
          in pixels; the ``visibility`` label field (or the keyword of that name in a standalone
          call) gets the pasted person's COCO ``v`` (a boolean field ``v == 2``): 2 where its
          pixel shows the person, 1 where it is hidden, under a person or shape drawn after it,
          or off its pixels, 0 where unlabelled (written ``0, 0``) or outside the image; the
          other label fields as ``people_label`` says, extra columns 0. Declare
          ``KeypointParams(remove_invisible=False)`` (else albumentations drops the hidden
          rows and the layout with them), and visibility among its ``label_fields``;
        * with ``people_masks``, one mask of ``masks``: the person's pixels (amodal), 1 in the
          masks' dtype.

        The call's keypoints must hold K rows per person (a multiple of K), else a
        ``ValueError`` naming ``add_people``; an empty ``bboxes`` or ``keypoints`` that has
        label fields cannot take rows (a ``ValueError``). Steps of other kinds add no rows.
        ``get_applied_params()["occlusion_pasted"]`` holds the rows'
        :class:`~occluders.adapters.PastedRows`, each occlusion of ``"occlusions"`` its
        ``pasted`` people.
    people_label : str, number or None
        With ``add_people``: the value of every label field of the appended ``bboxes`` rows,
        and of every keypoint label field but ``visibility`` (a string is encoded by
        albumentations as a new class, a number must fit a numeric field's dtype). Default
        None: a row copies the label fields of the occluded person's row (its ``bboxes`` row;
        for keypoints, its row of the same joint), which needs such a row: with a box under
        another key, or without boxes, a pipeline with label fields must give a value.
    people_masks : bool
        With ``add_people``: append each pasted person's mask to the ``masks`` target (a call
        without ``masks`` is left so). AlbumentationsX's ``strict_instance_invariant`` (and its
        ``instance_binding``) expects as many masks as boxes: set it there. Default False.
    clip : bool
        Occlude the ``images`` target, ``(T, H, W[, C])`` frames, as one clip
        (:class:`occluders.ClipOccluder`): the shapes are drawn once and move through the
        frames by ``motion``, and frame ``t`` meets its degree (drawn once per clip) in its own
        box, row ``t`` of ``bboxes`` (T rows; one row, or a box under ``bbox_key``, is every
        frame's box; none, the whole frame; another number of rows is a ``ValueError`` naming
        ``bboxes``). ``keypoints`` then hold K rows per frame, the frames one after another,
        each frame's flagged on its own mask. ``get_applied_params()`` adds
        ``"occlusion_masks"`` (bool (T, H, W)), ``"occlusion_degrees"`` ((T,)) and
        ``"occlusion_clip"`` (the :class:`~occluders.ClipOcclusion`); ``"occluder_seed"`` is
        the clip's seed (``ClipOccluder(...)(images, boxes, degree=degree,
        rng=occluder_seed)`` gives the same clip); with ``return_mask``, ``"occlusion_mask"``
        is uint8 (T, H, W). A call without ``images`` (or with ``image``) is a ``ValueError``;
        ``people``, ``region``, ``aim``, ``add_people`` and ``fill_mask`` are refused with it.
        Default False: every frame of ``images`` gets the first frame's occlusion.
    motion : str or None
        With ``clip``: ``"static"``, ``"drift"`` (the default with ``clip``), ``"enter"``,
        ``"pass"`` or ``"follow"`` (see :mod:`occluders.video`).
    speed : float, (float, float) or None
        With ``clip``: speed bounds in pixels per frame, drawn per clip. Default (1, 4).
    bbox : str or None
        Deprecated spelling of ``bbox_key`` (it names a key); it warns with a
        ``DeprecationWarning`` and goes in 0.3.0.

    Notes
    -----
    Targets: image, mask, bboxes, keypoints, volume, mask3d

    Image types: uint8, uint16, float32, float64

    All randomness comes from the transform's own generators (``random_generator``), so
    ``A.Compose(seed=...)`` and ``set_random_seed`` make it reproducible. The parameters of the
    last call are in ``get_applied_params()``: ``"occlusion"`` (an
    :class:`~occluders.Occlusion` with the mask, achieved ``degree``, ``box`` and ``kind``;
    with ``region``, ``degree`` is the region's, ``box_degree`` the box's and ``region`` the
    region; with ``aim``, ``aimed`` names the joint of each shape)
    and ``"keypoints_occluded"`` (a bool per keypoint, or None). With several people,
    ``"occlusions"`` holds one :class:`~occluders.Occlusion` per occluded box (its box, target,
    kind, and the degree of the call's whole mask in that box); ``"occlusion"`` is the first of
    them that occluded anything, its image and mask those of the whole call.

    Works with albumentations 2.0.8 and AlbumentationsX 2.5 (see :data:`ALBUMENTATIONSX`); give
    ``BboxParams`` / ``KeypointParams`` their format positionally to run on both. Under
    AlbumentationsX, ``get_applied_params()`` is this thread's last call's, inside ``A.Compose``
    too, and an occlusion mask added inside ``A.Compose`` carries the channel axis that
    AlbumentationsX gives masks there, dropped again on the way out.

    Examples
    --------
    >>> import numpy as np, albumentations as A
    >>> from occluders.albumentations import Occlude
    >>> pipeline = A.Compose(
    ...     [Occlude(kind="circles", degree=0.3, p=1.0)],
    ...     bbox_params=A.BboxParams("pascal_voc"),
    ...     seed=0,
    ... )
    >>> out = pipeline(image=np.full((100, 80, 3), 200, np.uint8), bboxes=[(10, 10, 70, 90)])
    >>> round(pipeline.transforms[0].get_applied_params()["occlusion"].degree, 2)
    0.3
    """

    _targets = ALL_TARGETS

    class InitSchema(BaseTransformInitSchema):
        """Types of every init argument (albumentations validates and coerces with it)."""

        kind: str | tuple[str, ...] | Occluding
        degree: float | tuple[float, float]
        bank: str | Path | None
        fill: Any  # a name, numbers, a dict or a Fill: checked by occluders.core.fill.parse_fill
        bbox_key: str | None
        bbox: Any  # deprecated: bbox_key
        visibility: str | None
        occluded_value: float | None
        return_mask: bool
        fill_mask: float | None
        kind_params: dict[str, dict[str, Any]] | None
        people: Literal["first", "random", "all"]
        region: str | None
        aim: Any  # an occluders.Aim or its dict form: checked by occluders.adapters.check_aim
        joint_radius: Any  # checked by occluders.adapters.check_aim
        add_people: Any  # a bool, checked in __init__ (a schema bool would take "yes")
        people_label: Any  # checked in __init__
        people_masks: Any  # a bool, checked in __init__
        clip: Any  # a bool, checked in __init__
        motion: Any  # checked by occluders.ClipOccluder
        speed: Any  # checked by occluders.ClipOccluder

    def __init__(
        self,
        kind: KindSpec = "mixture",
        degree: float | tuple[float, float] = (0.0, 0.7),
        p: float = 0.5,
        bank: str | os.PathLike[str] | None = None,
        fill: FillSpec | Fill = "black",
        bbox_key: str | None = "bboxes",
        *,
        visibility: str | None = "visibility",
        occluded_value: float | None = None,
        return_mask: bool = False,
        fill_mask: float | None = None,
        kind_params: dict[str, dict[str, Any]] | None = None,
        people: str = "first",
        region: str | None = None,
        aim: Aim | Mapping[str, Any] | None = None,
        joint_radius: float | None = None,
        add_people: bool = False,
        people_label: str | float | None = None,
        people_masks: bool = False,
        clip: bool = False,
        motion: str | None = None,
        speed: float | tuple[float, float] | None = None,
        bbox: Any = _UNSET,
    ) -> None:
        if bbox is not _UNSET:
            warnings.warn(
                "Occlude(bbox=...) is deprecated: it names a key, so it is spelled "
                "Occlude(bbox_key=...) now (bbox= goes in 0.3.0)",
                DeprecationWarning,
                stacklevel=3,  # the caller, past albumentations' validating __init__ wrapper
            )
            if bbox_key != "bboxes":
                raise ValueError(
                    f"pass bbox_key only (bbox is its deprecated spelling); got bbox={bbox!r} "
                    f"and bbox_key={bbox_key!r}"
                )
            bbox_key = bbox
        for name, key in (("bbox_key", bbox_key), ("visibility", visibility)):
            # bbox_key="bboxes" reads the person box from albumentations' own boxes
            if key is not None and key in _STANDARD_KEYS and (name, key) != ("bbox_key", "bboxes"):
                raise ValueError(
                    f"{name}={key!r} is a standard albumentations target; choose another name"
                )
        if visibility is not None and visibility == bbox_key:
            raise ValueError(
                f"bbox_key and visibility must be different names; both are {bbox_key!r}"
            )
        _check_region_key(region, bbox_key, visibility)
        _check_people_rows(add_people, people_label, people_masks)
        _check_clip_options(
            clip, motion, speed, people=people, region=region, aim=aim, add_people=add_people,
            fill_mask=fill_mask,
        )  # fmt: skip
        check_kind(kind, bank=bank, kind_params=kind_params, fill=fill)
        # Every init argument is stored under its own name: albumentations serializes them so.
        self.kind = kind
        self.bank = None if bank is None else os.fspath(bank)
        self.fill = _serialisable_fill(fill)
        self.bbox_key = bbox_key
        self.visibility = visibility
        self.occluded_value = None if occluded_value is None else float(occluded_value)
        self.return_mask = return_mask
        self.fill_mask = fill_mask
        self.kind_params = kind_params
        self.people = check_people(people)
        self.region = region
        self.add_people = add_people
        self.people_label = people_label
        self.people_masks = people_masks
        self.clip = clip
        self.motion: str | None = (motion or "drift") if clip else None
        self.speed: Any = ((1.0, 4.0) if speed is None else speed) if clip else None
        self._warned_visibility = False
        self._last_call = threading.local()  # AlbumentationsX: this thread's applied params
        self.degree: Any = degree
        self._build()
        self.degree = self._policy.degree  # validated and normalised to (lo, hi)
        self.aim, self.joint_radius = check_aim(
            aim, joint_radius, self._policy.occluder, region=region
        )
        # The base class builds the target table from ``targets``, which needs the names above.
        super().__init__(p=p)

    def _build(self) -> None:
        if isinstance(self.kind, Occluding):
            occluder: Occluding = self.kind
        else:
            occluder = build_occluder(self.kind, self.bank, self.fill, self.kind_params)
        # Only the policy's degree distribution is used; albumentations applies ``p`` itself.
        self._policy = RandomOcclusion(occluder, degree=self.degree, p=1.0)
        self._clipper = None
        if getattr(self, "clip", False):
            self._clipper = clip_occluder(occluder, self.motion, self.speed)
            self.speed = self._clipper.speed  # validated and normalised to (lo, hi)

    @property
    def bbox(self) -> str | None:
        """Deprecated spelling of :attr:`bbox_key` (it warns; goes in 0.3.0)."""
        warnings.warn(
            "Occlude.bbox is deprecated: it names a key, so it is spelled Occlude.bbox_key now "
            "(bbox goes in 0.3.0)",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.bbox_key

    def get_transform_init_args(self) -> dict[str, Any]:
        """Return the init arguments ``A.to_dict`` saves: an occluder object as its names.

        Raises
        ------
        ValueError
            For an occluder object with no name form (see
            :func:`occluders.adapters.occluder_config`).
        """
        names = [n for n in self.get_transform_init_args_names() if n != "bbox"]
        args = {n: getattr(self, n) for n in names if hasattr(self, n)}
        # albumentations leaves empty containers out (its own rule, kept here).
        args = {
            k: v
            for k, v in args.items()
            if not (isinstance(v, list | dict | tuple | set) and not v)
        }
        args.pop("seed", None)
        if self.aim is not None:
            args["aim"] = aim_config(self.aim)
        if isinstance(self.kind, Occluding):
            config = occluder_config(self.kind)
            args["kind"] = config["kind"]
            args["bank"] = config["bank"]
            args["kind_params"] = config["kind_params"]
        return args

    def __repr__(self) -> str:
        if not isinstance(self.kind, Occluding):
            return super().__repr__()
        # An occluder object is shown as it is (it may have no name form to save).
        args = {"p": self.p, "kind": self.kind}
        for name in self.get_transform_init_args_names():
            if name not in ("bbox", "kind", "bank", "kind_params", "p", "strict", "seed"):
                args[name] = getattr(self, name)
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in args.items())})"

    # -- albumentations plumbing -------------------------------------------------------------

    @classmethod
    def get_class_fullname(cls) -> str:
        """Return the stable registry name used by ``A.to_dict`` / ``A.from_dict``."""
        return "occluders.albumentations.Occlude"

    @property
    def targets(self) -> dict[str, Callable[..., Any]]:
        """Map each target key to its handler (the standard ones, the mask and visibility)."""
        targets = dict(super().targets)
        targets[OCCLUSION_MASK_KEY] = self.apply_to_occlusion_mask
        if self.visibility is not None:
            targets[self.visibility] = self.apply_to_visibility
        return targets

    def _set_keys(self) -> None:
        super()._set_keys()
        for key in (self.bbox_key, getattr(self, "region", None)):
            if key is not None and key not in _STANDARD_KEYS:
                # Accepted by A.Compose(strict=True), passed through unchanged.
                self._available_keys.add(key)

    def add_targets(self, additional_targets: dict[str, str]) -> None:
        """Add targets, except the keys this transform handles itself (e.g. the mask)."""
        own = {OCCLUSION_MASK_KEY, self.visibility}
        super().add_targets({k: v for k, v in additional_targets.items() if k not in own})

    def __getstate__(self) -> dict[str, Any]:
        # Rebuilt on unpickling: an objects bank reopens in the worker instead of being copied.
        parent = getattr(super(), "__getstate__", None)
        state = dict(parent() if ALBUMENTATIONSX and parent is not None else self.__dict__)
        state.pop("_policy", None)
        state.pop("_clipper", None)
        state.pop("_last_call", None)
        if not ALBUMENTATIONSX:
            state["params"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        if ALBUMENTATIONSX:
            super().__setstate__(state)  # AlbumentationsX restores its per-call machinery
        else:
            self.__dict__.update(state)
        self.__dict__.setdefault("aim", None)  # pickled by a version without aiming
        self.__dict__.setdefault("joint_radius", None)
        self.__dict__.setdefault("add_people", False)  # pickled by a version without it
        self.__dict__.setdefault("people_label", None)
        self.__dict__.setdefault("people_masks", False)
        self.__dict__.setdefault("clip", False)  # pickled by a version without clips
        self.__dict__.setdefault("motion", None)
        self.__dict__.setdefault("speed", None)
        self._last_call = threading.local()
        self._build()

    def _with_occlusion_mask(self, out: dict[str, Any]) -> dict[str, Any]:
        """Add an all-zero occlusion mask to the output of a call that did not occlude.

        A call that occludes adds its mask in :meth:`apply_with_params`; a skipped one (``p``,
        or a replay of a call that skipped it) never reaches it.
        """
        if self.return_mask and OCCLUSION_MASK_KEY not in out:
            images = out.get("images") if self.clip else None
            shape = np.shape(images)[:3] if images is not None else None
            empty = np.zeros(shape or _reference_image(out).shape[:2], np.uint8)
            out[OCCLUSION_MASK_KEY] = _new_pipeline_mask(empty)
        return out

    def apply_with_params(self, params: Any, *args: Any, **kwargs: Any) -> dict[str, Any]:
        """Apply the sampled parameters to every target, adding the occlusion mask when asked."""
        out = super().apply_with_params(params, *args, **kwargs)
        if self.return_mask and OCCLUSION_MASK_KEY not in kwargs:
            sampled = _sampled_values(params)
            occlusion, result = sampled.get("occlusion"), sampled.get("occlusion_clip")
            if result is not None:  # a clip: (T, H, W), one mask per frame
                out[OCCLUSION_MASK_KEY] = result.masks.astype(np.uint8)
            elif occlusion is not None:
                out[OCCLUSION_MASK_KEY] = _new_pipeline_mask(occlusion.mask.astype(np.uint8))
        return out

    if ALBUMENTATIONSX:

        def apply_in_invocation(self, invocation: Any, /, *args: Any, **kwargs: Any) -> Any:
            """Apply the transform within one AlbumentationsX call (its entry point for a leaf)."""
            self._last_call.params = {}
            out = super().apply_in_invocation(invocation, *args, **kwargs)
            return self._with_occlusion_mask(out)

    else:

        def __call__(self, *args: Any, force_apply: bool = False, **kwargs: Any) -> Any:
            """Apply the transform to named targets, adding the occlusion mask when asked."""
            out = super().__call__(*args, force_apply=force_apply, **kwargs)
            return self._with_occlusion_mask(out)

    def get_applied_params(self) -> dict[str, Any]:
        """Return the parameters of the last call (empty if it did not apply the transform).

        Among them ``"occlusion"``, ``"occlusions"`` and ``"keypoints_occluded"`` (see the class
        notes). With AlbumentationsX they are this thread's last call's, inside ``A.Compose``
        too (where AlbumentationsX itself keeps no parameters on the transform).
        """
        if ALBUMENTATIONSX:
            return dict(getattr(self._last_call, "params", {}))
        return dict(self.params)

    # -- sampling ----------------------------------------------------------------------------

    if ALBUMENTATIONSX:

        def sample_parameters(
            self, params: dict[str, Any], data: dict[str, Any], targets: Any, sampling: Any
        ) -> Any:
            """Draw the degrees and occlude the reference image (AlbumentationsX's hook)."""
            sampled = self._sample(params, data, sampling.random_generator)
            self._last_call.params = {**params, **sampled}
            return SampledParams(params=sampled)

    else:

        def get_params_dependent_on_data(
            self, params: dict[str, Any], data: dict[str, Any]
        ) -> dict[str, Any]:
            """Draw the degrees and occlude the reference image (albumentations 2.0.8's hook)."""
            return self._sample(params, data, self.random_generator)

    def _sample(
        self, params: Mapping[str, Any], data: dict[str, Any], rng: np.random.Generator
    ) -> dict[str, Any]:
        """Occlude the reference image (the image, or the first frame) and record the result.

        The first person's target degree and occluder seed are drawn first, then one pair per
        further person, all from ``rng``, the transform's generator for this call.
        """
        del params  # the shape and fill albumentations adds are read from the data
        if self.clip:
            return self._sample_clip(data, rng)
        target_degree = self._policy.draw_degree(rng)
        occluder_seed = int(rng.integers(0, 2**63 - 1))
        source = _reference_source(data)
        reference = check_image(_reference_image(data))
        boxes = self._person_boxes(data, reference.shape)
        persons = None if self.region is None else self._regions(data, boxes, reference.shape)
        count = len(boxes) if persons is None else len(persons)
        joints = None if self.aim is None else self._person_keypoints(data, count)
        steps = []
        owners: list[int] = []  # the person (row of boxes) of each step
        for n, i in enumerate(choose_people(count, self.people, rng)):
            if n == 0:
                target, seed = target_degree, occluder_seed
            else:
                target, seed = self._policy.draw_degree(rng), int(rng.integers(0, 2**63 - 1))
            if persons is None:
                box, region = self._clip(boxes[i], reference.shape), None
            else:
                box, region = persons[i]
            points = None if joints is None else joints[i]
            if box is not None and self.aim is not None and self.joint_radius is not None:
                region = joint_neighbourhood(
                    self.aim, reference.shape, points, box, self.joint_radius
                )
                if region is None:  # no chosen joint labelled in the box: nothing to cover
                    box = None
            if box is not None:
                steps.append(PersonStep(box, target, seed, region, self.aim, points))
                owners.append(i)
        pasted = None
        if self.add_people:
            occluder = self._policy.occluder
            _, _, occlusions, pasted = occlude_people_rows(occluder, reference, steps)
        else:
            _, _, occlusions = occlude_people(self._policy.occluder, reference, steps)
        applied = [o for o in occlusions if o.kind != "none"]
        if applied:
            occlusion = applied[0]
        elif occlusions:
            occlusion = occlusions[0]
        else:
            full = (0, 0, reference.shape[1], reference.shape[0])
            occlusion = empty_occlusion(reference, full)
        flags = None
        keypoints = data.get("keypoints")
        if keypoints is not None:
            self._warn_if_visibility_undeclared(data)
        if keypoints is not None and len(keypoints) > 0:
            flags = keypoints_occluded(occlusion.mask, np.asarray(keypoints, np.float64)[:, :2])
        elif keypoints is not None:
            flags = np.zeros(0, np.bool_)
        out = {
            "target_degree": target_degree,
            "occluder_seed": occluder_seed,
            "occlusion": occlusion,
            "occlusions": applied,
            "occlusion_steps": steps,
            "occlusion_source": source,
            "keypoints_occluded": flags,
        }
        if pasted is not None:
            if len(pasted) and keypoints is not None and len(keypoints) % pasted.joints:
                raise ValueError(
                    f"Occlude(add_people=True) appends {pasted.joints} keypoint rows per pasted "
                    f"person, after K = {pasted.joints} rows per person of the call's keypoints, "
                    f"but the call has {len(keypoints)} rows; give each person K rows, or set "
                    "add_people=False"
                )
            # Rows of bboxes to copy labels from: only where the people are bboxes' rows.
            rows = self.bbox_key == "bboxes" and boxes != [None]
            out["occlusion_pasted"] = pasted
            out["occlusion_owners"] = [owners[o] if rows else None for o in pasted.owners]
        return out

    def _sample_clip(self, data: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        """Occlude the ``images`` target as one clip (``clip=True``) and record the result.

        One integer seed is drawn from ``rng``: the clip is what
        ``ClipOccluder(kind, motion, speed)(images, boxes, degree=degree, rng=seed)`` gives.
        """
        images = data.get("images")
        if images is None or data.get("image") is not None:
            raise ValueError(
                "Occlude(clip=True) occludes the images target as one clip: pass images= "
                "(T, H, W[, C]) frames, and no image= (or set clip=False)"
            )
        frames = np.asarray(images)
        if frames.ndim not in (3, 4) or len(frames) == 0:
            raise ValueError(
                f"Occlude(clip=True): images must be (T, H, W[, C]) frames; got shape "
                f"{frames.shape}"
            )
        t, size = len(frames), (int(frames.shape[1]), int(frames.shape[2]))
        rows = None
        if self.bbox_key == "bboxes" and data.get("bboxes") is not None and len(data["bboxes"]):
            rows = np.array([self._pixel_box(row, size) for row in data["bboxes"]])
        elif self.bbox_key not in (None, "bboxes") and data.get(self.bbox_key) is not None:
            rows = np.asarray(data[self.bbox_key], np.float64).reshape(1, -1)
        name = "bboxes" if self.bbox_key == "bboxes" else repr(self.bbox_key)
        boxes = clip_boxes(rows, t, size, f"Occlude(clip=True): {name}")
        keypoints = data.get("keypoints")
        if keypoints is not None:
            self._warn_if_visibility_undeclared(data)
            if len(keypoints) % t:
                raise ValueError(
                    f"Occlude(clip=True): keypoints must hold K rows per frame of the clip, the "
                    f"frames one after another ({t} frames); got {len(keypoints)} rows"
                )
        seed = int(rng.integers(0, 2**63 - 1))
        assert self._clipper is not None
        try:
            result = occlude_clip_frames(self._clipper, frames, boxes, self.degree, seed)
        except ValueError as e:
            if str(e).startswith("boxes"):
                raise ValueError(f"Occlude(clip=True): {name}: {e}") from None
            raise
        flags = None
        if keypoints is not None:
            points = np.asarray(keypoints, np.float64)[:, :2].reshape(t, -1, 2)
            flags = clip_keypoint_flags(result, points, "keypoints").reshape(-1)
        occlusion = result.frame(0)
        return {
            "target_degree": result.requested,
            "occluder_seed": seed,
            "occlusion": occlusion,
            "occlusions": [occlusion] if result.kind != "none" else [],
            "occlusion_steps": [],
            "occlusion_source": images,
            "keypoints_occluded": flags,
            "occlusion_clip": result,
            "occlusion_masks": result.masks,
            "occlusion_degrees": result.degrees,
        }

    def _person_keypoints(self, data: Mapping[str, Any], count: int) -> list[np.ndarray]:
        """Return each person's keypoints for ``aim``: (K, 3) ``x, y, visibility``, or (K, 2).

        The call's keypoints hold K rows per person, in the order of the boxes; the visibility
        is the ``visibility`` label field, or the keyword of that name in a standalone call
        (a boolean field's False is 0, "not labelled").
        """
        keypoints = data.get("keypoints")
        if keypoints is None:
            raise TypeError(
                "Occlude(aim=...) centres each person's shapes on its keypoints: pass "
                "keypoints=, K rows x, y per person, the people one after another in the order "
                "of the bboxes rows"
            )
        array = np.asarray(keypoints, np.float64)
        if array.ndim != 2 or array.shape[1] < 2:
            raise ValueError(
                f"Occlude(aim=...): keypoints must be rows x, y, ...; got shape {array.shape}"
            )
        columns = [array[:, 0], array[:, 1]]
        column = self._visibility_column(array) if len(array) else None
        if column is not None:
            index, false_code = column
            values = array[:, index]
            columns.append(values if false_code is None else (values != false_code) * 2.0)
        elif self.visibility is not None and data.get(self.visibility) is not None:
            given = np.asarray(data[self.visibility])
            if given.shape != (len(array),) or given.dtype.kind not in "biuf":
                raise ValueError(
                    f"{self.visibility!r} must hold one number per keypoint ({len(array)}) for "
                    f"aim to tell labelled joints; got {given.dtype} of shape {given.shape}"
                )
            columns.append(given.astype(np.float64))
        points = np.stack(columns, axis=1)
        assert self.aim is not None
        return person_keypoints(
            points, count, self.people, "Occlude(aim=...): keypoints", flat=True,
            joints=self.aim.indices[-1] + 1,
        )  # fmt: skip

    def _warn_if_visibility_undeclared(self, data: Mapping[str, Any]) -> None:
        """Warn, once per transform, when the keypoints' label fields lack ``visibility``.

        Flagging then silently does nothing, usually because of a typo in one of the two names.
        Keypoints declared with no label field at all carry no visibility: nothing to warn about.
        A keyword of that name passed in the call is updated instead (:meth:`apply_to_visibility`).
        """
        processor = self.get_processor("keypoints")
        if self._warned_visibility or self.visibility is None or processor is None:
            return
        fields = list(processor.params.label_fields or ())
        if not fields or self.visibility in fields or self.visibility in data:
            return
        self._warned_visibility = True
        warnings.warn(
            f"Occlude(visibility={self.visibility!r}) flags no keypoint: the keypoint label "
            f"fields are {fields}, without {self.visibility!r}; name the visibility field with "
            "Occlude(visibility=...) (or set visibility=None if the keypoints carry none)",
            UserWarning,
            stacklevel=2,
        )

    def _regions(
        self, data: Mapping[str, Any], boxes: list[Any], shape: tuple[int, ...]
    ) -> list[tuple[Box | None, np.ndarray | None]]:
        """Return each person's placement box (None: skipped) and region, from ``region``."""
        key = self.region
        assert key is not None
        name = f"Occlude(region={key!r}): the call's {key!r}"
        value = data.get(key)
        if value is None:
            raise ValueError(
                f"Occlude(region={key!r}) measures the degree on the call's {key!r}, which it "
                f"was not given: pass {key}=... (or set region=None for the box's degree)"
            )
        regions, single = split_regions(value, shape, name)
        if key == "mask" and not single:
            raise ValueError(
                f"{name} must be one person's (H, W) mask; for one mask per person pass masks= "
                "and Occlude(region='masks')"
            )
        if key == "masks" and single:
            raise ValueError(
                f"{name} must hold one (H, W) mask per person, a list or an (N, H, W) array; "
                "for one person's mask pass mask= and Occlude(region='mask')"
            )
        if boxes == [None]:  # no boxes: each region is a person, placed over its bounding box
            return pair_regions(None, regions, single, self.people, name)
        clipped = [self._clip(b, shape) for b in boxes]
        return pair_regions(clipped, regions, single, self.people, name)

    def _clip(self, box: Any, shape: tuple[int, ...]) -> Box | None:
        """Return the clipped pixel box, or None for a box of ``bboxes`` with nothing to occlude."""
        try:
            return clip_box(box, shape)
        except ValueError:
            if box is None or self.bbox_key != "bboxes":
                raise
            # A box albumentations keeps can be thinner than a pixel or lie outside the image
            # (after a crop): nothing to occlude then.
            return None

    def _person_boxes(self, data: dict[str, Any], shape: tuple[int, ...]) -> list[Any]:
        """Return the person boxes in pixels (x0, y0, x1, y1); ``[None]`` for the whole image."""
        if self.bbox_key is None:
            return [None]
        if self.bbox_key != "bboxes":
            box = data.get(self.bbox_key)
            if box is not None and hasattr(box, "tolist"):  # numpy array or tensor
                box = box.tolist()
            return [box]
        bboxes = data.get("bboxes")
        if bboxes is None or len(bboxes) == 0:
            return [None]
        return [self._pixel_box(row, shape) for row in bboxes]

    def _pixel_box(self, row: Any, shape: tuple[int, ...]) -> tuple[float, ...]:
        """Return one row of ``bboxes`` (albumentations' normalised format) in pixels."""
        first = np.asarray(row, np.float64).reshape(-1)
        if first.size < 4:
            raise ValueError(f"bboxes rows need at least 4 values; got {row!r}")
        x0, y0, x1, y1 = first[:4].tolist()
        if self.get_processor("bboxes") is None and not all(
            -_NORMALISED_SLACK <= v <= 1 + _NORMALISED_SLACK for v in (x0, y0, x1, y1)
        ):
            raise ValueError(
                "Occlude was called outside A.Compose(bbox_params=...), so its bboxes must be "
                "in albumentations' normalised format (x_min, y_min, x_max, y_max in [0, 1]); "
                f"got {first[:4].tolist()}. Wrap it in A.Compose with bbox_params, or pass a "
                "pixel box under another keyword (Occlude(bbox_key='person_box'))."
            )
        h, w = shape[0], shape[1]
        # albumentations keeps boxes normalised in float32: back in pixels, a box edge given
        # at x.5 can land a hair below it and round down. Snapped to a thousandth of a pixel
        # (below float32's error for images up to 8,000 pixels), it rounds up, as clip_box
        # rounds the same box given in pixels.
        return tuple(round(v * s, 3) for v, s in ((x0, w), (y0, h), (x1, w), (y1, h)))

    # -- targets -----------------------------------------------------------------------------

    def apply(
        self,
        img: np.ndarray,
        occlusion: Occlusion,
        occlusion_source: Any,
        occlusion_steps: list[PersonStep],
        **params: Any,
    ) -> np.ndarray:
        """Return the occluded image."""
        if occlusion.kind == "none":
            return img
        if img is occlusion_source:
            return occlusion.image
        # Another image of the same call (or a copy): the same seeds give the same layouts.
        return occlude_people(self._policy.occluder, check_image(img), occlusion_steps)[0]

    def apply_to_images(
        self,
        images: np.ndarray,
        occlusion: Occlusion,
        occlusion_source: Any,
        occlusion_steps: list[PersonStep],
        **params: Any,
    ) -> np.ndarray:
        """Occlude every frame with the same layout (each frame keeps its own pixels).

        With ``clip=True``, the frames are the clip's, each with its own occlusion.
        """
        if occlusion.kind == "none":
            return images
        result = params.get("occlusion_clip")
        if result is not None:
            return result.images
        frames = []
        for i, frame in enumerate(images):
            if i == 0 and images is occlusion_source:
                frames.append(occlusion.image)
            else:
                occluder = self._policy.occluder
                frames.append(occlude_people(occluder, check_image(frame), occlusion_steps)[0])
        return np.stack(frames)

    def apply_to_mask(self, mask: np.ndarray, occlusion: Occlusion, **params: Any) -> np.ndarray:
        """Return the mask, painted with ``fill_mask`` under the occlusion if that is set."""
        if self.fill_mask is None or occlusion.kind == "none":
            # C-contiguous, as albumentations' outputs are (AlbumentationsX does not make the
            # inputs so); a contiguous mask is returned as it is.
            return np.ascontiguousarray(mask)
        check_fits(self.fill_mask, mask.dtype, "fill_mask", "the mask")
        out = mask.copy()
        out[occlusion.mask] = self.fill_mask
        return out

    def apply_to_masks(self, masks: np.ndarray, occlusion: Occlusion, **params: Any) -> np.ndarray:
        """Return the (N, H, W[, C]) masks, painted like :meth:`apply_to_mask`.

        With ``people_masks``, the pasted people's masks follow (see ``add_people``).
        """
        out = self._paint_masks(masks, occlusion, 1)
        pasted = params.get("occlusion_pasted")
        if not self.people_masks or pasted is None or not len(pasted):
            return out
        array = np.asarray(out)
        extra = pasted.masks.astype(array.dtype if array.size else np.uint8)
        if array.ndim == 4:  # a channel axis (AlbumentationsX inside A.Compose)
            extra = np.repeat(extra[..., None], array.shape[-1], axis=-1)
        if array.size == 0:
            return extra
        if array.shape[1:] != extra.shape[1:]:
            raise ValueError(
                f"Occlude(people_masks=True) appends (H, W) masks of the image's size "
                f"{pasted.masks.shape[1:]}; the call's masks are {array.shape}"
            )
        return np.concatenate([array, extra])

    def apply_to_mask3d(
        self, mask3d: np.ndarray, occlusion: Occlusion, **params: Any
    ) -> np.ndarray:
        """Return the (D, H, W[, C]) mask, each slice painted like :meth:`apply_to_mask`."""
        return self._paint_masks(mask3d, occlusion, 1)

    def apply_to_masks3d(
        self, masks3d: np.ndarray, occlusion: Occlusion, **params: Any
    ) -> np.ndarray:
        """Return the (N, D, H, W[, C]) masks, each slice painted like :meth:`apply_to_mask`."""
        # Overridden: the inherited 2.0.8 version fails on (N, D, H, W) input.
        return self._paint_masks(masks3d, occlusion, 2)

    def _paint_masks(self, masks: Any, occlusion: Occlusion, lead: int) -> Any:
        if self.fill_mask is None or occlusion.kind == "none":
            return masks
        out = np.array(masks, copy=True)
        check_fits(self.fill_mask, out.dtype, "fill_mask", "the masks")
        out[(slice(None),) * lead + (occlusion.mask,)] = self.fill_mask
        return out

    def apply_to_bboxes(self, bboxes: np.ndarray, **params: Any) -> np.ndarray:
        """Return the boxes unchanged: an occluder does not move or shrink the person.

        With ``add_people``, the pasted people's boxes follow (see ``add_people``).
        """
        pasted = params.get("occlusion_pasted")
        if pasted is None or not len(pasted):
            return bboxes
        array = np.asarray(bboxes)
        h, w = pasted.masks.shape[1:]
        columns = array.shape[1] if array.ndim == 2 else 4
        fields = self._label_fields("bboxes")
        if not len(array) and fields:
            raise ValueError(
                "Occlude(add_people=True) cannot append rows to an empty bboxes whose label "
                f"fields {fields} albumentations keeps apart; give the call's person box as "
                "a row of bboxes"
            )
        rows = np.zeros((len(pasted), columns), array.dtype if array.size else np.float32)
        rows[:, :4] = pasted.boxes / (w, h, w, h)  # albumentations' normalised x, y, x, y
        owners = params["occlusion_owners"]
        for c in range(4, columns):
            field = fields[c - columns + len(fields)] if c >= columns - len(fields) else None
            rows[:, c] = [self._label_value(array, owner, c, "bboxes", field) for owner in owners]
        return np.concatenate([array.reshape(-1, columns), rows]) if len(array) else rows

    def apply_to_keypoints(
        self, keypoints: np.ndarray, occlusion: Occlusion, **params: Any
    ) -> np.ndarray:
        """Return the keypoints, with the visibility label of occluded ones lowered.

        With ``add_people``, the pasted people's keypoints follow (see ``add_people``).
        """
        out = self._lowered_keypoints(keypoints, occlusion, params.get("occlusion_clip"))
        pasted = params.get("occlusion_pasted")
        if pasted is None or not len(pasted):
            return out
        return self._keypoints_with_people(out, pasted, params["occlusion_owners"])

    def _lowered_keypoints(
        self, keypoints: np.ndarray, occlusion: Occlusion, clip: Any = None
    ) -> np.ndarray:
        column = self._visibility_column(keypoints)
        if column is None or occlusion.kind == "none" or len(keypoints) == 0:
            return keypoints
        index, false_code = column
        if clip is not None:  # each frame's K rows on that frame's mask
            points = np.asarray(keypoints, np.float64)[:, :2].reshape(len(clip), -1, 2)
            flags = clip_keypoint_flags(clip, points, "keypoints").reshape(-1)
        else:
            flags = keypoints_occluded(occlusion.mask, keypoints[:, :2])
        if not flags.any():
            return keypoints
        out = np.array(keypoints, copy=True)
        if false_code is not None:  # a boolean array, which albumentations label-encodes
            if self.occluded_value is None or not self.occluded_value:
                out[flags, index] = false_code
        else:
            out[flags, index] = np.minimum(out[flags, index], self._occluded_number())
        return out

    def _keypoints_with_people(
        self, keypoints: np.ndarray, pasted: PastedRows, owners: list[int | None]
    ) -> np.ndarray:
        """Return ``keypoints`` with K rows per pasted person appended (see ``add_people``)."""
        array = np.asarray(keypoints)
        k = pasted.joints
        # An empty keypoints comes as the caller gave it (x, y only, say): the rows take
        # albumentations' own five columns, x, y, z, angle, scale.
        columns = array.shape[1] if array.ndim == 2 and len(array) else 5
        fields = self._label_fields("keypoints")
        if not len(array) and fields:
            raise ValueError(
                "Occlude(add_people=True) cannot append rows to an empty keypoints whose label "
                f"fields {fields} albumentations keeps apart; give the call's people K rows each"
            )
        rows = np.zeros((len(pasted) * k, columns), array.dtype if array.size else np.float32)
        rows[:, :2] = pasted.keypoints[..., :2].reshape(-1, 2)
        v = pasted.keypoints[..., 2].reshape(-1)
        first = columns - len(fields)
        for c, field in enumerate(fields, first):
            if field == self.visibility:
                rows[:, c] = self._visibility_codes(v)
                continue
            for n, owner in enumerate(owners):
                block = None if owner is None else owner * k
                if owner is None and len(array) == k and self.bbox_key != "bboxes":
                    block = 0  # the call's keypoints are the one person's
                rows[n * k : (n + 1) * k, c] = [
                    self._label_value(array, None if block is None else block + j, c,
                                      "keypoints", field)
                    for j in range(k)
                ]  # fmt: skip
        return np.concatenate([array, rows]) if len(array) else rows

    def _label_fields(self, data_name: str) -> list[str]:
        processor = self.get_processor(data_name)
        return [] if processor is None else list(processor.params.label_fields or ())

    def _label_value(
        self, array: np.ndarray, row: int | None, column: int, data_name: str, field: str | None
    ) -> float:
        """Return the encoded value of one label column of an appended row.

        ``people_label`` where given (encoded as albumentations encodes ``field``), else the
        value of ``row`` (the occluded person's) in that column.
        """
        if self.people_label is None:
            if row is None or row >= len(array):
                what = f"the label field {field!r}" if field else "the extra columns"
                raise ValueError(
                    f"Occlude(add_people=True) fills {what} of the {data_name} rows it appends "
                    "with the occluded person's, but that person has no row there (a box "
                    "under another key, no boxes, or too few keypoints); give "
                    "Occlude(people_label=...)"
                )
            return float(array[row, column])
        value = self.people_label
        if field is None:  # an extra column, not a label field: a number, or copied
            if not isinstance(value, str):
                return float(value)
            return float(array[row, column]) if row is not None and row < len(array) else 0.0
        processor = self.get_processor(data_name)
        manager = getattr(processor, "label_manager", None)
        meta = getattr(manager, "metadata", {}).get(data_name, {}).get(field)
        encoder = getattr(meta, "encoder", None)
        if meta is not None and not getattr(meta, "is_numerical", True) and encoder is not None:
            if not getattr(encoder, "is_numerical", False):
                encoder.update([value])
                return float(encoder.classes_[value])
        if isinstance(value, str):
            raise ValueError(
                f"people_label={value!r} is a string, but the {data_name} label field {field!r} "
                "holds numbers; give a number"
            )
        dtype = getattr(meta, "dtype", None)
        if dtype is not None:
            check_fits(value, dtype, "people_label", f"the {data_name} label field {field!r}")
        return float(value)

    def _visibility_codes(self, v: np.ndarray) -> np.ndarray:
        """Return the pasted keypoints' COCO ``v`` as the visibility field encodes it."""
        processor = self.get_processor("keypoints")
        manager = getattr(processor, "label_manager", None)
        for per_field in getattr(manager, "metadata", {}).values():
            meta = per_field.get(self.visibility)
            encoder = getattr(meta, "encoder", None)
            if meta is None or getattr(meta, "is_numerical", True) or encoder is None:
                continue
            # A boolean field: True where the keypoint is seen (albumentations encodes it).
            if getattr(encoder, "is_numerical", False):
                codes = (0.0, 1.0)
            else:
                encoder.update([False, True])
                codes = (float(encoder.classes_[False]), float(encoder.classes_[True]))
            return np.where(v == 2, codes[1], codes[0])
        return v

    def _occluded_number(self) -> float:
        """Return the value a numeric visibility field is lowered to."""
        return COCO_OCCLUDED if self.occluded_value is None else self.occluded_value

    def _visibility_column(self, keypoints: np.ndarray) -> tuple[int, float | None] | None:
        """Return the visibility column of the keypoint array, and False's code if boolean."""
        processor = self.get_processor("keypoints")
        if processor is None or self.visibility is None:
            return None
        fields = list(processor.params.label_fields or ())
        if self.visibility not in fields:
            return None
        false_code = None
        manager = getattr(processor, "label_manager", None)
        for per_field in getattr(manager, "metadata", {}).values():
            meta = per_field.get(self.visibility)
            if meta is not None and getattr(meta, "is_numerical", True) and meta.dtype is not None:
                # albumentations gives the labels back in their own dtype: 0.5 in an int
                # field would come back as 0, "not labelled".
                where = f"the keypoint label field {self.visibility!r}"
                check_fits(self._occluded_number(), meta.dtype, "occluded_value", where)
            if meta is None or getattr(meta, "is_numerical", True):
                continue
            encoder = getattr(meta, "encoder", None)
            if meta.dtype is None or meta.dtype.kind != "b" or encoder is None:
                raise ValueError(
                    f"the keypoint label field {self.visibility!r} holds non-numeric labels, "
                    "which albumentations encodes as class indices; give visibility as numbers "
                    "(e.g. COCO's 0, 1, 2), as a boolean array, or set Occlude(visibility=None)"
                )
            # albumentations passes a boolean array through its label encoder (as 0 and 1 in
            # 2.0.8; as class indices if it ever maps them): find (or add) False's code.
            if getattr(encoder, "is_numerical", False):
                false_code = 0.0
            else:
                encoder.update([False])
                false_code = float(encoder.classes_[False])
        return keypoints.shape[1] - len(fields) + fields.index(self.visibility), false_code

    def apply_to_visibility(
        self,
        values: Any,
        keypoints_occluded: np.ndarray | None,
        occlusion: Occlusion,
        **params: Any,
    ) -> Any:
        """Lower the visibility values passed next to the keypoints (standalone calls).

        With ``add_people``, the pasted people's COCO ``v`` follow (``v == 2`` for booleans).
        """
        pasted = params.get("occlusion_pasted")
        if pasted is None or not len(pasted):
            return self._lowered_visibility(values, keypoints_occluded, occlusion)
        out = self._lowered_visibility(values, keypoints_occluded, occlusion)
        array = np.asarray(out)
        v = pasted.keypoints[..., 2].reshape(-1)
        extra = (v == 2) if array.dtype.kind == "b" else v.astype(array.dtype if array.size
                                                                   else np.float64)  # fmt: skip
        joined = np.concatenate([array.reshape(-1), extra])
        return joined.tolist() if isinstance(values, list | tuple) else joined

    def _lowered_visibility(
        self, values: Any, keypoints_occluded: np.ndarray | None, occlusion: Occlusion
    ) -> Any:
        if keypoints_occluded is None or occlusion.kind == "none":
            return values
        array = np.array(values, copy=True)
        if array.ndim != 1 or len(array) != len(keypoints_occluded):
            raise ValueError(
                f"{self.visibility!r} must hold one number per keypoint "
                f"({len(keypoints_occluded)}); got shape {array.shape}"
            )
        array = lower_visibility(
            array, keypoints_occluded, self.occluded_value, repr(self.visibility)
        )
        return array.tolist() if isinstance(values, list | tuple) else array

    def apply_to_occlusion_mask(
        self, previous: np.ndarray, occlusion: Occlusion, **params: Any
    ) -> np.ndarray:
        """Add this occlusion to a mask returned by an earlier ``Occlude`` in the pipeline."""
        result = params.get("occlusion_clip")
        if result is not None:  # a clip's: (T, H, W)
            if previous.shape != result.masks.shape:
                raise ValueError(
                    f"the incoming {OCCLUSION_MASK_KEY!r} has shape {previous.shape} but the "
                    f"clip's masks are {result.masks.shape}"
                )
            return np.where(result.masks, 1, previous).astype(previous.dtype)
        if previous.shape[:2] != occlusion.mask.shape:
            raise ValueError(
                f"the incoming {OCCLUSION_MASK_KEY!r} has shape {previous.shape} but the image "
                f"is {occlusion.mask.shape}; declare additional_targets="
                f"{{{OCCLUSION_MASK_KEY!r}: 'mask'}} in A.Compose so that geometric transforms "
                "move it with the image"
            )
        if occlusion.kind == "none":
            return previous
        out = previous.copy()
        out[occlusion.mask] = 1
        return out


def _check_region_key(region: object, bbox_key: str | None, visibility: str | None) -> None:
    """Refuse a ``region`` that is not a key this transform can read a region from."""
    if region is None:
        return
    if not isinstance(region, str):
        raise TypeError(
            f"region must be None, 'mask', 'masks' or the name of a keyword of the call; "
            f"got {region!r}"
        )
    if region in _STANDARD_KEYS and region not in ("mask", "masks"):
        raise ValueError(
            f"region={region!r} is a standard albumentations target that holds no person "
            "region; use 'mask', 'masks' or another name"
        )
    for name, key in (("bbox_key", bbox_key), ("visibility", visibility)):
        if region == key:
            raise ValueError(f"region and {name} must be different names; both are {key!r}")


def _check_clip_options(clip: object, motion: object, speed: object, **others: object) -> None:
    """Refuse bad values of ``clip``, and the options a clip does not take with it."""
    if not isinstance(clip, bool):
        raise TypeError(f"clip must be True or False; got {clip!r}")
    if not clip:
        for name, value in (("motion", motion), ("speed", speed)):
            if value is not None:
                raise ValueError(f"{name} applies to clips: set clip=True (the images target)")
        return
    refused = {
        "people": others["people"] != "first",
        "region": others["region"] is not None,
        "aim": others["aim"] is not None,
        "add_people": bool(others["add_people"]),
        "fill_mask": others["fill_mask"] is not None,
    }
    for name, given in refused.items():
        if given:
            raise ValueError(
                f"{name} is not supported with clip=True (one person box per frame, masks left "
                f"as they are); got {name}={others[name]!r}"
            )


def _check_people_rows(add_people: object, people_label: object, people_masks: object) -> None:
    """Refuse bad values of ``add_people``, ``people_label`` and ``people_masks``."""
    if not isinstance(add_people, bool):
        raise TypeError(f"add_people must be True or False; got {add_people!r}")
    if not isinstance(people_masks, bool):
        raise TypeError(f"people_masks must be True or False; got {people_masks!r}")
    if people_label is not None:
        if not isinstance(people_label, str) and (
            isinstance(people_label, bool) or not isinstance(people_label, numbers.Real)
        ):
            raise TypeError(
                f"people_label must be a string, a number or None (copy the occluded person's "
                f"labels); got {people_label!r}"
            )
        if not isinstance(people_label, str) and not math.isfinite(people_label):
            raise ValueError(f"people_label must be finite; got {people_label!r}")
    for name, value in (("people_label", people_label is not None), ("people_masks", people_masks)):
        if value and not add_people:
            raise ValueError(f"{name} applies to the rows add_people=True appends: set add_people")


def _new_pipeline_mask(mask: np.ndarray) -> np.ndarray:
    """Return a mask this transform adds to the call's data, in the layout of the call's masks.

    albumentations 2.0.8 passes (H, W) masks from transform to transform. AlbumentationsX gives
    every mask a channel axis, (H, W, 1), when it enters the outermost ``A.Compose`` and drops it
    when it leaves; a mask added on the way gets the same treatment here, so that later
    transforms (declared with ``additional_targets={"occlusion_mask": "mask"}``) move it and the
    call still returns it as (H, W). Outside a Compose, and with albumentations 2.0.8, the mask is
    returned as it is.
    """
    if not ALBUMENTATIONSX:
        return mask
    try:
        from albumentations.core.invocation import ChannelRestorationState, get_current_invocation

        invocation = get_current_invocation()
        root_key = None if invocation is None else invocation.root_key
        if root_key is None:
            return mask
        state = invocation.compose_state(_InvocationKey(root_key))
        channelled = mask[..., None]
        state.channel_restorations[OCCLUSION_MASK_KEY] = ChannelRestorationState(
            canonical_target="mask", original_value=mask, normalized_value=channelled
        )
    except (ImportError, AttributeError, TypeError):  # pragma: no cover - another 2.5.x layout
        return mask
    return channelled


class _InvocationKey:
    """Stands for the outermost Compose when looking up its per-call state (by its key)."""

    def __init__(self, invocation_key: object) -> None:
        self.invocation_key = invocation_key


def _sampled_values(params: Any) -> Mapping[str, Any]:
    """Return the sampled values handed to ``apply_with_params`` (a dict, or SampledParams)."""
    return params.params if ALBUMENTATIONSX else params


def _reference_source(data: Mapping[str, Any]) -> Any:
    for key in ("image", "images", "volume", "volumes"):
        if key in data and data[key] is not None:
            return data[key]
    raise ValueError("Occlude needs an image: pass image=, images=, volume= or volumes=")


def _reference_image(data: Mapping[str, Any]) -> np.ndarray:
    """Return the (H, W[, C]) image that defines the call's geometry, like albumentations."""
    source = _reference_source(data)
    if "image" in data and data["image"] is not None:
        return source
    if "volumes" in data and source is data["volumes"]:
        return source[0][0]
    return source[0]


__all__ = ["ALBUMENTATIONSX", "COCO_OCCLUDED", "OCCLUSION_MASK_KEY", "Occlude", "build_occluder"]
