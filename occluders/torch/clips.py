"""``OccludeClip``: a ``tv_tensors.Video`` occluded as one coherent clip, a v2 transform.

:class:`~occluders.torch.Occlude` gives every frame of a ``Video`` the same occlusion, as v2
transforms apply one set of parameters to a whole sample. :class:`OccludeClip` instead occludes
the video as a clip (:class:`occluders.ClipOccluder`): the shapes are drawn once and move
through it by a *motion*, and every frame meets its degree in its own person box. It is a
transform of its own, so that ``Occlude``'s options (people, regions, aim, pasted people as
rows) need not say what they mean for a clip.

The clip runs on (T, H, W, C) numpy arrays on the CPU; a video on another device is copied to
the CPU and back.
"""

from __future__ import annotations

import contextvars
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torchvision import tv_tensors
from torchvision.transforms import v2

from ..adapters import (
    DEGREE_KEY,
    FLAGS_KEY,
    OCCLUSION_MASK_KEY,
    KindSpec,
    check_kind,
    clip_boxes,
    clip_keypoint_flags,
    clip_occluder,
    lower_visibility,
    occlude_clip_frames,
)
from ..core.fill import Fill, FillSpec
from ..core.occluder import Occluding
from ..core.occlusion import check_fraction
from ..core.policy import build_occluder
from ..video import ClipDegree, ClipOcclusion, check_clip_degree
from .boxes import check_canvas, xyxy_boxes
from .ranks import SEED_HIGH, distributed_rank, rank_rng
from .tensors import check_no_grad, like_input
from .transforms import _frames, _results_dict

_CALL: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar(
    "occluders_torch_occlude_clip_call", default=None
)


