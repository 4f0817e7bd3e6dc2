"""``Occlude``: the library's occluders as a ``torchvision.transforms.v2`` transform.

The transform follows the v2 conventions: it is called on a whole sample (an image, or any nest
of dicts, lists and tuples holding ``tv_tensors``), draws its parameters once per call in
:meth:`Occlude.make_params` and applies them to every input in :meth:`Occlude.transform`. It
occludes the images and leaves every geometric target where it is; what it learns about the
keypoints and the occlusion mask is written back into the sample (see :class:`Occlude`).

The occluders themselves run on (H, W, C) numpy arrays on the CPU, one frame at a time; a tensor
on another device is copied to the CPU and back. For a whole batch with a different occlusion per
sample, on the batch's own device, see the batched occlusion functions of :mod:`occluders.torch`.
"""

from __future__ import annotations

import collections
import contextvars
import math
import numbers
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torchvision import tv_tensors
from torchvision.transforms import v2
from torchvision.transforms.v2 import functional as F

from ..adapters import (
    AIMED_KEY,
    BOX_DEGREE_KEY,
    COCO_OCCLUDED,
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    KindSpec,
    PastedRows,
    PersonStep,
    check_aim,
    check_kind,
    check_people,
    choose_people,
    joint_neighbourhood,
    occlude_people,
    occlude_people_rows,
    pair_regions,
    person_keypoints,
    split_regions,
)
from ..core.aim import Aim
from ..core.fill import Fill, FillSpec
from ..core.occluder import Occluding
from ..core.occlusion import (
    Box,
    check_fraction,
    check_image,
    clip_box,
    degree_of_occlusion,
    keypoints_occluded,
)
from ..core.params import check_fits
from ..core.policy import DegreeSpec, RandomOcclusion, build_occluder
from .boxes import check_canvas, xyxy_boxes
from .ranks import SEED_HIGH, distributed_rank, rank_rng
from .tensors import (
    IMAGE_DTYPES,
    WIDENED_DTYPES,
    check_channels_first,
    check_no_grad,
    like_input,
)

_DICTS = (dict, collections.OrderedDict, collections.defaultdict)  # new objects after a call

# The parameters of the call in progress, handed from make_params() to forward() (per thread and
# per task, so concurrent calls do not mix).
_CALL: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar(
    "occluders_torch_occlude_call", default=None
)


