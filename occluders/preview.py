"""Preview grids: one image showing several occluder kinds at several degrees, or a pipeline.

Keypoint files (``occluders preview --keypoints FILE``) are in pixels of the input image, as

* JSON: a list of rows ``[x, y]`` or ``[x, y, v]``; or a flat COCO list
  ``[x1, y1, v1, x2, y2, v2, ...]``; or an object with either under ``"keypoints"`` (a COCO
  annotation works as is);
* CSV (any other suffix): one keypoint per line, ``x,y`` or ``x,y,v``; a first line that is not
  numeric is a header and is skipped.

``v`` follows COCO: 0 means not labelled (not drawn), anything else is drawn. Drawn keypoints
are cyan dots where visible and red crosses where the occlusion covers them.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from skimage import data

from .core.aim import Aim, check_joint_radius
from .core.occluder import prepare_region
from .core.occlusion import Box, clip_box, keypoints_occluded

DEFAULT_IMAGE_BOX: Box = (18, 12, 368, 512)
"""Person box of :func:`default_image` (scikit-image's astronaut photograph), x1/y1 exclusive."""

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_BOX_COLOUR = (0, 220, 0)
_TEXT_COLOUR = (20, 20, 20)
_BACKGROUND = 255
_MASK_COLOUR = np.array([255, 0, 255], np.float32)
_MASK_ALPHA = 0.55
_REGION_COLOUR = (255, 220, 0)
_PASTED_COLOUR = (40, 200, 60)
_VISIBLE_COLOUR = (0, 200, 255)
_OCCLUDED_COLOUR = (235, 30, 30)


def default_image() -> tuple[np.ndarray, Box]:
    """Return the embedded default: the astronaut photograph (512x512 RGB) and its person box."""
    return data.astronaut(), DEFAULT_IMAGE_BOX


def _text(canvas: np.ndarray, text: str, x: int, y: int, scale: float = 0.5) -> None:
    cv2.putText(canvas, text, (x, y), _FONT, scale, _TEXT_COLOUR, 1, cv2.LINE_AA)


def _fit(image: np.ndarray, box: Box, side: int) -> tuple[np.ndarray, Box]:
    """Resize ``image`` so that its longer side is ``side``; scale ``box`` with it."""
    h, w = image.shape[:2]
    f = side / max(h, w)
    size = (max(round(w * f), 1), max(round(h * f), 1))
    interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    small = cv2.resize(image, size, interpolation=interp)
    return small, tuple(round(v * f) for v in box)


def to_rgb8(image: np.ndarray) -> np.ndarray:
    """Convert an image of any supported dtype and channel count to uint8 RGB for display."""
    if image.dtype != np.uint8:
        top = 65535.0 if image.dtype == np.uint16 else 1.0
        image = np.clip(image.astype(np.float64) / top * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if image.ndim == 2:
        image = image[..., None]
    c = image.shape[2]
    if c == 1:
        return np.repeat(image, 3, axis=2)
    if c == 2:
        return np.concatenate([image, image[..., :1]], axis=2)
    return np.ascontiguousarray(image[..., :3])


def load_keypoints(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a keypoint file (JSON or CSV, see the module docstring) as an (N, 3) array ``x, y, v``.

    Raises
    ------
    ValueError
        If the file is not in one of the formats, or holds a non-finite coordinate.
    OSError
        If it cannot be read.
    """
    path = Path(path)
    text = path.read_text()
    if path.suffix.lower() == ".json":
        try:
            content: Any = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"keypoint file {str(path)!r} is not valid JSON: {e}") from e
        if isinstance(content, dict):
            if "keypoints" not in content:
                raise ValueError(f"keypoint file {str(path)!r}: the object has no 'keypoints' key")
            content = content["keypoints"]
        rows = _json_rows(content, path)
    else:
        rows = _csv_rows(text, path)
    if not rows and path.suffix.lower() != ".json":  # JSON's [] says "no keypoints" explicitly
        raise ValueError(
            f"keypoint file {str(path)!r} holds no keypoints (expected JSON rows [x, y(, v)], a "
            "flat COCO list, or CSV lines x,y(,v))"
        )
    out = np.full((len(rows), 3), 2.0)
    for i, row in enumerate(rows):
        out[i, : len(row)] = row
    if not np.isfinite(out).all():
        raise ValueError(f"keypoint file {str(path)!r} holds a non-finite value")
    return out


def _json_rows(content: Any, path: Path) -> list[list[float]]:
    def bad() -> ValueError:
        return ValueError(
            f"keypoint file {str(path)!r} must hold rows [x, y] or [x, y, v], or a flat list "
            "x1, y1, v1, x2, ... (COCO)"
        )

    if not isinstance(content, list):
        raise bad()
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in content):
        if len(content) % 3:
            raise bad()
        return [list(map(float, content[i : i + 3])) for i in range(0, len(content), 3)]
    rows = []
    for row in content:
        if (
            not isinstance(row, list)
            or len(row) not in (2, 3)
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
        ):
            raise bad()
        rows.append([float(v) for v in row])
    return rows


def _csv_rows(text: str, path: Path) -> list[list[float]]:
    rows = []
    for n, row in enumerate(csv.reader(text.splitlines())):
        cells = [c.strip() for c in row if c.strip()]
        if not cells:
            continue
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if n == 0:
                continue  # a header
            raise ValueError(
                f"keypoint file {str(path)!r}, line {n + 1}: expected numbers x,y[,v]; got {row!r}"
            ) from None
        if len(values) not in (2, 3):
            raise ValueError(
                f"keypoint file {str(path)!r}, line {n + 1}: expected x,y or x,y,v; got {row!r}"
            )
        rows.append(values)
    return rows


def _decorate(
    small: np.ndarray,
    scale: float,
    box: Sequence[float] | None,
    mask: np.ndarray | None,
    keypoints: np.ndarray | None,
    flags: np.ndarray | None,
    region: np.ndarray | None = None,
) -> np.ndarray:
    """Draw the mask overlay, the person box, the region's outline and keypoints on a cell."""
    small = np.ascontiguousarray(small)
    if mask is not None:
        m = cv2.resize(
            mask.astype(np.uint8), small.shape[1::-1], interpolation=cv2.INTER_NEAREST
        ).astype(bool)
        tinted = small[m].astype(np.float32) * (1 - _MASK_ALPHA) + _MASK_COLOUR * _MASK_ALPHA
        small[m] = tinted.astype(np.uint8)
    if region is not None:
        inside = cv2.resize(
            region.view(np.uint8), small.shape[1::-1], interpolation=cv2.INTER_NEAREST
        )
        contours, _ = cv2.findContours(inside, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(small, contours, -1, _REGION_COLOUR, 1, cv2.LINE_AA)
    if box is not None:
        sbox = [round(v * scale) for v in box]
        cv2.rectangle(small, sbox[:2], (sbox[2] - 1, sbox[3] - 1), _BOX_COLOUR, 2)
    if keypoints is not None:
        if flags is None:
            flags = np.zeros(len(keypoints), bool)
        r = max(2, round(max(small.shape[:2]) / 80))
        for (x, y, v), hidden in zip(keypoints, flags, strict=True):
            if v == 0:
                continue
            c = (round(x * scale), round(y * scale))
            if hidden:
                cv2.line(small, (c[0] - r, c[1] - r), (c[0] + r, c[1] + r), _OCCLUDED_COLOUR, 2)
                cv2.line(small, (c[0] - r, c[1] + r), (c[0] + r, c[1] - r), _OCCLUDED_COLOUR, 2)
            else:
                cv2.circle(small, c, r + 1, (255, 255, 255), -1, cv2.LINE_AA)
                cv2.circle(small, c, r, _VISIBLE_COLOUR, -1, cv2.LINE_AA)
    return small


def _pasted_keypoints(small: np.ndarray, scale: float, keypoints: np.ndarray) -> None:
    """Draw a pasted person's visible keypoints (v = 2) as green dots on a cell."""
    r = max(2, round(max(small.shape[:2]) / 100))
    for x, y, v in keypoints:
        if v == 2:
            c = (round(x * scale), round(y * scale))
            cv2.circle(small, c, r + 1, (255, 255, 255), -1, cv2.LINE_AA)
            cv2.circle(small, c, r, _PASTED_COLOUR, -1, cv2.LINE_AA)


def _keypoint_caption(keypoints: np.ndarray | None, flags: np.ndarray | None) -> str:
    if keypoints is None:
        return ""
    if flags is None:
        flags = np.zeros(len(keypoints), bool)
    labelled = keypoints[:, 2] != 0
    return f"  kp {int(flags[labelled].sum())}/{int(labelled.sum())}"


def _canvas(rows: int, cols: int, ch: int, cw: int, label_w: int) -> tuple[np.ndarray, tuple]:
    header_h, caption_h, pad = 28, 22, 6
    grid = np.full(
        (header_h + rows * (ch + caption_h + pad), label_w + cols * (cw + pad), 3),
        _BACKGROUND,
        np.uint8,
    )
    return grid, (header_h, caption_h, pad)


def preview_grid(
    image: np.ndarray,
    bbox: Sequence[float] | None,
    occluders: Sequence[tuple[str, Any]],
    degrees: Sequence[float],
    seed: int = 0,
    cell: int = 256,
    *,
    show_mask: bool = False,
    keypoints: np.ndarray | None = None,
    progress: bool = False,
    region: np.ndarray | None = None,
    aim: Aim | None = None,
    joint_radius: float | None = None,
) -> np.ndarray:
    """Render a grid: rows are occluders, columns are target degrees.

    Each cell shows the occluded image with the person box drawn and is labelled with the
    target and the achieved degree. Cell ``(row, col)`` uses the generator
    ``numpy.random.default_rng((seed, row, col))``, so a cell does not change when other rows
    or columns are added.

    Parameters
    ----------
    image : numpy.ndarray
        Any image the occluders accept.
    bbox : sequence of 4 numbers or None
        Person box ``(x0, y0, x1, y1)``, exclusive ends; None for the whole image.
    occluders : sequence of (str, occluder)
        Row label and occluder (anything called as ``occ(image, bbox, degree=, rng=)``).
    degrees : sequence of float
        Target degrees, one column each.
    seed : int
        Base seed.
    cell : int
        Longer side of each cell's image, in pixels.
    show_mask : bool
        Tint the occluded pixels (the occlusion mask) in magenta.
    keypoints : numpy.ndarray, optional
        (N, 3) ``x, y, v`` in pixels of ``image`` (see :func:`load_keypoints`); drawn as cyan
        dots, or red crosses where occluded; ``v == 0`` is not drawn. The visible keypoints of
        the people an :class:`~occluders.People` occluder pasted are drawn as green dots.
    progress : bool
        Show a progress bar over the cells on stderr.
    region : numpy.ndarray, optional
        Bool (or 0/1) ``(H, W)`` mask of the person: each degree is then of the region's
        pixels (``region=`` of the occluders), its outline is drawn in yellow and the caption
        gives the region's and the box's degree. The shapes are placed over ``bbox`` (which
        the region must lie inside) or, if it is None, over the region's bounding box.
    aim : occluders.Aim, optional
        Centre the shapes on these joints of ``keypoints`` (:class:`~occluders.Aim`).
    joint_radius : float, optional
        With ``aim``: each degree is of the aimed joints' neighbourhood, discs of this radius
        in box heights (:meth:`~occluders.Aim.region`), drawn as a region is; not with
        ``region``.

    Returns
    -------
    numpy.ndarray
        The grid as a uint8 RGB image.
    """
    from tqdm import tqdm

    joint_radius = check_joint_radius(joint_radius, aim, region)
    if aim is not None:
        if keypoints is None:
            raise ValueError("aim centres the shapes on joints of keypoints: give keypoints too")
        if joint_radius is not None:
            box = clip_box(bbox, image.shape)
            region = aim.region(image.shape, keypoints, box, radius=joint_radius)
    on_region: dict[str, Any]
    if region is None:
        box, on_region = clip_box(bbox, image.shape), {}
    else:
        box, region = prepare_region(image, bbox, region)
        on_region = {"region": region}
    if aim is not None:
        on_region.update(aim=aim, keypoints=keypoints)
    # Wide enough for the longest row label (at least 110 px, as for the kind names).
    label_w = max(
        [110, *(cv2.getTextSize(name, _FONT, 0.5, 1)[0][0] + 14 for name, _ in occluders)]
    )
    first, _ = _fit(to_rgb8(image), box, cell)
    ch, cw = first.shape[:2]
    scale = cw / image.shape[1]
    grid, (header_h, caption_h, pad) = _canvas(len(occluders), len(degrees), ch, cw, label_w)
    for c, degree in enumerate(degrees):
        _text(grid, f"degree {degree:.0%}", label_w + c * (cw + pad) + 4, header_h - 9)
    bar = tqdm(total=len(occluders) * len(degrees), unit="cell", disable=not progress)
    for r, (name, occluder) in enumerate(occluders):
        top = header_h + r * (ch + caption_h + pad)
        _text(grid, name, 6, top + caption_h + ch // 2)
        for c, degree in enumerate(degrees):
            bar.update()
            rng = np.random.default_rng((seed, r, c))
            res = occluder(image, box, degree=degree, rng=rng, **on_region)
            small, _ = _fit(to_rgb8(res.image), res.box, cell)
            flags = None if keypoints is None else res.occluded(keypoints)
            mask = res.mask if show_mask else None
            small = _decorate(small, scale, res.box, mask, keypoints, flags, region)
            if keypoints is not None:  # and those of the people a People occluder pasted
                for person in getattr(res, "pasted", ()):
                    _pasted_keypoints(small, scale, person.keypoints)
            left = label_w + c * (cw + pad)
            achieved = (
                f"achieved {res.degree:.1%}"
                if region is None
                else f"region {res.degree:.1%}, box {res.box_degree:.1%}"
            )
            caption = f"{achieved}{_keypoint_caption(keypoints, flags)}"
            _text(grid, caption, left + 4, top + caption_h - 7, 0.45)
            grid[top + caption_h : top + caption_h + ch, left : left + cw] = small
    bar.close()
    return grid


# -- albumentations pipelines -----------------------------------------------------------------


def load_pipeline(path: str | os.PathLike[str]) -> Any:
    """Load a pipeline saved with ``albumentations.save`` (YAML for .yaml/.yml, else JSON).

    Imports :mod:`occluders.albumentations` first, so ``Occlude`` transforms load.

    Raises
    ------
    ValueError
        If the file is not a saved albumentations pipeline.
    """
    os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")  # no network check at import
    import albumentations as A
    import yaml  # albumentations' own dependency, for its YAML files

    from . import albumentations as _plugin  # noqa: F401  (registers Occlude)

    path = Path(path)
    data_format = "yaml" if path.suffix.lower() in (".yaml", ".yml") else "json"
    if path.is_dir():
        raise ValueError(f"{str(path)!r} is a directory, not a pipeline file")
    if not path.is_file():
        raise ValueError(f"pipeline file {str(path)!r} does not exist")
    try:
        return A.load(str(path), data_format=data_format)
    except (KeyError, TypeError, AttributeError, ValueError, RecursionError, yaml.YAMLError) as e:
        raise ValueError(
            f"cannot load the albumentations pipeline {str(path)!r} ({data_format}): {e!r}"
        ) from e


def _occluders_in(transform: Any) -> list[Any]:
    from .albumentations import Occlude

    if isinstance(transform, Occlude):
        return [transform]
    return [t for child in getattr(transform, "transforms", ()) for t in _occluders_in(child)]


_V_FIELD = "_preview_v"  # carries each keypoint's v through the pipeline


def _format_key() -> str:
    """Return the name of the coordinate format argument of BboxParams and KeypointParams."""
    from .albumentations import ALBUMENTATIONSX  # AlbumentationsX renamed it coord_format

    return "coord_format" if ALBUMENTATIONSX else "format"


def _as_preview_pipeline(loaded: Any) -> tuple[Any, list[Any]]:
    """Rebuild ``loaded`` with pixel boxes and xy keypoints, returning the occlusion mask.

    Returns the pipeline to run and its ``Occlude`` transforms (set to return their masks).
    """
    import albumentations as A

    from .albumentations import OCCLUSION_MASK_KEY

    transforms = list(loaded.transforms) if isinstance(loaded, A.Compose) else [loaded]
    processors = getattr(loaded, "processors", {}) if isinstance(loaded, A.Compose) else {}
    occludes = _occluders_in(loaded)
    bbox_params = None  # a pipeline without boxes occludes the whole image, here as in training
    d: dict[str, Any] = {"remove_invisible": False}
    if "bboxes" in processors:
        bd = processors["bboxes"].params.to_dict_private()
        bbox_params = A.BboxParams(**{**bd, _format_key(): "pascal_voc"})
    if "keypoints" in processors:
        d = processors["keypoints"].params.to_dict_private()
    fields = [*(d.get("label_fields") or ()), _V_FIELD]
    # The preview marks keypoints from the moved mask; every Occlude is also given its own
    # visibility field, so that none warns about a field that only this preview lacks.
    fields += sorted({t.visibility for t in occludes if t.visibility is not None} - set(fields))
    keypoint_params = A.KeypointParams(**{**d, _format_key(): "xy", "label_fields": fields})
    additional = dict(getattr(loaded, "additional_targets", {}) or {})
    additional[OCCLUSION_MASK_KEY] = "mask"
    for t in occludes:
        t.return_mask = True
    pipeline = A.Compose(
        transforms,
        bbox_params=bbox_params,
        keypoint_params=keypoint_params,
        additional_targets=additional,
        is_check_shapes=getattr(loaded, "is_check_shapes", True),
    )
    return pipeline, occludes


def _display_image(image: Any) -> np.ndarray:
    if hasattr(image, "detach"):  # a CHW tensor from ToTensorV2
        image = image.detach().cpu().numpy()
        image = np.moveaxis(image, 0, -1) if image.ndim == 3 else image
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        image = image.astype(np.float64)
    return to_rgb8(image)


def pipeline_grid(
    image: np.ndarray,
    pipeline: Any,
    samples: int = 4,
    seed: int = 0,
    cell: int = 256,
    *,
    bbox: Sequence[float] | None = None,
    keypoints: np.ndarray | None = None,
    show_mask: bool = False,
    progress: bool = False,
) -> np.ndarray:
    """Render the input and ``samples`` outputs of an albumentations pipeline, side by side.

    The pipeline is run as loaded, except that boxes and keypoints are exchanged in pixels
    (pascal_voc and xy; its own ``bbox_params`` and ``keypoint_params`` are kept otherwise) and
    every ``Occlude`` returns its mask, which later geometric transforms move with the image.
    The person box reaches the pipeline as it would in training: as the first of ``bboxes``
    when the pipeline declares ``bbox_params``, under the key of an ``Occlude(bbox=KEY)``, and
    not at all otherwise (then ``Occlude`` occludes the whole image, as it would in training).
    Sample ``i`` seeds the pipeline with ``numpy.random.SeedSequence((seed, i))``.

    Parameters
    ----------
    image : numpy.ndarray
        The input image.
    pipeline : albumentations transform or Compose
        E.g. from :func:`load_pipeline`.
    samples : int
        Number of outputs to show.
    seed : int
        Base seed.
    cell : int
        Longer side of each cell's image, in pixels.
    bbox : sequence of 4 numbers, optional
        Person box in pixels, passed as the first (only) box of ``bboxes``.
    keypoints : numpy.ndarray, optional
        (N, 3) ``x, y, v`` in pixels; drawn where the pipeline puts them, as red crosses where
        the (moved) occlusion mask covers them.
    show_mask : bool
        Tint the occluded pixels in magenta.
    progress : bool
        Show a progress bar over the samples on stderr.

    Returns
    -------
    numpy.ndarray
        The grid as a uint8 RGB image.
    """
    from tqdm import tqdm

    if samples < 1:
        raise ValueError(f"samples must be at least 1; got {samples}")
    run, occludes = _as_preview_pipeline(pipeline)
    box = None if bbox is None else clip_box(bbox, image.shape)
    inputs = _PipelineInputs.of(run, occludes, image, box, keypoints)
    cells = [_Cell("input", image, box if inputs.uses_box else None, None, inputs.keypoints)]
    for i in tqdm(range(samples), unit="sample", disable=not progress):
        cells.append(_run_sample(run, occludes, inputs, seed, i, show_mask))
    return _row_grid(cells, cell, f"albumentations pipeline, {samples} sample(s), seed {seed}")


@dataclass
class _Cell:
    """One image of a pipeline preview and what is drawn on it, in that image's pixels."""

    label: str
    image: np.ndarray
    box: Sequence[float] | None
    mask: np.ndarray | None
    keypoints: np.ndarray | None  # (N, 3) x, y, v
    flags: np.ndarray | None = None  # which keypoints are occluded (None: none)


@dataclass
class _PipelineInputs:
    """The targets a preview pipeline is called with, and how the person box reaches it."""

    targets: dict[str, Any]
    box: Box | None
    keypoints: np.ndarray | None  # (N, 3) x, y, v as given
    uses_bboxes: bool  # the box is the first of ``bboxes``
    uses_box: bool  # the pipeline sees the box at all (``bboxes``, or an Occlude's key)

    @classmethod
    def of(
        cls,
        run: Any,
        occludes: list[Any],
        image: np.ndarray,
        box: Box | None,
        keypoints: np.ndarray | None,
    ) -> _PipelineInputs:
        """Return the inputs of ``run`` (from :func:`_as_preview_pipeline`) for ``image``."""
        targets: dict[str, Any] = {"image": image}
        uses_bboxes = "bboxes" in run.processors
        if uses_bboxes:
            targets["bboxes"] = [] if box is None else [box]
            for name in run.processors["bboxes"].params.label_fields or ():
                targets[name] = [0] * len(targets["bboxes"])
        keys = [_box_key(t) for t in occludes]
        if box is not None:
            targets.update({key: box for key in keys if key not in (None, "bboxes")})
        uses_box = box is not None and (uses_bboxes or any(key in targets for key in keys))
        kp = np.zeros((0, 3)) if keypoints is None else np.asarray(keypoints, np.float64)
        targets["keypoints"] = kp[:, :2]
        with_v = {_V_FIELD, *(t.visibility for t in occludes)}  # fields that carry v
        for name in run.processors["keypoints"].params.label_fields or ():
            targets[name] = kp[:, 2].tolist() if name in with_v else [0] * len(kp)
        return cls(targets, box, None if keypoints is None else kp, uses_bboxes, uses_box)

    def fresh(self) -> dict[str, Any]:
        """Return the targets with fresh lists (a pipeline may change the lists it is given)."""
        return {k: (list(v) if isinstance(v, list) else v) for k, v in self.targets.items()}


def _box_key(transform: Any) -> str | None:
    """Return the key under which an ``Occlude`` reads its person box, or None."""
    return transform.bbox_key


def _run_sample(
    run: Any, occludes: list[Any], inputs: _PipelineInputs, seed: int, i: int, show_mask: bool
) -> _Cell:
    """Run sample ``i``, seeded with ``SeedSequence((seed, i))``, and return its cell."""
    from .albumentations import OCCLUSION_MASK_KEY

    run.set_random_seed(int(np.random.SeedSequence((seed, i)).generate_state(1)[0]))
    out = run(**inputs.fresh())
    label = f"sample {i + 1}"
    if occludes:
        res = occludes[0].get_applied_params().get("occlusion")
        label += f": {res.degree:.1%}" if res is not None else ": none"
    mask = out.get(OCCLUSION_MASK_KEY)
    keypoints = flags = None
    if inputs.keypoints is not None:
        # Keypoints the pipeline dropped (remove_invisible) are not drawn.
        pts = np.asarray(out["keypoints"], np.float64).reshape(-1, 2)
        keypoints = np.column_stack([pts, np.asarray(out[_V_FIELD], np.float64)])
        flags = keypoints_occluded(mask, pts) if mask is not None else np.zeros(len(pts), bool)
    box = out["bboxes"][0] if len(out.get("bboxes", ())) else None
    if box is None and inputs.uses_box and not inputs.uses_bboxes:
        box = inputs.box  # under an Occlude(bbox=KEY), the box is not moved
    shown = _display_image(out["image"])
    return _Cell(label, shown, box, mask if show_mask else None, keypoints, flags)


def _row_grid(cells: list[_Cell], cell: int, title: str) -> np.ndarray:
    """Draw ``cells`` side by side under ``title``, scaled alike: the largest side is ``cell``."""
    heights = [c.image.shape[0] for c in cells]
    widths = [c.image.shape[1] for c in cells]
    f = cell / max(max(heights), max(widths))
    ch, cw = max(round(h * f) for h in heights), max(round(w * f) for w in widths)
    grid, (header_h, caption_h, pad) = _canvas(1, len(cells), ch, cw, 6)
    _text(grid, title, 10, header_h - 9)
    top = header_h + caption_h
    for c, item in enumerate(cells):
        small = _scaled(to_rgb8(item.image), f)
        flags = item.flags
        if item.keypoints is not None and flags is None:
            flags = np.zeros(len(item.keypoints), bool)
        pixel_box = None if item.box is None else tuple(float(v) for v in item.box[:4])
        small = _decorate(small, f, pixel_box, item.mask, item.keypoints, flags)
        left = 6 + c * (cw + pad)
        caption = item.label + ("" if c == 0 else _keypoint_caption(item.keypoints, flags))
        _text(grid, caption, left + 4, top - 7, 0.45)
        grid[top : top + small.shape[0], left : left + small.shape[1]] = small
    return grid


def _scaled(image: np.ndarray, f: float) -> np.ndarray:
    """Resize ``image`` by the factor ``f`` (area averaging when shrinking)."""
    h, w = image.shape[:2]
    size = (max(round(w * f), 1), max(round(h * f), 1))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)


# -- clips ------------------------------------------------------------------------------------


def preview_clip_of(
    image: np.ndarray,
    box: Sequence[float],
    frames: int = 14,
    cell: int = 160,
    step: int = 2,
    *,
    pan: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Return a clip made of ``image``, and the person's box in each frame, which moves.

    The image is resized so that a square window of ``cell`` pixels spans 4/5 of its shorter
    side, around the person. Either the person's box drifts ``step`` pixels per frame to the
    right over the still window (the default: a small GIF, as only the occluders change), or,
    with ``pan``, the window moves ``step`` pixels per frame to the right (a camera panning)
    and the box with the image. Returns the ``(frames, cell, cell, C)`` uint8 clip and the
    ``(frames, 4)`` boxes ``(x0, y0, x1, y1)``, exclusive ends.
    """
    h, w = image.shape[:2]
    f = cell / (0.8 * min(h, w))
    small = cv2.resize(to_rgb8(image), (round(w * f), round(h * f)), interpolation=cv2.INTER_AREA)
    sh, sw = small.shape[:2]
    bx0, by0, bx1, by1 = (v * f for v in box)
    span = min((frames - 1) * step, sw - cell) if pan else 0
    left = max(min(round((bx0 + bx1) / 2 - cell / 2 - span / 2), sw - cell - span), 0)
    top = max(min(round((by0 + by1) / 2 - cell / 2), sh - cell), 0)
    clip, boxes = [], []
    for t in range(frames):
        x = left + min(t * step, span)
        clip.append(small[top : top + cell, x : x + cell])
        drift = 0 if pan else (t - (frames - 1) / 2) * step
        bx = (bx0 - x + drift, bx1 - x + drift)
        boxes.append((max(bx[0], 0), max(by0 - top, 0), min(bx[1], cell), min(by1 - top, cell)))
    return np.stack(clip), np.rint(np.array(boxes)).astype(np.int64)


def preview_clip(
    clip: np.ndarray,
    boxes: np.ndarray,
    occluders: Sequence[tuple[str, Any]],
    motions: Sequence[str],
    degree: Any = 0.3,
    seed: int = 0,
    *,
    speed: float | Sequence[float] = (1.0, 3.0),
    show_mask: bool = False,
) -> np.ndarray:
    """Render an animated grid: rows are motions, columns are occluders; one image per frame.

    Each cell shows the clip occluded by :class:`~occluders.ClipOccluder` with that occluder
    and motion, the person box drawn, and is labelled with the frame's achieved degree. Cell
    ``(row, col)`` uses the generator ``numpy.random.default_rng((seed, row, col))``.

    Parameters
    ----------
    clip : numpy.ndarray
        ``(T, H, W[, C])`` frames (e.g. :func:`preview_clip_of`).
    boxes : numpy.ndarray
        ``(T, 4)`` person boxes.
    occluders : sequence of (str, occluder)
        Column label and occluder (anything :class:`~occluders.ClipOccluder` takes).
    motions : sequence of str
        Motions (:data:`occluders.video.MOTIONS`), one row each.
    degree : ClipDegree
        The clips' degree (see :meth:`occluders.ClipOccluder.__call__`). Default 0.3.
    seed : int
        Base seed.
    speed : float or (float, float)
        The motions' speed bounds, pixels per frame.
    show_mask : bool
        Tint the occluded pixels in magenta.

    Returns
    -------
    numpy.ndarray
        ``(T, height, width, 3)`` uint8 RGB: the grid of each frame.
    """
    from .video import ClipOccluder

    frames, ch, cw = clip.shape[:3]
    label_w = max([70, *(cv2.getTextSize(m, _FONT, 0.5, 1)[0][0] + 14 for m in motions)])
    grid, (header_h, caption_h, pad) = _canvas(len(motions), len(occluders), ch, cw, label_w)
    grids = np.repeat(grid[None], frames, axis=0)
    for c, (name, _) in enumerate(occluders):
        for g in grids:
            _text(g, name, label_w + c * (cw + pad) + 4, header_h - 9)
    for r, motion in enumerate(motions):
        top = header_h + r * (ch + caption_h + pad)
        for g in grids:
            _text(g, motion, 6, top + caption_h + ch // 2)
        for c, (_, occluder) in enumerate(occluders):
            rng = np.random.default_rng((seed, r, c))
            res = ClipOccluder(occluder, motion, speed, on_jump="ignore")(
                clip, boxes, degree=degree, rng=rng
            )
            left = label_w + c * (cw + pad)
            for t in range(frames):
                mask = res.masks[t] if show_mask else None
                cell = _decorate(
                    to_rgb8(res.images[t]), 1.0, tuple(res.boxes[t]), mask, None, None, None
                )
                _text(grids[t], f"achieved {res.degrees[t]:.1%}", left + 4, top + caption_h - 7,
                      0.42)  # fmt: skip
                grids[t, top + caption_h : top + caption_h + ch, left : left + cw] = cell
    return grids


def write_gif(
    path: str | os.PathLike[str], frames: np.ndarray, duration: int = 120, colours: int = 64
) -> Path:
    """Write ``(T, H, W, 3)`` uint8 frames as an animated GIF, atomically; loops forever.

    ``duration`` is each frame's display time in milliseconds; ``colours`` the size of the
    palette all frames share (at most 256).
    """
    from PIL import Image

    from .atomic import atomic_path

    # One palette for all frames, without dithering: the frames then differ only where the
    # clip moves, which GIF's frame differences store compactly.
    palette = Image.fromarray(np.concatenate(list(frames[:: max(len(frames) // 4, 1)]))).quantize(
        colors=colours, method=Image.Quantize.MEDIANCUT
    )
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in frames]  # fmt: skip
    out = Path(path)
    with atomic_path(out) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=duration, loop=0, optimize=True)  # fmt: skip
    return out