class OccludeClip(v2.Transform):
    """Occlude a ``tv_tensors.Video`` as one clip: a ``torchvision.transforms.v2`` transform.

    With probability ``p`` per call, the video is occluded by :class:`occluders.ClipOccluder`:
    the kind's shapes and fill are drawn once and move through the clip by ``motion``, and each
    frame ``t`` meets its degree in its own person box, row ``t`` of the sample's
    ``BoundingBoxes``. Otherwise the sample is returned unchanged (and, with ``return_mask``,
    an all-False mask and zero degrees).

    The sample holds one ``tv_tensors.Video``, ``(T, C, H, W)`` or ``(1, T, C, H, W)``, of
    dtype uint8, uint16, float32 or float64 (returned in its dtype, on its device, in its
    shape and memory layout), and optionally:

    * ``BoundingBoxes`` with T rows, row ``t`` the person's box in frame ``t``, in any format,
      with the video's ``canvas_size``; one row is the box of every frame; none (or no rows),
      the whole frame. Any other number of rows is a ``ValueError``. They come back unchanged;
    * ``KeyPoints`` ``(T, K, 2)``, frame ``t``'s in row ``t`` (else a ``ValueError``), with the
      visibility tensor ``(T, K)`` under the key ``visibility`` next to them.

    Results are written into the sample's dict that holds the ``KeyPoints`` (else the one
    holding the ``BoundingBoxes``, else the sample itself), as :class:`Occlude` writes them:

    * ``"keypoints_occluded"``: bool ``(T, K)``, True where frame ``t``'s occlusion covers
      keypoint ``k`` of frame ``t``;
    * the visibility, lowered where covered: ``min(v, occluded_value)`` (COCO's 1 by default;
      0 stays 0), a bool field False;
    * with ``return_mask=True``, ``"occlusion_mask"`` (``tv_tensors.Mask``, bool ``(T, H,
      W)``) and ``"occlusion_degree"`` (float32 ``(T,)``, the degree of frame ``t``'s mask in
      its box).

    Parameters
    ----------
    kind : str, list of str or occluder
        ``"circles"``, ``"rectangle"``, ``"rectangles"``, ``"bars"``, ``"objects"`` (needs
        ``bank``), ``"mixture"`` (one kind drawn per clip) or a list of them; or an occluder
        object of those kinds (a ``Mixture`` of them too). Other kinds (people, one's own) are
        refused with a ``TypeError`` naming ``kind``. Default ``"mixture"``.
    degree : float, (float, float), "ramp", Ramp or numpy.ndarray
        The degree of each frame (see :data:`occluders.video.ClipDegree`): a number, a range
        drawn once per clip, ``"ramp"`` or an :class:`occluders.Ramp`, or a ``(T,)`` array of
        one degree per frame. Default (0.0, 0.7).
    p : float
        Probability of occluding a clip. Default 0.5.
    bank, fill, kind_params
        As for :class:`Occlude`.
    motion : str
        How the shapes move: ``"static"``, ``"drift"`` (default), ``"enter"``, ``"pass"`` or
        ``"follow"`` (see :mod:`occluders.video`).
    speed : float or (float, float)
        Speed bounds in pixels per frame, drawn per clip. Default (1, 4).
    visibility : str or None
        Key of the visibility tensor next to the ``KeyPoints``. Default ``"visibility"``.
    occluded_value : float, optional
        Visibility given to covered keypoints. Default None: COCO's rule.
    return_mask : bool
        Add ``"occlusion_mask"`` and ``"occlusion_degree"``. Default False.
    generator : torch.Generator, optional
        Source of the randomness, as for :class:`Occlude`: each call draws one seed from it
        (``torch.randint(0, 2**63 - 1)``), then ``p`` and the clip's own integer seed from a
        numpy generator of that seed (the rank mixed in with the default generator); the clip
        is what ``ClipOccluder(...)(frames, boxes, degree=degree, rng=that_seed)`` gives.

    Examples
    --------
    >>> import torch
    >>> from torchvision import tv_tensors
    >>> from occluders.torch import OccludeClip
    >>> video = tv_tensors.Video(torch.full((8, 3, 96, 96), 200, dtype=torch.uint8))
    >>> boxes = tv_tensors.BoundingBoxes([[8 + t, 8, 72 + t, 88] for t in range(8)],
    ...                                  format="XYXY", canvas_size=(96, 96))
    >>> t = OccludeClip(kind="circles", degree=0.3, p=1.0, motion="drift", return_mask=True)
    >>> out = t({"video": video, "boxes": boxes})
    >>> [round(d, 2) for d in out["occlusion_degree"].tolist()] == [0.3] * 8
    True
    """

    def __init__(
        self,
        kind: KindSpec = "mixture",
        degree: ClipDegree = (0.0, 0.7),
        p: float = 0.5,
        bank: str | os.PathLike[str] | None = None,
        fill: FillSpec | Fill = "black",
        *,
        motion: str = "drift",
        speed: float | Sequence[float] = (1.0, 4.0),
        visibility: str | None = "visibility",
        occluded_value: float | None = None,
        return_mask: bool = False,
        kind_params: dict[str, dict[str, Any]] | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        if visibility is not None and not isinstance(visibility, str):
            raise TypeError(f"visibility must be a sample key (str) or None; got {visibility!r}")
        if occluded_value is not None and (
            isinstance(occluded_value, bool) or not isinstance(occluded_value, int | float)
        ):
            raise TypeError(f"occluded_value must be a number or None; got {occluded_value!r}")
        if not isinstance(return_mask, bool):
            raise TypeError(f"return_mask must be True or False; got {return_mask!r}")
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(
                f"generator must be a torch.Generator or None; got {type(generator).__name__}"
            )
        check_kind(kind, bank=bank, kind_params=kind_params, fill=fill)
        listed = isinstance(kind, Sequence) and not isinstance(kind, str)
        self.kind: KindSpec = tuple(kind) if listed else kind  # type: ignore[arg-type]
        self.bank = None if bank is None else os.fspath(bank)
        self.fill = fill
        self.kind_params = kind_params
        if isinstance(degree, list):
            degree = tuple(degree)
        self.degree: ClipDegree = check_clip_degree(degree)
        self.p = check_fraction(p, "p")
        self.motion = motion
        self.speed: Any = speed
        self.visibility = visibility
        self.occluded_value = occluded_value
        self.return_mask = return_mask
        self.generator = generator
        self._sender_rank = 0
        self._build()
        self.speed = self._clipper.speed  # validated and normalised to (lo, hi)

    def _build(self) -> None:
        if isinstance(self.kind, Occluding):
            occluder: Occluding = self.kind
        else:
            occluder = build_occluder(self.kind, self.bank, self.fill, self.kind_params)
        self._clipper = clip_occluder(occluder, self.motion, self.speed)

    def extra_repr(self) -> str:
        """Return the arguments shown in the ``repr``, an occluder object or a Ramp among them."""
        shown = [super().extra_repr()]
        if isinstance(self.kind, Occluding):
            shown.insert(0, f"kind={self.kind!r}")
        if not isinstance(self.degree, int | float | tuple | str):
            shown.append(f"degree={self.degree!r}")
        return ", ".join(x for x in shown if x)

    def __getstate__(self) -> dict[str, Any]:
        # Rebuilt on unpickling: an objects bank reopens in the worker instead of being copied.
        state = self.__dict__.copy()
        state.pop("_clipper", None)
        state["_sender_rank"] = distributed_rank(self._sender_rank)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self._build()

    # -- the v2 protocol -----------------------------------------------------------------------

    def forward(self, *inputs: Any) -> Any:
        """Occlude the sample's video and write the flags, visibility and masks into it."""
        call: dict[str, Any] = {}
        token = _CALL.set(call)
        try:
            out = super().forward(*inputs)
        finally:
            _CALL.reset(token)
        return self._write_results(out, call["params"]) if "params" in call else out

    def make_params(self, flat_inputs: list[Any]) -> dict[str, Any]:
        """Check the sample, draw ``p`` and the clip's seed, and occlude the clip.

        Returns
        -------
        dict
            ``"video"`` (the input occluded), ``"size"`` (H, W), ``"frames"`` (T), ``"seed"``
            (the clip's integer seed, None when ``p`` skipped it) and ``"clip"`` (the
            :class:`~occluders.ClipOcclusion`, None when skipped).
        """
        videos = [x for x in flat_inputs if isinstance(x, tv_tensors.Video)]
        if not videos:
            raise TypeError(
                "OccludeClip occludes a tv_tensors.Video, (T, C, H, W): the sample has none "
                "(for images, use Occlude)"
            )
        if len(videos) > 1:
            raise ValueError(
                f"OccludeClip occludes one tv_tensors.Video per sample; got {len(videos)}"
            )
        video = videos[0]
        if not (video.ndim == 4 or (video.ndim == 5 and video.shape[0] == 1)):
            raise ValueError(
                f"the sample's Video must be (T, C, H, W) or (1, T, C, H, W); got shape "
                f"{tuple(video.shape)}"
            )
        check_no_grad(video)
        frames = np.stack(_frames(video))  # (T, H, W, C), as the kinds take frames
        t, size = len(frames), (int(video.shape[-2]), int(video.shape[-1]))
        for x in flat_inputs:
            check_canvas(x, size)
        bboxes = next((x for x in flat_inputs if isinstance(x, tv_tensors.BoundingBoxes)), None)
        rows = None if bboxes is None else xyxy_boxes(bboxes).cpu().numpy()
        boxes = clip_boxes(rows, t, size, "the sample's BoundingBoxes")
        keypoints = next((x for x in flat_inputs if isinstance(x, tv_tensors.KeyPoints)), None)
        if keypoints is not None and (keypoints.ndim != 3 or keypoints.shape[0] != t):
            raise ValueError(
                f"the sample's KeyPoints must be (T, K, 2), one block of K per frame (T = {t}); "
                f"got shape {tuple(keypoints.shape)}"
            )
        g = self.generator
        seed = int(torch.randint(0, SEED_HIGH, (), generator=g, dtype=torch.int64).item())
        # Every rank of a distributed run seeds torch alike: the rank is mixed into the default
        # generator's draws (a generator passed in is the caller's to seed per rank).
        rng = rank_rng(seed, distributed_rank(self._sender_rank)) if g is None else None
        rng = np.random.default_rng(seed) if rng is None else rng
        clip_seed: int | None = None
        result: ClipOcclusion | None = None
        if rng.random() < self.p:
            clip_seed = int(rng.integers(0, SEED_HIGH))
            squeezed = frames[..., 0] if frames.shape[-1] == 1 else frames
            try:
                result = occlude_clip_frames(self._clipper, squeezed, boxes, self.degree, clip_seed)
            except ValueError as e:
                if str(e).startswith("boxes"):
                    raise ValueError(f"the sample's BoundingBoxes: {e}") from None
                raise
        params = {"video": video, "size": size, "frames": t, "seed": clip_seed, "clip": result}
        call = _CALL.get()
        if call is not None:
            call["params"] = params
        return params

    def transform(self, inpt: Any, params: dict[str, Any]) -> Any:
        """Return the occluded video for the sample's video; pass everything else through."""
        result: ClipOcclusion | None = params["clip"]
        if result is None or inpt is not params["video"]:
            return inpt
        images = result.images if result.images.ndim == 4 else result.images[..., None]
        stacked = torch.from_numpy(images).permute(0, 3, 1, 2)
        out = like_input(stacked.reshape(inpt.shape).to(inpt.dtype), inpt)
        return tv_tensors.wrap(out, like=inpt)

    # -- results written into the sample -------------------------------------------------------

    def _write_results(self, out: Any, params: dict[str, Any]) -> Any:
        target = _results_dict(out)
        if target is None:
            if self.return_mask:
                raise ValueError(
                    "OccludeClip(return_mask=True) writes the masks into the sample, which needs "
                    "a dict: call it on e.g. {'video': ..., 'boxes': ...}"
                )
            return out
        result: ClipOcclusion | None = params["clip"]
        t, (h, w) = params["frames"], params["size"]
        device = params["video"].device
        keypoints = next((v for v in target.values() if isinstance(v, tv_tensors.KeyPoints)), None)
        if keypoints is not None:
            points = keypoints.detach().as_subclass(torch.Tensor).cpu().numpy()
            if result is None:
                flags = np.zeros(points.shape[:-1], np.bool_)
            else:
                flags = clip_keypoint_flags(result, points, "the sample's KeyPoints")
            target[FLAGS_KEY] = torch.from_numpy(flags).to(keypoints.device)
            if self.visibility is not None and self.visibility in target:
                target[self.visibility] = self._lowered(target[self.visibility], flags)
        if self.return_mask:
            masks = np.zeros((t, h, w), np.bool_) if result is None else result.masks
            degrees = np.zeros(t) if result is None else result.degrees
            target[OCCLUSION_MASK_KEY] = tv_tensors.Mask(torch.from_numpy(masks), device=device)
            target[DEGREE_KEY] = torch.tensor(degrees, dtype=torch.float32, device=device)
        return out

    def _lowered(self, values: Any, flags: np.ndarray) -> Any:
        """Return the visibility ``values`` (T, K), lowered where ``flags`` is True."""
        if not isinstance(values, torch.Tensor | np.ndarray):
            raise TypeError(
                f"the sample's {self.visibility!r} must be a tensor or numpy array of one value "
                f"per keypoint; got {type(values).__name__}"
            )
        if tuple(values.shape) != flags.shape:
            raise ValueError(
                f"the sample's {self.visibility!r} must have the keypoints' shape without the "
                f"last axis, {flags.shape}; got {tuple(values.shape)}"
            )
        if not flags.any():
            return values
        where = f"the sample's {self.visibility!r}"
        if isinstance(values, np.ndarray):
            return lower_visibility(values, flags, self.occluded_value, where)
        array = values.detach().cpu().numpy()
        lowered = lower_visibility(array, flags, self.occluded_value, where)
        return torch.from_numpy(lowered).to(values.device)


__all__ = ["OccludeClip"]