class Occlude(v2.Transform):
    """Occlude a degree of each person box: a ``torchvision.transforms.v2`` transform.

    With probability ``p``, a target degree is drawn from ``degree`` for each chosen person box
    (from ``BoundingBoxes`` in the sample, in any format; the whole image when there is none),
    and that fraction of the box's pixels is covered by the chosen kind (exact up to the kind's
    tolerance). Every image of the sample (``tv_tensors.Image``, ``tv_tensors.Video``, a plain
    tensor treated as the image by v2's rules, or a PIL image) gets the same occlusion; every
    frame of a ``(..., C, H, W)`` tensor, a batch ``(B, C, H, W)`` or a ``Video`` too (as v2
    transforms apply one set of parameters to a whole batch). Tensors come back on their device,
    in their dtype and memory layout; one that looks (H, W, C) is refused, as are images that
    require grad (occlusion is not differentiable). ``BoundingBoxes`` and ``KeyPoints`` come
    back unchanged; ``Mask`` inputs are painted with ``fill_mask`` under the occlusion when it
    is set.

    ``BoundingBoxes`` and ``KeyPoints`` must have the image's ``canvas_size``. A box outside the
    image or empty (``x1 == x0``, as a crop leaves one) is skipped (degree 0); a reversed box
    (``x1 < x0`` or ``y1 < y0``) is a ``ValueError``. After ``v2.SanitizeBoundingBoxes``, see
    :class:`PerBoxLabels`.

    Results are written into the sample's dict that holds the ``KeyPoints`` (else the one
    holding the ``BoundingBoxes``, else the sample itself when it is a dict), which is a new
    dict, as every container of a v2 call's output is:

    * ``"keypoints_occluded"``: bool tensor, True for each keypoint the occlusion covers (the
      keypoints' shape without the last axis), when the dict holds ``KeyPoints``;
    * the visibility tensor under the key ``visibility``, if the dict has one of the flags'
      shape, with covered keypoints lowered: a 0/1/2 field becomes ``min(v, occluded_value)``
      (1 by default: COCO's "labelled, not visible"; 0 stays "not labelled"), a bool field
      becomes False;
    * with ``return_mask=True``, ``"occlusion_mask"`` (``tv_tensors.Mask``, bool (H, W)) and
      ``"occlusion_degree"`` (float32, the degree of the mask in each row of
      ``BoundingBoxes``, or one value for the whole image without boxes); with ``region``, the
      degree of each person's region and ``"occlusion_box_degree"`` (float32, the degree of
      each person's box, :data:`occluders.adapters.BOX_DEGREE_KEY`);
    * with ``aim``, ``"keypoints_aimed"`` (bool tensor of the flags' shape,
      :data:`occluders.adapters.AIMED_KEY`): True at each joint a shape was centred on.

    A later ``Occlude`` in the same pipeline adds its occlusion to the mask and flags it finds
    (and updates the degrees), with or without ``return_mask``.
    A sample without a dict cannot carry these results: ``return_mask=True`` then raises, and
    keypoint flags are not returned.

    Parameters
    ----------
    kind : str, list of str or occluder
        ``"circles"``, ``"rectangle"``, ``"rectangles"``, ``"bars"``, ``"objects"`` (needs
        ``bank``), ``"mixture"`` (the geometric kinds, and objects when ``bank`` is given, one
        drawn uniformly per person), any user-registered kind, or a list of names to mix.
        Or an occluder object, used as it is, e.g. ``Occlude(occ.Circles(count=(2, 4)))``: it
        carries its own parameters, so ``bank``, ``kind_params`` and ``fill`` are refused with
        it (a ``ValueError``); the transform's ``repr`` shows it. Default ``"mixture"``.
    degree : float or (float, float)
        Target degree of occlusion in [0, 1], or a range drawn uniformly. Default (0.0, 0.7),
        the range of Sárándi et al. (2018).
    p : float
        Probability of applying the transform. Default 0.5.
    bank : str or path, optional
        Segment bank directory for the ``objects`` kind.
    fill : str, number, sequence of numbers, dict or Fill
        What the geometric kinds paint: a named fill (``"black"``, ``"white"``, ``"mean"``,
        ``"box_mean"``, ``"random"``, ``"random_per_shape"``, ``"noise"``, ``"gaussian"``,
        ``"blur"``), values in the image's units (0..255 for uint8, 0..1 for floats), or a fill
        object such as ``occluders.Normalized(0)``; see :mod:`occluders.core.fill`.
        Default
        ``"black"``.
    people : {"first", "random", "all"}
        Which rows of ``BoundingBoxes`` are people to occlude: the first (default), one drawn
        uniformly, or every row, each to its own degree drawn from ``degree``. Boxes are
        occluded in turn; circles and bars reach beyond their box, so where people are near
        each other one person's occluder can add to another's degree (``"occlusion_degree"``
        reports the degree measured on the final mask).
    visibility : str or None
        Key of the visibility tensor next to the ``KeyPoints``. Default ``"visibility"``; None
        leaves visibility alone.
    occluded_value : float, optional
        Visibility given to covered keypoints (a value only ever decreases). Default None: 1
        for numeric fields, False for bool fields (COCO's rule).
    return_mask : bool
        Add ``"occlusion_mask"`` and ``"occlusion_degree"`` to the sample. Default False.
    fill_mask : float, optional
        Value painted into ``Mask`` inputs under the occlusion. Default None: masks are not
        changed (amodal masks).
    kind_params : dict, optional
        Extra constructor arguments per kind, e.g. ``{"circles": {"count": [2, 4]}}``.
    region : str or None
        Key of the ``tv_tensors.Mask`` holding each person's *region*, a mask of the person
        whose pixels the degree counts instead of the box's (``mask[region].mean()``), e.g.
        ``"masks"``, where torchvision's COCO wrapper puts the instance masks. The Mask is
        looked up under that key in the sample's dict holding the ``BoundingBoxes`` (else the
        first dict of the sample that has the key), so that among several Masks (a semantic
        mask, the instance masks) the one named is used; the others are left alone. It is
        (N, H, W), one region per row of ``BoundingBoxes`` in their order, or (H, W), the first
        box's region; bool or 0/1 integers. Each region must lie inside its box (else a
        ``ValueError`` naming ``region``); without ``BoundingBoxes`` each region is a person,
        placed over its bounding box, and the degrees are one per region. A person whose region
        is empty (cropped away) is not occluded (degree 0). Default None: the degree of the box.
    aim : occluders.Aim or None
        Centre each occluded person's shapes on chosen joints of that person's keypoints (see
        :class:`~occluders.Aim`), the degree met as on the box. The sample's ``KeyPoints``
        are (N, K, 2), one block per row of ``BoundingBoxes`` in their order (one per region
        without boxes), or (K, 2), the first box's; the visibility tensor under the key
        ``visibility``, if it has the flags' shape, says which joints are labelled: 0 (or
        False) is never aimed at. A person none of whose chosen joints is labelled inside its
        box is occluded over the box, as the occluders do. A sample without ``KeyPoints``
        raises a ``TypeError``, keypoints of another number of people or with fewer joints
        than the aim needs a ``ValueError``. Default None.
    joint_radius : float or None
        With ``aim``: measure each person's degree on its aimed joints' neighbourhood, discs of
        this radius in units of the box's height around the chosen joints (:meth:`Aim.region
        <occluders.Aim.region>`), instead of on the box; ``"occlusion_box_degree"`` then holds
        the boxes' degrees. A person none of whose chosen joints is labelled inside its box
        has no neighbourhood and is not occluded (degree 0). Excludes ``region``. Default None.
    add_people : bool
        Append the people that :class:`~occluders.People` pastes (the ``"people"`` kind, alone
        or drawn by a mixture) to the sample as extra rows, so that they become annotations of
        their own. Default False: the sample keeps its rows. With True, each pasted person that
        covers a pixel of the image adds, after the existing rows, in depth order (back to
        front: the people pasted over the first occluded person, then those over the next; each
        in front of the rows before it, all in front of the sample's own people):

        * a row of the ``BoundingBoxes``: its tight box, in their format and canvas size;
        * a block of the ``KeyPoints``, which must be (N, K, 2) with the people's skeleton's K
          (COCO's 17 for a COCO people bank; else a ``ValueError`` naming ``add_people``): its
          keypoints in the skeleton's order, an unlabelled one at ``0, 0``; a row of the tensor
          under ``visibility`` (if the sample has one of the flags' shape) with its COCO ``v``
          (a bool tensor ``v == 2``): 2 where the pixel shows the person, 1 where it is hidden,
          under a person or shape drawn after it, or off its pixels, 0 where unlabelled or
          outside the image; a row of ``"keypoints_occluded"``, True where a person or shape
          drawn after it covers the keypoint (``"keypoints_aimed"``: False);
        * an entry of each per-box tensor named by ``label_keys`` (``"labels"`` by default),
          ``people_label`` or the occluded person's;
        * a mask of each (N, H, W) ``tv_tensors.Mask`` with one mask per row of the
          ``BoundingBoxes`` (instance masks, the regions): the person's pixels (amodal), 1 in
          the Mask's dtype;
        * with ``return_mask``, an entry of ``"occlusion_degree"`` (and of
          ``"occlusion_box_degree"`` where written): the fraction of the person's own pixels
          (of its box) covered by what was drawn after it, 0 for the frontmost.

        A sample whose ``BoundingBoxes`` has no rows is occluded over the whole image and the
        pasted people become its only rows, with an entry each in every per-box tensor (the
        whole image's degree gives way to theirs); its label tensors then need
        ``people_label`` (no occluded person's entry to copy; else a ``ValueError``). An
        earlier ``Occlude``'s ``"keypoints_aimed"`` keeps its rows, the pasted ones False.
        Steps of other kinds add no rows. ``PerBoxLabels`` with the same keys keeps the rows
        together through ``v2.SanitizeBoundingBoxes``.
    people_label : int, float, bool or None
        With ``add_people``: the value of the pasted people's entries of the ``label_keys``
        tensors (cast to their dtype). Default None: each copies the occluded person's entry
        (the row of the box it was pasted over); a sample without rows needs it.
    label_keys : sequence of str or None
        With ``add_people``: the keys of the per-box tensors, in the dict holding the
        ``BoundingBoxes``, that get an entry per pasted person (each must be in the sample,
        with one entry per box), as for :class:`PerBoxLabels`. Default None: ``"labels"``
        where the sample has it.
    generator : torch.Generator, optional
        Source of the transform's randomness. Default None: torch's default generator, so
        ``torch.manual_seed`` reproduces a run and DataLoader workers (which torch seeds apart)
        draw different occlusions; where ``torch.distributed`` is initialised, the rank is mixed
        in, so each rank draws its own (rank 0 what a single process does; see
        :mod:`occluders.torch.ranks`). A generator passed here is used as it is, on every rank,
        and copied into every worker, which then repeat each other: pass one only in the main
        process.

    Examples
    --------
    >>> import torch
    >>> from torchvision import tv_tensors
    >>> from occluders.torch import Occlude
    >>> sample = {
    ...     "image": tv_tensors.Image(torch.full((3, 100, 80), 200, dtype=torch.uint8)),
    ...     "boxes": tv_tensors.BoundingBoxes([[10, 10, 70, 90]], format="XYXY",
    ...                                       canvas_size=(100, 80)),
    ... }
    >>> out = Occlude(kind="circles", degree=0.3, p=1.0, return_mask=True)(sample)
    >>> round(out["occlusion_degree"].item(), 2)
    0.3
    """

    def __init__(
        self,
        kind: KindSpec = "mixture",
        degree: float | tuple[float, float] = (0.0, 0.7),
        p: float = 0.5,
        bank: str | os.PathLike[str] | None = None,
        fill: FillSpec | Fill = "black",
        *,
        people: str = "first",
        visibility: str | None = "visibility",
        occluded_value: float | None = None,
        return_mask: bool = False,
        fill_mask: float | None = None,
        kind_params: dict[str, dict[str, Any]] | None = None,
        region: str | None = None,
        aim: Aim | None = None,
        joint_radius: float | None = None,
        add_people: bool = False,
        people_label: float | None = None,
        label_keys: Sequence[str] | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        _check_people_rows(add_people, people_label, label_keys)
        if visibility is not None and not isinstance(visibility, str):
            raise TypeError(f"visibility must be a sample key (str) or None; got {visibility!r}")
        if occluded_value is not None and (
            isinstance(occluded_value, bool) or not isinstance(occluded_value, int | float)
        ):
            raise TypeError(f"occluded_value must be a number or None; got {occluded_value!r}")
        if fill_mask is not None and (
            isinstance(fill_mask, bool) or not isinstance(fill_mask, int | float)
        ):
            raise TypeError(f"fill_mask must be a number or None; got {fill_mask!r}")
        if not isinstance(return_mask, bool):
            raise TypeError(f"return_mask must be True or False; got {return_mask!r}")
        if region is not None and not isinstance(region, str):
            raise TypeError(
                f"region must be None or the sample key of a tv_tensors.Mask (str); got {region!r}"
            )
        if region is not None and region in (visibility, OCCLUSION_MASK_KEY):
            raise ValueError(
                f"region={region!r} names a key Occlude writes itself; name the key of the "
                "person masks"
            )
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(
                f"generator must be a torch.Generator or None; got {type(generator).__name__}"
            )
        check_kind(kind, bank=bank, kind_params=kind_params, fill=fill)
        # A list is kept as a tuple (hashable, printable); anything else build_occluder checks.
        listed = isinstance(kind, Sequence) and not isinstance(kind, str)
        self.kind: KindSpec = tuple(kind) if listed else kind  # type: ignore[arg-type]
        self.bank = None if bank is None else os.fspath(bank)
        self.fill = fill
        self.people = check_people(people)
        self.visibility = visibility
        self.occluded_value = occluded_value
        self.return_mask = return_mask
        self.fill_mask = fill_mask
        self.kind_params = kind_params
        self.region = region
        self.add_people = add_people
        self.people_label = people_label
        self.label_keys = None if label_keys is None else tuple(label_keys)
        self.generator = generator
        self._sender_rank = 0  # see __getstate__
        self.degree: DegreeSpec = degree
        self._build()
        self.degree = self._policy.degree  # validated and normalised to (lo, hi)
        self.p = check_fraction(p, "p")
        self.aim, self.joint_radius = check_aim(
            aim, joint_radius, self._policy.occluder, region=region
        )

    def _build(self) -> None:
        if isinstance(self.kind, Occluding):
            occluder: Occluding = self.kind
        else:
            occluder = build_occluder(self.kind, self.bank, self.fill, self.kind_params)
        # Only the policy's degree distribution is used; p is drawn in make_params.
        self._policy = RandomOcclusion(occluder, degree=self.degree, p=1.0)

    def extra_repr(self) -> str:
        """Return the arguments shown in the ``repr``, an occluder object among them."""
        shown = super().extra_repr()
        if not isinstance(self.kind, Occluding):
            return shown
        return ", ".join(x for x in (f"kind={self.kind!r}", shown) if x)

    def __getstate__(self) -> dict[str, Any]:
        # Rebuilt on unpickling: an objects bank reopens in the worker instead of being copied.
        state = self.__dict__.copy()
        state.pop("_policy", None)
        # A DataLoader worker started by spawn or forkserver has no process group of its own:
        # it draws as the rank that sent it the transform.
        state["_sender_rank"] = distributed_rank(self._sender_rank)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state.setdefault("_sender_rank", 0)  # pickled by a version without it
        state.setdefault("region", None)
        state.setdefault("aim", None)  # pickled by a version without aiming
        state.setdefault("joint_radius", None)
        state.setdefault("add_people", False)  # pickled by a version without it
        state.setdefault("people_label", None)
        state.setdefault("label_keys", None)
        super().__setstate__(state)
        self._build()

    # -- the v2 protocol -----------------------------------------------------------------------

    def forward(self, *inputs: Any) -> Any:
        """Occlude the sample and write the keypoint flags, visibility and mask into it."""
        call: dict[str, Any] = {}
        sample = inputs if len(inputs) > 1 else inputs[0]
        if self.region is not None:
            call["region"] = self._region_mask(sample)
        if self.aim is not None and self.visibility is not None:
            holder = _dicts_holding(sample).get(tv_tensors.KeyPoints)
            if holder is not None:
                call["visibility"] = holder.get(self.visibility)
        token = _CALL.set(call)
        try:
            out = super().forward(*inputs)
        finally:
            _CALL.reset(token)
        params = call.get("params")
        return out if params is None else self._write_results(out, params)

    def make_params(self, flat_inputs: list[Any]) -> dict[str, Any]:
        """Draw the occlusion of this call and occlude the sample's first image (frame 0).

        Returns
        -------
        dict
            ``"steps"`` (one :class:`~occluders.adapters.PersonStep` per occluded person),
            ``"mask"`` (bool (H, W) numpy array), ``"boxes"`` (every person box, clipped, or
            None where a box lies outside the image), ``"size"`` (H, W), ``"reference"`` (the
            input whose first frame was occluded), ``"occluded"`` (that frame's result) and,
            with ``region``, ``"persons"`` (each person's placement box, None where it is
            skipped, and region; see :func:`occluders.adapters.pair_regions`) and, with
            ``aim``, ``"aimed"`` (per person, the joints its shapes were centred on, or None).
        """
        reference = next((x for x in flat_inputs if _is_image(x)), None)
        if reference is None:
            raise ValueError(
                "Occlude needs an image in the sample: a tv_tensors.Image, a tv_tensors.Video, "
                "a (C, H, W) tensor or a PIL image"
            )
        size = _size(reference)
        for x in flat_inputs:
            if _is_image(x) and _size(x) != size:
                raise ValueError(
                    f"every image of a sample must have the same (H, W); got {size} and {_size(x)}"
                )
            if isinstance(x, torch.Tensor) and _is_image(x):
                check_no_grad(x)
            check_canvas(x, size)
        # An empty batch of images or videos, (0, C, H, W), passes through unchanged.
        empty = any(
            isinstance(x, torch.Tensor) and _is_image(x) and 0 in x.shape[:-3] for x in flat_inputs
        )
        bboxes = next((x for x in flat_inputs if isinstance(x, tv_tensors.BoundingBoxes)), None)
        boxes = [None] if bboxes is None or len(bboxes) == 0 else _pixel_boxes(bboxes)
        clipped = [_clip(b, size, i) for i, b in enumerate(boxes)]
        persons = None
        has_boxes = bboxes is not None and len(bboxes) > 0
        if self.region is not None:
            persons = self._persons(size, clipped if has_boxes else None)
        count = len(boxes) if persons is None else len(persons)
        joints = None if self.aim is None else self._person_keypoints(flat_inputs, count)
        if joints is not None and self.aim is not None and self.joint_radius is not None:
            persons = []
            for box, rows in zip(clipped, joints, strict=True):
                near = None
                if box is not None:
                    near = joint_neighbourhood(self.aim, size, rows, box, self.joint_radius)
                # No chosen joint labelled in the box: no neighbourhood, nothing to occlude.
                persons.append((None, None) if near is None else (box, near))
        steps: list[PersonStep] = []
        who: list[int] = []
        g = self.generator
        seed = int(torch.randint(0, SEED_HIGH, (), generator=g, dtype=torch.int64).item())
        # Every rank of a distributed run seeds torch alike: mix the rank into the default
        # generator's draws (a generator passed in is the caller's to seed per rank).
        if g is None:
            rng = rank_rng(seed, distributed_rank(self._sender_rank))
        else:
            rng = np.random.default_rng(seed)
        if rng.random() < self.p and not empty:  # as RandomOcclusion draws p: from one stream
            for i in choose_people(count, self.people, rng):
                target = self._policy.draw_degree(rng)
                step_seed = int(rng.integers(0, SEED_HIGH))
                box, region = (clipped[i], None) if persons is None else persons[i]
                points = None if joints is None else joints[i]
                if box is not None:
                    steps.append(PersonStep(box, target, step_seed, region, self.aim, points))
                    who.append(i)
        aimed: list[tuple[int, ...] | None] = [None] * count
        pasted = None
        if steps:
            frame = _first_frame(reference)
            if self.add_people:
                occluder = self._policy.occluder
                occluded, mask, occlusions, pasted = occlude_people_rows(occluder, frame, steps)
            else:
                occluded, mask, occlusions = occlude_people(self._policy.occluder, frame, steps)
            for i, o in zip(who, occlusions, strict=True):
                aimed[i] = o.aimed
        else:
            occluded, mask = None, np.zeros(size, np.bool_)
        params = {
            "steps": steps,
            "mask": mask,
            "boxes": clipped if bboxes is not None and len(bboxes) > 0 else [],
            "size": size,
            "reference": reference,
            "occluded": occluded,
        }
        if persons is not None:
            params["persons"] = persons
            if not has_boxes:  # each region or the whole image is a person: its box
                params["placed"] = [b for b, _ in persons] if self.region else clipped
        if self.aim is not None:
            params["aimed"] = aimed
        if pasted is not None and len(pasted):
            _check_people_keypoints(flat_inputs, pasted)
            params["pasted"] = pasted
            # Each pasted person's occluded person, as a row of the boxes (None without boxes).
            params["owners"] = [who[o] if has_boxes else None for o in pasted.owners]
            params["rows"] = len(bboxes) if has_boxes and bboxes is not None else 0
            # The BoundingBoxes take the rows even with none of their own (then the only rows).
            params["boxed"] = bboxes is not None
        call = _CALL.get()
        if call is not None:
            call["params"] = params
        return params

    def _person_keypoints(self, flat_inputs: list[Any], count: int) -> list[np.ndarray]:
        """Return each person's keypoints for ``aim``: (K, 3) ``x, y, visibility``, or (K, 2)."""
        keypoints = next((x for x in flat_inputs if isinstance(x, tv_tensors.KeyPoints)), None)
        if keypoints is None:
            raise TypeError(
                "Occlude(aim=...) centres each person's shapes on its keypoints: the sample "
                "needs tv_tensors.KeyPoints, (N, K, 2) with one block per row of the "
                "BoundingBoxes, or (K, 2) for one person"
            )
        points = keypoints.detach().as_subclass(torch.Tensor).cpu().to(torch.float64).numpy()
        call = _CALL.get()
        visibility = None if call is None else call.get("visibility")
        if isinstance(visibility, torch.Tensor | np.ndarray) and tuple(visibility.shape) == tuple(
            points.shape[:-1]
        ):
            v = torch.as_tensor(visibility).detach().cpu()
            if not v.is_complex():
                points = np.concatenate([points, v.to(torch.float64).numpy()[..., None]], -1)
        assert self.aim is not None
        return person_keypoints(
            points, count, self.people, "Occlude(aim=...): the KeyPoints",
            joints=self.aim.indices[-1] + 1,
        )  # fmt: skip

    def _region_mask(self, sample: Any) -> tv_tensors.Mask:
        """Return the sample's Mask under the key ``region``."""
        key = str(self.region)
        found = _dicts_holding(sample)
        dicts = [found[tv_tensors.BoundingBoxes]] if tv_tensors.BoundingBoxes in found else []
        dicts += _dicts(sample)
        holder = next((d for d in dicts if key in d), None)
        if holder is None:
            keys = sorted({k for d in dicts for k in d if isinstance(k, str)})
            raise ValueError(
                f"Occlude(region={key!r}) reads the person regions from the sample's {key!r}, "
                f"which it does not have (its dicts' keys: {keys}); pass the masks under that "
                "key, as a tv_tensors.Mask"
            )
        value = holder[key]
        if not isinstance(value, tv_tensors.Mask):
            raise TypeError(
                f"Occlude(region={key!r}): the sample's {key!r} must be a tv_tensors.Mask, "
                f"(N, H, W) or (H, W), so that v2's geometric transforms move it with the "
                f"image; got {type(value).__name__}"
            )
        return value

    def _persons(
        self, size: tuple[int, int], boxes: list[Box | None] | None
    ) -> list[tuple[Box | None, np.ndarray | None]]:
        """Pair the call's region Mask (from :meth:`forward`) with the clipped boxes."""
        call = _CALL.get()
        if call is None or "region" not in call:
            raise ValueError(
                f"Occlude(region={self.region!r}) finds the regions by key: call the transform "
                "on the sample (make_params alone cannot see the keys)"
            )
        value = call["region"]
        name = f"Occlude(region={self.region!r}): the sample's {self.region!r}"
        if value.ndim not in (2, 3):
            raise ValueError(f"{name} must be (N, H, W) or (H, W); got shape {tuple(value.shape)}")
        if value.is_complex() or value.is_floating_point():
            raise TypeError(f"{name} must be of dtype bool or integer (0 and 1); got {value.dtype}")
        array = value.detach().as_subclass(torch.Tensor).cpu().numpy()
        if array.ndim == 3 and array.shape[1:] != size:
            raise ValueError(
                f"{name} must be (N, H, W) with the image's (H, W) = {size}; got shape "
                f"{tuple(array.shape)}"
            )
        regions, single = split_regions(array, size, name)
        return pair_regions(boxes, regions, single, self.people, name)

    def transform(self, inpt: Any, params: dict[str, Any]) -> Any:
        """Occlude an image, paint a mask with ``fill_mask``; pass everything else through."""
        if not params["steps"]:
            return inpt
        pasted: PastedRows | None = params.get("pasted")
        if isinstance(inpt, tv_tensors.Mask):
            painted = self._paint_mask(inpt, params["mask"])
            if (
                pasted is None
                or inpt.ndim != 3
                or not (params["boxed"] and params["rows"] == len(inpt))
            ):
                return painted
            extra = torch.tensor(pasted.masks, device=inpt.device).to(inpt.dtype)
            joined = torch.cat([painted.as_subclass(torch.Tensor), extra])
            return tv_tensors.wrap(joined, like=inpt)
        if isinstance(inpt, tv_tensors.BoundingBoxes):
            return inpt if pasted is None else _boxes_with_people(inpt, pasted)
        if isinstance(inpt, tv_tensors.KeyPoints):
            if pasted is None:
                return inpt
            extra = torch.from_numpy(pasted.keypoints[..., :2].copy())
            extra = extra.to(device=inpt.device, dtype=inpt.dtype)
            return tv_tensors.wrap(torch.cat([inpt.as_subclass(torch.Tensor), extra]), like=inpt)
        if _is_pil(inpt):
            return self._occlude_pil(inpt, params)
        if isinstance(inpt, torch.Tensor) and _is_image(inpt):
            return self._occlude_tensor(inpt, params)
        return inpt

    # -- images and masks ----------------------------------------------------------------------

    def _occlude_tensor(self, inpt: torch.Tensor, params: dict[str, Any]) -> torch.Tensor:
        frames = _frames(inpt)
        out = []
        for i, frame in enumerate(frames):
            if i == 0 and inpt is params["reference"]:
                out.append(params["occluded"])
            else:
                out.append(occlude_people(self._policy.occluder, frame, params["steps"])[0])
        stacked = torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2)
        result = like_input(stacked.reshape(inpt.shape), inpt)
        if isinstance(inpt, tv_tensors.TVTensor):
            return tv_tensors.wrap(result, like=inpt)
        return result

    def _occlude_pil(self, inpt: Any, params: dict[str, Any]) -> Any:
        from PIL import Image

        if inpt is params["reference"]:
            return Image.fromarray(params["occluded"])
        array = _pil_array(inpt)
        return Image.fromarray(occlude_people(self._policy.occluder, array, params["steps"])[0])

    def _paint_mask(self, inpt: tv_tensors.Mask, mask: np.ndarray) -> tv_tensors.Mask:
        if self.fill_mask is None:
            return inpt
        if tuple(inpt.shape[-2:]) != mask.shape:
            raise ValueError(
                f"a Mask of shape {tuple(inpt.shape)} cannot be painted: its last two axes must "
                f"be the image's (H, W) = {mask.shape}"
            )
        _check_value_of(self.fill_mask, inpt.dtype, "fill_mask", "a Mask")
        where = torch.from_numpy(mask).to(inpt.device)
        painted = inpt.as_subclass(torch.Tensor).masked_fill(where, self.fill_mask)
        return tv_tensors.wrap(painted, like=inpt)

    # -- results written into the sample -------------------------------------------------------

    def _write_results(self, out: Any, params: dict[str, Any]) -> Any:
        target = _results_dict(out)
        if target is None:
            if self.return_mask:
                raise ValueError(
                    "Occlude(return_mask=True) writes the mask into the sample, which needs a "
                    "dict: call it on e.g. {'image': ..., 'boxes': ...}, or on (image, target) "
                    "with a dict target holding the BoundingBoxes or KeyPoints"
                )
            return out
        mask = params["mask"]
        pasted: PastedRows | None = params.get("pasted")
        keypoints = next((v for v in target.values() if isinstance(v, tv_tensors.KeyPoints)), None)
        if keypoints is not None:
            points = keypoints.detach().cpu().numpy()
            flags = torch.from_numpy(keypoints_occluded(mask, points.reshape(-1, 2)))
            flags = flags.reshape(keypoints.shape[:-1]).to(keypoints.device)
            # The pasted people's rows, appended by transform(): flagged by what lies ahead.
            own = len(flags) - (0 if pasted is None else len(pasted))
            if pasted is not None:
                flags[own:] = torch.tensor(pasted.covered, device=flags.device)
            previous = target.get(FLAGS_KEY)
            if isinstance(previous, torch.Tensor) and previous.shape == flags[:own].shape:
                flags[:own] |= previous.to(device=flags.device, dtype=torch.bool)
            target[FLAGS_KEY] = flags
            if self.visibility is not None and self.visibility in target:
                values = self._lower_visibility(target[self.visibility], flags[:own])
                if pasted is not None:
                    values = _append_visibility(values, pasted)
                target[self.visibility] = values
            previous_aimed = target.get(AIMED_KEY)
            if (
                pasted is not None
                and isinstance(previous_aimed, torch.Tensor)
                and tuple(previous_aimed.shape) == tuple(flags[:own].shape)
            ):  # an earlier Occlude's aimed joints, in step with the rows: the pasted not aimed
                padding = previous_aimed.new_zeros((len(pasted), *previous_aimed.shape[1:]))
                previous_aimed = torch.cat([previous_aimed, padding])
                target[AIMED_KEY] = previous_aimed
            if "aimed" in params:
                target[AIMED_KEY] = _aimed_flags(params["aimed"], keypoints, previous_aimed)
        # A mask an earlier Occlude returned is kept in step with the image, asked for or not.
        if self.return_mask or OCCLUSION_MASK_KEY in target:
            device = _device(params["reference"])
            previous = target.get(OCCLUSION_MASK_KEY)
            if previous is not None:
                if tuple(previous.shape) != mask.shape:
                    raise ValueError(
                        f"the sample's {OCCLUSION_MASK_KEY!r} has shape {tuple(previous.shape)} "
                        f"but the image is {mask.shape}"
                    )
                mask = mask | np.asarray(torch.as_tensor(previous).detach().cpu(), np.bool_)
            boxes = params["boxes"] or [(0, 0, params["size"][1], params["size"][0])]
            persons = params.get("persons")
            if persons is None:
                degrees = [0.0 if b is None else degree_of_occlusion(mask, b) for b in boxes]
            else:
                degrees = [
                    0.0 if b is None else degree_of_occlusion(mask, b, r) for b, r in persons
                ]
                # A box keeps its degree where its region is empty; without boxes, the
                # region's bounding box (or the whole image) is the person's box.
                placed = params["boxes"] or params.get("placed") or [b for b, _ in persons]
                box_degrees = [0.0 if b is None else degree_of_occlusion(mask, b) for b in placed]
                target[BOX_DEGREE_KEY] = torch.tensor(
                    box_degrees, dtype=torch.float32, device=device
                )
            if pasted is not None and params["boxed"]:  # one degree per row of the boxes
                # Without rows of its own, the whole image's degree gives way to the rows'.
                own_rows = bool(params["rows"])
                degrees = [*(degrees if own_rows else []), *pasted.degrees.tolist()]
                if BOX_DEGREE_KEY in target and persons is not None:
                    extra = torch.tensor(pasted.box_degrees, dtype=torch.float32, device=device)
                    kept = target[BOX_DEGREE_KEY] if own_rows else extra[:0]
                    target[BOX_DEGREE_KEY] = torch.cat([kept, extra])
            target[OCCLUSION_MASK_KEY] = tv_tensors.Mask(torch.from_numpy(mask), device=device)
            target[DEGREE_KEY] = torch.tensor(degrees, dtype=torch.float32, device=device)
        if pasted is not None and params["boxed"]:
            self._append_labels(out, params, pasted)
        return out

    def _append_labels(self, out: Any, params: dict[str, Any], pasted: PastedRows) -> None:
        """Give each ``label_keys`` tensor an entry per pasted person (see ``add_people``)."""
        holder = _dicts_holding(out).get(tv_tensors.BoundingBoxes)
        if holder is None:
            return
        required = self.label_keys is not None
        rows = params["rows"]
        for key in self.label_keys or ("labels",):
            value = holder.get(key)
            if not isinstance(value, torch.Tensor):
                if required:
                    raise ValueError(
                        f"Occlude(label_keys=...) names {key!r}, which the sample's dict holding "
                        f"the BoundingBoxes has no tensor under; keys: {list(holder)}"
                    )
                continue
            if value.ndim == 0 or len(value) != rows:
                raise ValueError(
                    f"Occlude(label_keys=...): the sample's {key!r} must have one entry per box "
                    f"({rows}) to take the pasted people's; got shape {tuple(value.shape)}"
                )
            if self.people_label is None and not rows:
                raise ValueError(
                    f"Occlude(add_people=True) gives each pasted person the occluded person's "
                    f"{key!r}, but the sample's BoundingBoxes have no rows (the whole image was "
                    f"occluded): give Occlude(people_label=...), the pasted people's {key!r}"
                )
            if self.people_label is not None:
                _check_value_of(self.people_label, value.dtype, "people_label", repr(key))
                extra = torch.full(
                    (len(pasted), *value.shape[1:]), self.people_label, device=value.device
                ).to(value.dtype)
            else:
                extra = value[torch.tensor(params["owners"], device=value.device)]
            holder[key] = torch.cat([value, extra])

    def _lower_visibility(self, values: Any, flags: torch.Tensor) -> Any:
        if not isinstance(values, torch.Tensor | np.ndarray):
            raise TypeError(
                f"the sample's {self.visibility!r} must be a tensor or numpy array of one value "
                f"per keypoint; got {type(values).__name__}"
            )
        if tuple(values.shape) != tuple(flags.shape):
            raise ValueError(
                f"the sample's {self.visibility!r} must have the keypoints' shape without the "
                f"last axis, {tuple(flags.shape)}; got {tuple(values.shape)}"
            )
        tensor = torch.as_tensor(values)
        if tensor.is_complex():
            raise TypeError(
                f"the sample's {self.visibility!r} must be bool, integer or float; got "
                f"{tensor.dtype}"
            )
        covered = flags.to(tensor.device)
        if tensor.dtype == torch.bool:
            value = False if self.occluded_value is None else bool(self.occluded_value)
            lowered = torch.where(covered, tensor & value, tensor)
        else:
            limit = COCO_OCCLUDED if self.occluded_value is None else self.occluded_value
            where = f"the sample's {self.visibility!r}"
            _check_value_of(limit, tensor.dtype, "occluded_value", where)
            ceiling = torch.tensor(limit, device=tensor.device).to(tensor.dtype)
            lowered = torch.where(covered, torch.minimum(tensor, ceiling), tensor)
        return lowered.numpy() if isinstance(values, np.ndarray) else lowered


def _check_people_rows(add_people: object, people_label: object, label_keys: object) -> None:
    """Refuse bad values of ``add_people``, ``people_label`` and ``label_keys``."""
    if not isinstance(add_people, bool):
        raise TypeError(f"add_people must be True or False; got {add_people!r}")
    if people_label is not None:
        if not isinstance(people_label, numbers.Real):
            raise TypeError(
                f"people_label must be a number (an int, float or bool, cast to each label "
                f"tensor's dtype) or None (copy the occluded person's); got {people_label!r}"
            )
        if not math.isfinite(people_label):
            raise ValueError(f"people_label must be finite; got {people_label!r}")
    if label_keys is not None:
        if isinstance(label_keys, str) or not isinstance(label_keys, Sequence):
            raise TypeError(
                f"label_keys must be a sequence of sample keys (str), e.g. ('labels',), or "
                f"None; got {label_keys!r}"
            )
        for key in label_keys:
            if not isinstance(key, str):
                raise TypeError(f"label_keys must hold sample keys (str); got {key!r}")
    for name, given in (("people_label", people_label is not None),
                        ("label_keys", label_keys is not None)):  # fmt: skip
        if given and not add_people:
            raise ValueError(f"{name} applies to the rows add_people=True appends: set add_people")


def _check_people_keypoints(flat_inputs: list[Any], pasted: PastedRows) -> None:
    """Refuse KeyPoints that cannot take K rows per pasted person."""
    for x in flat_inputs:
        if isinstance(x, tv_tensors.KeyPoints) and (x.ndim != 3 or x.shape[1] != pasted.joints):
            raise ValueError(
                f"Occlude(add_people=True) appends a block of K = {pasted.joints} keypoints per "
                f"pasted person to (N, K, 2) KeyPoints; the sample's are {tuple(x.shape)} (give "
                f"one person's as (1, K, 2)), or set add_people=False"
            )


def _boxes_with_people(
    boxes: tv_tensors.BoundingBoxes, pasted: PastedRows
) -> tv_tensors.BoundingBoxes:
    """Return ``boxes`` with the pasted people's boxes appended, in their format."""
    extra = tv_tensors.BoundingBoxes(
        torch.from_numpy(pasted.boxes.copy()), format="XYXY", canvas_size=boxes.canvas_size
    )
    if boxes.format != tv_tensors.BoundingBoxFormat.XYXY:
        extra = F.convert_bounding_box_format(extra, new_format=boxes.format)
    extra = extra.as_subclass(torch.Tensor).to(device=boxes.device, dtype=boxes.dtype)
    return tv_tensors.wrap(torch.cat([boxes.as_subclass(torch.Tensor), extra]), like=boxes)


def _append_visibility(values: Any, pasted: PastedRows) -> Any:
    """Return the visibility with a row per pasted person: its COCO ``v`` (bool: ``v == 2``)."""
    tensor = torch.as_tensor(values)
    v = torch.from_numpy(pasted.keypoints[..., 2].copy())
    extra = (v == 2) if tensor.dtype == torch.bool else v.to(tensor.dtype)
    joined = torch.cat([tensor, extra.to(tensor.device)])
    return joined.numpy() if isinstance(values, np.ndarray) else joined


class PerBoxLabels:
    """A ``labels_getter`` for ``v2.SanitizeBoundingBoxes`` that keeps the degrees with their boxes.

    ``v2.SanitizeBoundingBoxes`` drops degenerate boxes (after a crop, say), and with them the
    entries of the tensors its ``labels_getter`` returns; by default only ``"labels"``.
    ``v2.SanitizeBoundingBoxes(labels_getter=PerBoxLabels())`` also drops their
    ``"occlusion_degree"`` entries, so that the degrees keep one entry per remaining box (a
    sample without boxes keeps its one whole-image degree).

    The keypoint flags and the visibility are left alone: they have one row per row of
    ``KeyPoints``, which ``SanitizeBoundingBoxes`` keeps.

    Parameters
    ----------
    *keys : str
        Keys of the per-box tensors to filter too, in the dict holding the ``BoundingBoxes``,
        e.g. ``PerBoxLabels("labels", "iscrowd", "area")``; each must be in the sample. Default:
        ``"labels"`` where the sample has it.

    Examples
    --------
    >>> from torchvision.transforms import v2
    >>> from occluders.torch import Occlude, PerBoxLabels
    >>> pipeline = v2.Compose([
    ...     Occlude(people="all", return_mask=True),
    ...     v2.RandomIoUCrop(),
    ...     v2.SanitizeBoundingBoxes(labels_getter=PerBoxLabels()),
    ... ])
    """

    def __init__(self, *keys: str) -> None:
        for key in keys:
            if not isinstance(key, str):
                raise TypeError(f"PerBoxLabels keys must be str (sample keys); got {key!r}")
        self.keys = keys or ("labels",)
        self._required = bool(keys)

    def __call__(self, inputs: Any) -> tuple[torch.Tensor, ...]:
        """Return the per-box tensors of the sample ``inputs`` (a dict, or ``(image, target)``)."""
        boxes = _dicts_holding(inputs).get(tv_tensors.BoundingBoxes)
        found = []
        for key in self.keys:
            value = None if boxes is None else boxes.get(key)
            if isinstance(value, torch.Tensor):
                found.append(value)
            elif self._required:
                keys = [] if boxes is None else list(boxes)
                raise ValueError(
                    f"PerBoxLabels({', '.join(map(repr, self.keys))}): the sample's dict "
                    f"holding the BoundingBoxes has no tensor under {key!r}; keys: {keys}"
                )
        # Without rows of boxes, Occlude wrote one degree for the whole image: not per box.
        rows = (
            0
            if boxes is None
            else max(len(v) for v in boxes.values() if isinstance(v, tv_tensors.BoundingBoxes))
        )
        results = _results_dict(inputs)
        for key in (DEGREE_KEY, BOX_DEGREE_KEY):
            degrees = None if results is None else results.get(key)
            if rows and isinstance(degrees, torch.Tensor):
                found.append(degrees)
        return tuple(found)

    def __repr__(self) -> str:
        return f"PerBoxLabels({', '.join(map(repr, self.keys))})"


# -- helpers -----------------------------------------------------------------------------------


def _aimed_flags(
    aimed: list[tuple[int, ...] | None], keypoints: torch.Tensor, previous: Any
) -> torch.Tensor:
    """Return the bool flags of the joints aimed at, the keypoints' shape without the last axis.

    Person ``i``'s joints are row ``i`` of (N, K, 2) keypoints; (K, 2) keypoints are the first
    person's. A previous ``Occlude``'s flags of the same shape are kept (an OR).
    """
    shape = tuple(keypoints.shape[:-1])
    flags = torch.zeros(shape, dtype=torch.bool)
    rows = flags if len(shape) == 2 else flags[None]
    for i, joints in enumerate(aimed[: len(rows)]):
        for j in joints or ():
            if j < rows.shape[1]:
                rows[i, j] = True
    flags = flags.to(keypoints.device)
    if isinstance(previous, torch.Tensor) and tuple(previous.shape) == shape:
        flags = flags | previous.to(device=flags.device, dtype=torch.bool)
    return flags


def _is_pil(x: Any) -> bool:
    pil = sys.modules.get("PIL.Image")
    return pil is not None and isinstance(x, pil.Image)


def _is_image(x: Any) -> bool:
    """Tell whether v2 hands ``x`` to a transform as an image (Image, Video, tensor, PIL)."""
    if isinstance(x, tv_tensors.Image | tv_tensors.Video):
        return True
    if isinstance(x, torch.Tensor):
        return not isinstance(x, tv_tensors.TVTensor)
    return _is_pil(x)


def _size(x: Any) -> tuple[int, int]:
    if _is_pil(x):
        return (x.height, x.width)
    if x.ndim < 3:
        raise ValueError(
            f"image tensors must be (C, H, W) or (..., C, H, W); got shape {tuple(x.shape)}"
        )
    check_channels_first(x, "image")
    return (int(x.shape[-2]), int(x.shape[-1]))


def _device(x: Any) -> torch.device:
    return x.device if isinstance(x, torch.Tensor) else torch.device("cpu")


def _pil_array(image: Any) -> np.ndarray:
    if image.mode not in ("L", "RGB", "RGBA"):
        raise TypeError(f"PIL images must be of mode L, RGB or RGBA; got {image.mode!r}")
    return check_image(np.asarray(image))


def _frames(x: torch.Tensor) -> list[np.ndarray]:
    """Return every (H, W, C) frame of a (..., C, H, W) tensor as a numpy image the kinds take."""
    if x.dtype not in IMAGE_DTYPES:
        names = ", ".join(str(d).removeprefix("torch.") for d in IMAGE_DTYPES)
        raise TypeError(f"image tensors must have dtype {names}; got {x.dtype}")
    _check_nonempty(x)
    c, h, w = x.shape[-3:]
    flat = x.detach().as_subclass(torch.Tensor).reshape(-1, c, h, w).cpu()
    if x.dtype in WIDENED_DTYPES:
        flat = flat.to(torch.float32)
    array = flat.permute(0, 2, 3, 1).numpy()
    return [np.ascontiguousarray(frame) for frame in array]


def _check_value_of(value: float, dtype: torch.dtype, name: str, where: str) -> None:
    """:func:`occluders.core.params.check_fits` for a tensor's dtype."""
    if not dtype.is_floating_point and dtype != torch.bool:
        check_fits(value, torch.empty((), dtype=dtype).numpy().dtype, name, where)


def _check_nonempty(x: torch.Tensor) -> None:
    if 0 in x.shape[-3:]:
        raise ValueError(
            f"image tensors must have C, H and W of at least 1; got {tuple(x.shape)} (an empty "
            "batch, (0, C, H, W), passes through)"
        )


def _first_frame(x: Any) -> np.ndarray:
    if _is_pil(x):
        return _pil_array(x)
    _size(x)
    _check_nonempty(x)
    return _frames(x[(0,) * (x.ndim - 3)] if x.ndim > 3 else x)[0]


def _pixel_boxes(bboxes: tv_tensors.BoundingBoxes) -> list[tuple[float, float, float, float]]:
    """Return every row as an axis-aligned pixel box (x0, y0, x1, y1), x1 and y1 exclusive."""
    return [tuple(row) for row in xyxy_boxes(bboxes).cpu().tolist()]


def _clip(box: Sequence[float] | None, size: tuple[int, int], i: int) -> Box | None:
    """Clip box ``i`` to the image; None for a box that covers no pixel (after a crop, say).

    An empty box (``x1 == x0``, as a crop or ``ClampBoundingBoxes`` leaves one) is no person
    to occlude; a reversed one (``x1 < x0`` or ``y1 < y0``) is an error, as everywhere else.
    """
    if box is not None and not all(math.isfinite(v) for v in box):
        raise ValueError(f"boxes[{i}] = {tuple(box)} has a coordinate that is not finite")
    if box is not None and (box[2] < box[0] or box[3] < box[1]):
        raise ValueError(
            f"boxes[{i}] = {tuple(box)} is reversed: it needs x1 >= x0 and y1 >= y0 "
            f"(x0, y0, x1, y1; an empty box, x1 == x0 or y1 == y0, is skipped)"
        )
    try:
        return clip_box(box, size)
    except ValueError:
        if box is None:
            raise
        return None


def _results_dict(out: Any) -> dict[str, Any] | None:
    """Return the output dict holding the KeyPoints, else the BoundingBoxes, else the top one."""
    found = _dicts_holding(out)
    for kind in (tv_tensors.KeyPoints, tv_tensors.BoundingBoxes):
        if kind in found:
            return found[kind]
    return out if type(out) in _DICTS else None


def _dicts(out: Any) -> list[dict[str, Any]]:
    """Return every dict of the sample, depth first, in the order v2 lists the sample's leaves."""
    found: list[dict[str, Any]] = []

    def visit(node: Any, depth: int) -> None:
        if depth > 16:
            return
        if type(node) in _DICTS:
            found.append(node)
            children = node.values()
        elif type(node) in (list, tuple):
            children = node
        else:
            return
        for child in children:
            visit(child, depth + 1)

    visit(out, 0)
    return found


def _dicts_holding(out: Any) -> dict[type, dict[str, Any]]:
    """Return the first dict of the sample holding KeyPoints, and the first holding boxes."""
    found: dict[type, dict[str, Any]] = {}

    def visit(node: Any, depth: int) -> None:
        if depth > 16:
            return
        if type(node) in _DICTS:
            for kind in (tv_tensors.KeyPoints, tv_tensors.BoundingBoxes):
                if kind not in found and any(isinstance(v, kind) for v in node.values()):
                    found[kind] = node
            children = node.values()
        elif type(node) in (list, tuple):
            children = node
        else:
            return
        for child in children:
            visit(child, depth + 1)

    visit(out, 0)
    return found


__all__ = [
    "AIMED_KEY",
    "BOX_DEGREE_KEY",
    "DEGREE_KEY",
    "FLAGS_KEY",
    "OCCLUSION_MASK_KEY",
    "Occlude",
    "PerBoxLabels",
]
