"""The ``occluders robustness`` subcommand: measure a model's robustness to occlusion.

The common case: a model callable from Python and a folder of images with person boxes and,
optionally, ground-truth keypoints. The dataset is a JSON file::

    {"samples": [
        {"image": "images/0001.jpg", "bbox": [x0, y0, x1, y1],
         "keypoints": [[x, y], [x, y, v], null, ...], "target": <any JSON>, "scale": 42.0,
         "region": "masks/0001.png"},
        ...
    ]}

(or just the list). Image paths are relative to the JSON file; every image is read as RGB uint8
``(H, W, 3)`` (see :func:`as_rgb8` for grey, 16-bit, palette and alpha images).
``bbox`` (``box`` is accepted too) is in pixels with exclusive ``x1``, ``y1`` (default: the
whole image). ``keypoints`` are pixel positions; ``null``, or a third value of 0 (COCO's "not
labelled"), marks a missing keypoint. ``target`` is handed to a custom error function as
``sample.target``; ``scale`` is a per-sample length for ``--normalize scale``. ``region`` is
an image of the person's mask (non-zero pixels are the person; the image's size): the degree of
occlusion is then measured on the mask's pixels rather than the box's.

The model is ``--predict MODULE:FUNCTION`` (or ``path/to/file.py:FUNCTION``; FUNCTION defaults
to ``predict``): ``FUNCTION(images) -> predictions``, a list of RGB uint8 arrays in, one
prediction per image out (for ``--error keypoints``, a (K, 2+) array of pixel positions). A
prediction that is ``None`` or all NaN, or an image for which FUNCTION raises
``occluders.robustness.PredictionFailed``, is a failure (see ``--on-failure``).

With ``--clips``, the samples are clips (:func:`load_clip_dataset`: ``"clip"``, a ``.npy``
``(T, H, W[, C])`` array, or ``"frames"``, a folder of frame images; ``"boxes"`` and
``"keypoints"`` one per frame) and the model is a clip model: ``FUNCTION(clips)`` gets RGB uint8
``(T, H, W, 3)`` clips and returns one prediction per clip, evaluated by
:func:`~occluders.robustness.evaluate_clips` with ``--motions``, ``--speed`` and
``--schedule``; the errors are per frame, and everything else is as for images.

``OUT`` is checked before the first prediction and written by this command only (see
:mod:`occluders.cli.output`). Results (``table.csv``, ``cases.csv``) are written and
printed before any plot. The exit status is :data:`EXIT_OK` (0) on success,
:data:`EXIT_ALL_FAILED` (1) when every prediction failed, :data:`EXIT_BAD_INPUT` (2) for bad input
(a module that cannot be imported included), and :data:`EXIT_USER_CODE` (3) when the model's
own code (the predict or error function, or its module while it is imported) raised an
exception; its traceback is printed.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import inspect
import json
import math
import os
import sys
import sysconfig
import traceback
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.occlusion import check_region, clip_box
from ..robustness.cases import DEFAULT_DEGREES, SAMPLE_KEYS, Sample

if TYPE_CHECKING:
    from ..robustness.clips import ClipSample
from . import args as cli_args

# Declared in .args with the other shared options; importable from here as well.
from .args import CommandError, add_failure_options, add_out_option, load_image

EXIT_OK = 0
"""Exit status of a run that wrote its results."""

EXIT_ALL_FAILED = 1
"""Exit status when every prediction failed (the failure table is still written)."""

EXIT_BAD_INPUT = 2
"""Exit status for bad input: arguments, the dataset, ``--out``, a module that cannot be
imported."""

EXIT_USER_CODE = 3
"""Exit status when the model's code raised: the predict or error function, or its module while
being imported."""


class UserCodeError(Exception):
    """An exception raised inside the user's code (``--predict``, ``--error``, their modules).

    Attributes
    ----------
    what : str
        Whose code raised, e.g. ``"predict"`` or ``"module model.py"``.
    error : BaseException
        The exception it raised (also ``__cause__``).
    """

    def __init__(self, what: str, error: BaseException) -> None:
        super().__init__(f"your {what} raised {type(error).__name__}: {error}")
        self.what, self.error = what, error

    def report(self) -> str:
        """Return the user's traceback and a last line ``occluders: error: your ... raised``."""
        tb = self.error.__traceback__
        # Drop the frames of this library (the guard, the import machinery) at the top.
        while tb is not None and _library_frame(tb.tb_frame.f_code.co_filename):
            tb = tb.tb_next
        frames = traceback.extract_tb(tb)
        lines = traceback.format_exception(type(self.error), self.error, tb)
        where = ""
        if frames:
            user = [f for f in frames if _user_frame(f.filename)]
            frame = user[-1] if user else frames[0]  # else where the function was entered
            where = f" ({_short(frame.filename)}:{frame.lineno})"
        message = f"{type(self.error).__name__}: {self.error}".rstrip(": ")
        return (
            "".join(lines).rstrip("\n")
            + f"\noccluders: error: your {self.what}{where} raised {message}"
        )


_LIBRARY = (str(Path(__file__).resolve().parents[1]), os.path.dirname(importlib.__file__))
_INSTALLED = tuple(
    {sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")}
)


def _library_frame(filename: str) -> bool:
    """Whether a traceback frame is this library's or the import machinery's."""
    return filename.startswith(_LIBRARY) or filename.startswith("<frozen ")


def _user_frame(filename: str) -> bool:
    """Whether a frame is the user's own code (not a library, not Python's)."""
    return not _library_frame(filename) and not filename.startswith(_INSTALLED)


def _short(filename: str) -> str:
    try:
        rel = os.path.relpath(filename)
    except ValueError:
        return filename
    return rel if not rel.startswith("..") else filename


def _guard(fn: Callable[..., Any], what: str) -> Callable[..., Any]:
    """Wrap the user's ``fn`` so that an exception it raises is a :class:`UserCodeError`.

    :class:`~occluders.robustness.PredictionFailed` passes through: it is how a model reports
    a failure.
    """
    from ..robustness.evaluate import PredictionFailed

    @functools.wraps(fn)
    def call(*args: Any) -> Any:
        try:
            return fn(*args)
        except PredictionFailed:
            raise
        except Exception as e:
            raise UserCodeError(what, e) from e

    return call


def source_files(fn: Callable[..., Any]) -> list[str]:
    """Return the file that defines ``fn`` (a function, method or callable object), if any."""
    for obj in (fn, type(fn)):
        try:
            path = inspect.getsourcefile(obj)
        except TypeError:
            continue
        if path:
            return [path]
    return []


def load_callable(spec: str, default: str = "predict") -> Callable[..., Any]:
    """Load ``MODULE:NAME`` or ``path/to/file.py:NAME`` (NAME defaults to ``default``).

    ``NAME`` may be dotted (``module:Class.method``). A module name is looked up in the working
    directory too (as ``python -m`` does); a file path is imported as a module of its own, with
    its directory importable while it loads.

    Raises
    ------
    CommandError
        If the module cannot be imported (not found, a syntax error, a missing dependency) or
        holds no callable of that name.
    UserCodeError
        If the module raised anything else while being imported.
    """
    target, _, name = spec.rpartition(":") if ":" in spec else (spec, "", default)
    name = name or default
    try:
        if target.endswith(".py"):
            path = Path(target).resolve()
            if not path.is_file():
                raise CommandError(f"no such file: {target!r}")
            module_name = f"_occluders_user_{path.stem}"
            module_spec = importlib.util.spec_from_file_location(module_name, path)
            if module_spec is None or module_spec.loader is None:
                raise CommandError(f"cannot import {target!r}")
            module = importlib.util.module_from_spec(module_spec)
            sys.path.insert(0, str(path.parent))
            try:
                module_spec.loader.exec_module(module)
            finally:
                sys.path.remove(str(path.parent))
        else:
            # Like ``python -m``: modules in the working directory are importable.
            cwd = os.getcwd()
            added = cwd not in sys.path
            if added:
                sys.path.insert(0, cwd)
            try:
                module = importlib.import_module(target)
            finally:
                if added:
                    sys.path.remove(cwd)
    except ImportError as e:
        raise CommandError(f"cannot import {target!r} (from {spec!r}): {e}") from e
    except SyntaxError as e:
        where = f" ({_short(e.filename)}, line {e.lineno})" if e.filename else ""
        raise CommandError(f"cannot import {target!r}: {e.msg}{where}") from e
    except CommandError:
        raise
    except Exception as e:
        raise UserCodeError(f"module {target}", e) from e
    obj: Any = module
    for part in name.split("."):
        obj = getattr(obj, part, None)
    if not callable(obj):
        raise CommandError(f"{spec!r}: {target!r} has no callable {name!r}")
    return obj


def _keypoints(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list):
        raise CommandError(f"{where}: keypoints must be a list of [x, y] or [x, y, v] (or null)")
    out = np.full((len(value), 2), np.nan)
    for k, p in enumerate(value):
        if p is None:
            continue
        if (
            not isinstance(p, list)
            or len(p) < 2
            or any(v is not None and not isinstance(v, int | float) for v in p)
        ):
            raise CommandError(f"{where}: keypoint {k} must be [x, y] or [x, y, v]; got {p!r}")
        if len(p) >= 3 and p[2] == 0:
            continue  # COCO: not labelled
        if p[0] is not None and p[1] is not None:
            out[k] = p[0], p[1]
    return out


def _read_items(path: Path) -> list[Any]:
    """Return the samples of a dataset JSON file: a non-empty list, or ``{"samples": [...]}``."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise CommandError(f"cannot read dataset {str(path)!r}: {e}") from e
    items = data.get("samples") if isinstance(data, dict) else data
    if not isinstance(items, list) or not items:
        raise CommandError(
            f"{path}: expected a non-empty list of samples (or {{'samples': [...]}})"
        )
    return items


def load_dataset(path: str | Path, image_paths: list[Path] | None = None) -> list[Sample]:
    """Read a robustness dataset JSON file (the format in this module's docstring) as samples.

    The paths of the images read are appended to ``image_paths`` if given.

    Raises
    ------
    CommandError
        If the file is not valid JSON in that format, or an image cannot be read.
    """
    path = Path(path)
    samples = []
    for i, item in enumerate(_read_items(path)):
        where = f"{path} sample {i}"
        if not isinstance(item, dict) or not isinstance(item.get("image"), str):
            raise CommandError(f"{where}: a sample is an object with an 'image' path")
        unknown = set(item) - {*SAMPLE_KEYS, "box"}
        if unknown:
            raise CommandError(f"{where}: unknown keys {sorted(unknown)}")
        if "bbox" in item and "box" in item:
            raise CommandError(f"{where}: give 'bbox' or 'box' (the same thing), not both")
        box = item.get("bbox", item.get("box"))
        if box is not None and not (
            isinstance(box, list)
            and len(box) == 4
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in box)
        ):
            raise CommandError(f"{where}: bbox must be [x0, y0, x1, y1]; got {box!r}")
        scale = item.get("scale")
        if scale is not None and (isinstance(scale, bool) or not isinstance(scale, int | float)):
            raise CommandError(f"{where}: scale must be a number; got {scale!r}")
        kp = item.get("keypoints")
        keypoints = None if kp is None else _keypoints(kp, where)
        image_path = path.parent / item["image"]
        image = as_rgb8(load_image(str(image_path)))
        if image_paths is not None:
            image_paths.append(image_path)
        region = None
        if item.get("region") is not None:
            if not isinstance(item["region"], str):
                raise CommandError(
                    f"{where}: region must be a mask image's path; got {item['region']!r}"
                )
            region = np.asarray(load_image(str(path.parent / item["region"])))
            region = (region != 0).any(axis=2) if region.ndim == 3 else region != 0
        try:
            clip_box(box, image.shape)
            if region is not None:
                check_region(
                    region, image.shape, None if box is None else clip_box(box, image.shape)
                )
        except ValueError as e:
            raise CommandError(f"{where} ({item['image']}): {e}") from None
        samples.append(Sample(image, box, keypoints, item.get("target"), scale, region=region))
    return samples


CLIP_KEYS = ("clip", "frames", "boxes", "keypoints", "target", "scale", "region")
"""Keys of a sample of a ``--clips`` dataset (one of ``clip`` and ``frames``)."""

FRAME_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
"""The files of a ``frames`` folder that are its frames (other files are ignored)."""


def load_clip_dataset(path: str | Path, clip_paths: list[Path] | None = None) -> list[ClipSample]:
    """Read a ``--clips`` dataset JSON file as checked clip samples.

    The file is a list of samples (or ``{"samples": [...]}``), each an object with
    ``"clip"``, a ``.npy`` file of ``(T, H, W)`` or ``(T, H, W, C)`` frames, or ``"frames"``,
    a folder of frame images read in sorted name order; and optionally ``"boxes"`` (one
    ``[x0, y0, x1, y1]`` per frame, pixels, ``x1``, ``y1`` exclusive; default: the whole
    frame), ``"keypoints"`` (one list of ``[x, y]``, ``[x, y, v]`` or ``null`` per frame, as
    for images), ``"target"`` (any JSON), ``"scale"`` (a number, or one per frame) and
    ``"region"`` (a ``.npy`` ``(T, H, W)`` mask, non-zero on the person). Paths are relative
    to the JSON file; every clip is read as RGB uint8 ``(T, H, W, 3)``, frame by frame as
    :func:`as_rgb8` reads an image. The paths of the clips, frame folders and regions read
    are appended to ``clip_paths`` if given.

    Raises
    ------
    CommandError
        If the file is not in that format, or a clip, frame or region cannot be read; the
        message names the sample and the field.
    """
    from ..robustness.clips import ClipSample, as_clip_sample

    path = Path(path)
    samples = []
    for i, item in enumerate(_read_items(path)):
        where = f"{path} sample {i}"
        if not isinstance(item, dict):
            raise CommandError(
                f"{where}: a clip sample is an object with a 'clip' (.npy) or 'frames' path"
            )
        unknown = set(item) - set(CLIP_KEYS)
        if unknown:
            raise CommandError(
                f"{where}: unknown keys {sorted(unknown)}; a clip sample has "
                f"{', '.join(map(repr, CLIP_KEYS))}"
            )
        given = [k for k in ("clip", "frames") if item.get(k) is not None]
        if not given:
            raise CommandError(
                f"{where}: a clip sample needs 'clip' (a .npy file of (T, H, W[, C]) frames) or "
                "'frames' (a folder of frame images)"
            )
        if len(given) > 1:
            raise CommandError(f"{where}: give 'clip' or 'frames', not both")
        key = given[0]
        if not isinstance(item[key], str):
            raise CommandError(f"{where}: {key} must be a path; got {item[key]!r}")
        clip_path = path.parent / item[key]
        if key == "clip":
            clip = _clip_rgb8(_read_npy(clip_path, f"{where}: clip"), f"{where}: clip")
        else:
            clip = _read_frames(clip_path, f"{where}: frames")
        frames = len(clip)
        paths = [clip_path]
        region = None
        if item.get("region") is not None:
            if not isinstance(item["region"], str):
                raise CommandError(
                    f"{where}: region must be a .npy mask's path; got {item['region']!r}"
                )
            region_path = path.parent / item["region"]
            region = _read_npy(region_path, f"{where}: region") != 0
            paths.append(region_path)
        sample = ClipSample(
            clip, _frame_boxes(item.get("boxes"), frames, where),
            _frame_keypoints(item.get("keypoints"), frames, where), item.get("target"),
            _frame_scale(item.get("scale"), where), region=region,
        )  # fmt: skip
        try:
            samples.append(as_clip_sample(sample))
        except (TypeError, ValueError) as e:
            raise CommandError(f"{where} ({item[key]}): {e}") from None
        if clip_paths is not None:
            clip_paths += paths
    return samples


def _read_npy(path: Path, what: str) -> np.ndarray:
    """Read a numpy array saved with ``numpy.save`` (no pickled objects)."""
    try:
        value = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise CommandError(f"{what}: cannot read {str(path)!r} as a .npy array: {e}") from e
    if not isinstance(value, np.ndarray):  # an .npz archive
        value.close()
        raise CommandError(
            f"{what}: {str(path)!r} is an .npz archive of arrays; save one array with numpy.save"
        )
    return value


def _clip_rgb8(clip: np.ndarray, what: str) -> np.ndarray:
    """Return a ``(T, H, W)`` or ``(T, H, W, C)`` array as RGB uint8 frames, as images are read."""
    if clip.ndim not in (3, 4) or len(clip) == 0 or (clip.ndim == 4 and clip.shape[3] > 4):
        raise CommandError(
            f"{what}: expected (T, H, W) or (T, H, W, C) frames, C at most 4; got shape "
            f"{clip.shape}"
        )
    if clip.dtype not in (np.uint8, np.uint16):
        raise CommandError(
            f"{what}: frames are read as RGB uint8 from uint8 or uint16 values; got {clip.dtype}"
        )
    return np.stack([as_rgb8(frame) for frame in clip])


def _read_frames(folder: Path, what: str) -> np.ndarray:
    """Read the frame images of ``folder``, in sorted name order, as one RGB uint8 clip."""
    if not folder.is_dir():
        raise CommandError(f"{what}: {str(folder)!r} is not a folder of frame images")
    names = sorted(
        p.name for p in folder.iterdir() if p.suffix.lower() in FRAME_SUFFIXES and p.is_file()
    )
    if not names:
        raise CommandError(
            f"{what}: {str(folder)!r} holds no frame images ({', '.join(FRAME_SUFFIXES)})"
        )
    frames = []
    for name in names:
        try:
            frames.append(as_rgb8(load_image(str(folder / name))))
        except (CommandError, ValueError) as e:
            raise CommandError(f"{what}: {e}") from None
        if frames[-1].shape != frames[0].shape:
            raise CommandError(
                f"{what}: frame {name!r} is {frames[-1].shape[1]}x{frames[-1].shape[0]}, the "
                f"first ({names[0]!r}) {frames[0].shape[1]}x{frames[0].shape[0]}"
            )
    return np.stack(frames)


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _frame_boxes(boxes: Any, frames: int, where: str) -> np.ndarray | None:
    """Check ``boxes``: one ``[x0, y0, x1, y1]`` per frame (or None, the whole frame)."""
    if boxes is None:
        return None
    if not isinstance(boxes, list) or len(boxes) != frames:
        got = f"{len(boxes)}" if isinstance(boxes, list) else repr(boxes)
        raise CommandError(
            f"{where}: boxes must be one [x0, y0, x1, y1] per frame, for {frames} frames; got {got}"
        )
    for t, box in enumerate(boxes):
        if not (isinstance(box, list) and len(box) == 4 and all(map(_number, box))):
            raise CommandError(f"{where}: boxes of frame {t} must be [x0, y0, x1, y1]; got {box!r}")
    return np.asarray(boxes, np.float64)


def _frame_keypoints(keypoints: Any, frames: int, where: str) -> np.ndarray | None:
    """Check ``keypoints``: one list of keypoints per frame, as for an image, all as long."""
    if keypoints is None:
        return None
    if not isinstance(keypoints, list) or len(keypoints) != frames:
        got = f"{len(keypoints)}" if isinstance(keypoints, list) else repr(keypoints)
        raise CommandError(
            f"{where}: keypoints must be one list of [x, y] or [x, y, v] (or null) per frame, "
            f"for {frames} frames; got {got}"
        )
    out = [
        _keypoints(frame, f"{where}: keypoints of frame {t}") for t, frame in enumerate(keypoints)
    ]
    for t, kp in enumerate(out):
        if len(kp) != len(out[0]):
            raise CommandError(
                f"{where}: keypoints of frame {t} are {len(kp)}, those of frame 0 {len(out[0])}: "
                "give every frame the same keypoints (null where one is missing)"
            )
    return np.stack(out)


def _frame_scale(scale: Any, where: str) -> Any:
    """Check ``scale``: a number, or a list of numbers (one per frame)."""
    if scale is None or _number(scale):
        return scale
    if isinstance(scale, list) and scale and all(map(_number, scale)):
        return scale
    raise CommandError(f"{where}: scale must be a number or one number per frame; got {scale!r}")


def as_rgb8(image: np.ndarray) -> np.ndarray:
    """Return an image as read from a file as RGB uint8 ``(H, W, 3)``, what ``predict`` gets.

    Grey (``(H, W)``, or grey and alpha) is repeated in the three channels; 16-bit values are
    scaled to 8 bits (``round(v / 257)``, so 65535 is 255); an alpha channel is dropped (the
    colour channels as stored, not composited); palette images arrive here as their colours.
    """
    if image.dtype == np.uint16:
        image = ((image.astype(np.uint32) + 128) // 257).astype(np.uint8)
    if image.dtype != np.uint8:
        raise ValueError(f"cannot read an image of dtype {image.dtype} as RGB uint8")
    if image.ndim == 3 and image.shape[2] in (1, 2):  # grey, grey and alpha
        image = image[..., 0]
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    return np.ascontiguousarray(image[..., :3])


UNITS = {"keypoints": "px", "mpjpe": "units of the targets"}
"""Units of the built-in errors, for the plots' y-labels."""

NORMALIZE_UNITS = {"height": "box heights", "diagonal": "box diagonals", "scale": "sample scales"}
"""Units of the errors divided by ``--normalize``'s length."""


def _check_kinds(kinds: list[str] | None, bank: str | None) -> None:
    """Refuse what a command line can get wrong in ``--kinds``, in its own terms."""
    if kinds is None:
        return
    twice = sorted({k for k in kinds if kinds.count(k) > 1})
    if twice:
        raise CommandError(f"--kinds: {', '.join(twice)} given more than once")
    needs_bank = [k for k in kinds if k in ("objects", "mixture+objects")]
    if needs_bank and bank is None:
        raise cli_args.bank_needed(f"--kinds {needs_bank[0]}")


def _run_robustness(args: argparse.Namespace) -> int:
    try:
        return _robustness(args)
    except UserCodeError as e:
        print(e.report(), file=sys.stderr)
        return EXIT_USER_CODE


def _robustness(args: argparse.Namespace) -> int:
    from ..robustness.cases import resolve_kinds
    from ..robustness.evaluate import evaluate
    from ..robustness.test_set import write_test_set
    from .output import ResultsDir

    if args.repeats < 1:
        raise CommandError("--repeats must be at least 1")
    cli_args.check_failure_options(args)
    _check_kinds(args.kinds, args.bank)
    _check_clip_args(args)
    part = _check_shard_args(args)
    read: list[Path] = []
    samples: list[Any] = (
        load_clip_dataset(args.data, read) if args.clips else load_dataset(args.data, read)
    )
    if args.clips:
        _check_clip_samples(args, samples)
    kinds = resolve_kinds(args.kinds, args.bank, args.fill)
    progress = not args.quiet and cli_args.progress_enabled(args.no_progress)
    inputs: list[Any] = [args.data, *read]
    if args.bank is not None:
        inputs.append(args.bank)
    predict = None
    if args.predict is not None:
        loaded = load_callable(args.predict)
        inputs += source_files(loaded)
        predict = _guard(loaded, "predict")
    error_name, error = _error_of(args, samples, inputs)
    aim = cli_args.aim_of(args)
    meta: dict[str, Any] = {
        "data": str(args.data), "kinds": [k for k, _ in kinds], "seed": args.seed
    }  # fmt: skip
    if aim is not None:
        meta["aim"] = repr(aim)
    # Every option of the evaluation but the shard and the progress bar's label.
    options: dict[str, Any] = dict(
        change=args.change or error is None, seed=args.seed, on_failure=args.on_failure,
        failure_error=args.failure_error, normalize=args.normalize, pck=args.pck,
        per_joint=args.per_joint, repeats=args.repeats, bootstrap=args.bootstrap,
        with_boxes=args.with_boxes, progress=progress, aim=aim, joint_radius=args.joint_radius,
    )  # fmt: skip
    model: Any = predict  # None only for an image run that writes the test set, never evaluated
    run: Callable[..., Any]
    if args.clips:
        from ..robustness.clips import DEFAULT_MOTIONS, evaluate_clips

        motions = list(args.motions or DEFAULT_MOTIONS)
        speed = tuple(args.speed) if args.speed is not None else (1.0, 4.0)
        schedule = None if args.schedule is None else args.schedule[1]
        meta.update(clips=True, motions=motions, speed=list(speed))
        if args.schedule is not None:
            meta["schedule"] = args.schedule[0]
        run = functools.partial(
            evaluate_clips, model, samples, error, dict(kinds), args.degrees, motions,
            schedule=schedule, speed=speed, batch_size=args.batch_size or CLIP_BATCH_SIZE,
            **options,
        )  # fmt: skip
    else:
        run = functools.partial(
            evaluate, model, samples, error, dict(kinds), args.degrees,
            batch_size=args.batch_size or IMAGE_BATCH_SIZE, **options,
        )  # fmt: skip
    report = Report.of(args, error_name, has_error=error is not None)
    if part is not None:
        return _run_shard(args, part, len(samples), run, meta, report)
    # Every check of OUT before the first prediction: a bad --out costs no model time.
    with ResultsDir(args.out, overwrite=args.overwrite, inputs=inputs) as out:
        if not args.clips and (args.write_test_set or predict is None):
            write_test_set(
                out.path("test_set"), samples, dict(kinds), args.degrees, seed=args.seed,
                repeats=args.repeats, progress=progress, aim=aim, joint_radius=args.joint_radius,
            )  # fmt: skip
            if predict is None:
                out.install(meta)
                if not args.quiet:
                    print(
                        f"wrote {out.path('test_set')} ({len(samples)} samples, {len(kinds)} kinds)"
                    )
                return EXIT_OK
        return _write_results(run(), out, meta, report)


IMAGE_BATCH_SIZE = 32
"""Images per call of the model by default."""

CLIP_BATCH_SIZE = 8
"""Clips per call of the model by default (``--clips``)."""

CLIP_OPTIONS = ("--motions", "--speed", "--schedule")
"""The options of clip runs only."""


def _check_clip_args(args: argparse.Namespace) -> None:
    """Refuse the clip options without ``--clips``, and what a clip run cannot do."""
    if not args.clips:
        for option in CLIP_OPTIONS:
            if getattr(args, option[2:]) is not None:
                raise CommandError(f"{option} needs --clips (it is an option of clip models)")
        return
    if args.write_test_set:
        raise CommandError(
            "--write-test-set writes the occluded images of an image run; a clip run (--clips) "
            "writes no test set: run without it"
        )
    if args.predict is None:
        raise CommandError(
            "--clips evaluates a clip model: give --predict MODULE:FUNCTION (a clip run writes "
            "no test set)"
        )


def _check_clip_samples(args: argparse.Namespace, samples: list[ClipSample]) -> None:
    """Refuse the options that do not fit the clips read, naming the option and the sample."""
    from ..robustness.clips import schedule_factors

    for i, sample in enumerate(samples):
        if args.schedule is not None:
            try:
                schedule_factors(args.schedule[1], sample.frames)
            except (TypeError, ValueError) as e:
                raise CommandError(f"--schedule {args.schedule[0]}: sample {i}: {e}") from None
        if args.normalize == "scale" and sample.scale is None:
            raise CommandError(
                f"--normalize scale needs a 'scale' in every sample; sample {i} has none"
            )


def _error_of(
    args: argparse.Namespace, samples: list[Any], inputs: list[Any]
) -> tuple[str, Callable[..., Any] | None]:
    """Return ``--error``'s name and function (per frame with ``--clips``).

    The file of a custom error function is appended to ``inputs``.
    """
    from ..robustness.clips import clip_keypoint_error, clip_mpjpe
    from ..robustness.metrics import keypoint_error, mpjpe

    has_keypoints = all(s.keypoints is not None for s in samples)
    error_name = args.error or ("keypoints" if has_keypoints else "none")
    if error_name == "keypoints":
        if not has_keypoints:
            raise CommandError("--error keypoints needs 'keypoints' in every sample")
        return error_name, clip_keypoint_error if args.clips else keypoint_error
    if error_name == "mpjpe":
        return error_name, clip_mpjpe if args.clips else mpjpe
    if error_name == "none":
        return error_name, None
    loaded = load_callable(error_name, default="error")
    inputs += source_files(loaded)
    return error_name, _guard(loaded, "error function")


@dataclass(frozen=True)
class Report:
    """How a run's results are written and shown: what a merge of its shards repeats."""

    error_name: str
    scored: str
    normalize: str | None
    pck: tuple[float, ...]
    bootstrap: int
    ylabel: str | None
    precision: int | None
    no_plot: bool
    quiet: bool

    @classmethod
    def of(cls, args: argparse.Namespace, error_name: str, *, has_error: bool) -> Report:
        """Return the report settings of a run's command line."""
        return cls(
            error_name, "error" if has_error else "change", args.normalize,
            tuple(args.pck or ()), args.bootstrap, args.ylabel, args.precision, args.no_plot,
            args.quiet,
        )  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        """Return the settings as a JSON object (stored in each shard)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_json(cls, data: dict[str, Any], args: argparse.Namespace) -> Report:
        """Return the settings a shard stored, with the merge command's display options."""
        data = {**data, "pck": tuple(data["pck"]), "no_plot": args.no_plot, "quiet": args.quiet}
        if args.precision is not None:
            data["precision"] = args.precision
        return cls(**data)


def _write_results(table: Any, out: Any, meta: dict[str, Any], report: Report) -> int:
    """Write a whole run's results into ``out`` (a ResultsDir), print them, then plot."""
    from ..robustness.scores import scores_to_csv

    # Results first (the CSVs and the printed table), then the plots.
    table.to_csv(out.path("table.csv"))
    table.cases_to_csv(out.path("cases.csv"))
    names = ["table.csv", "cases.csv"]
    every_failed = all(c.failed for c in table.cases)
    if not every_failed:
        scores_to_csv(table.scores(report.scored, report.bootstrap), out.path("scores.csv"))
        names.append("scores.csv")
    if any(c.drawn for c in table.cases):
        table.by_drawn_kind(report.bootstrap).to_csv(out.path("table_by_drawn_kind.csv"))
        names.append("table_by_drawn_kind.csv")
    metrics = [] if every_failed or report.no_plot else _plot_metrics(table, report.pck)
    out.install(meta, later=[f"{m}.{ext}" for m in metrics for ext in ("png", "csv")])
    precision = report.precision
    if precision is None:
        precision = 3 if report.normalize else 1
    if not report.quiet or every_failed:
        print(table.summary(precision, report.bootstrap))
        print("wrote " + ", ".join(str(out.path(name)) for name in names))
    if every_failed:
        print(
            "occluders: error: every prediction failed, so there is no error to report and no "
            "plot; check the model on the clean images first",
            file=sys.stderr,
        )
        return EXIT_ALL_FAILED
    if metrics:
        written = _plots(table, report, out.out, metrics)
        if written and not report.quiet:
            print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_OK


def _check_shard_args(args: argparse.Namespace) -> tuple[int, int] | None:
    """Resolve ``--shard`` (``auto`` from torchrun's environment); refuse what it cannot do."""
    from ..robustness.cases import check_shard

    if args.shard is None:
        return None
    if args.predict is None or args.write_test_set:
        raise CommandError(
            "--shard evaluates a model (--predict); write the test set in one run without "
            "--shard (--write-test-set, or no --predict)"
        )
    try:
        return check_shard(args.shard)
    except ValueError as e:
        raise CommandError(f"--shard {args.shard}: {e}") from None


def _run_shard(
    args: argparse.Namespace, part: tuple[int, int], samples: int, run: Callable[..., Any],
    meta: dict[str, Any], report: Report,
) -> int:  # fmt: skip
    """Evaluate one shard of the run and write its file into ``OUT/shards``.

    ``run(shard=, desc=)`` evaluates it; ``samples`` is the number of samples of the run.
    """
    from ..robustness.shards import write_shard
    from .output import shard_path

    index, count = part
    what = "clips" if args.clips else "samples"
    if count > samples:
        raise CommandError(
            f"--shard {index}/{count}: the dataset has {samples} {what}, so use at most "
            f"{samples} shards"
        )
    # Checked before the first prediction: a bad --out costs no model time.
    path = shard_path(args.out, index, count, overwrite=args.overwrite)
    table = run(shard=part, desc=f"shard {index}/{count}")
    assert table.shard is not None  # a shard's evaluation returns a shard's table
    shard = table.shard.with_extra({"meta": meta, "report": report.to_json()})
    write_shard(type(table)(table.rows, table.cases, table.notes, shard=shard), path)
    if not args.quiet:
        mine = len(range(index, samples, count))
        print(
            f"wrote {path}: shard {index} of {count} ({mine} of {samples} {what}, "
            f"{len(table.cases)} cases); once every shard is written: occluders robustness "
            f"merge {args.out}"
        )
    return EXIT_ALL_FAILED if all(c.failed for c in table.cases) else EXIT_OK


def _run_merge(args: argparse.Namespace) -> int:
    """``occluders robustness merge OUT``: the whole run's results from its shard files."""
    from ..robustness.shards import read_shard, shard_files
    from ..robustness.table import Table
    from .output import SHARDS, ResultsDir

    files = shard_files(Path(args.out) / SHARDS)
    if not files:
        raise CommandError(
            f"{str(Path(args.out) / SHARDS)!r} holds no shard files (shard-I-of-N.npz): run "
            "`occluders robustness ... --shard I/N --out OUT` for every shard first"
        )
    tables = []
    for path in files:
        try:
            tables.append(read_shard(path))
        except ValueError as e:
            raise CommandError(str(e)) from None
    try:
        table = Table.merge(tables)
    except ValueError as e:
        raise CommandError(f"cannot merge {str(Path(args.out) / SHARDS)!r}: {e}") from None
    extra = tables[0].shard.extra if tables[0].shard is not None else {}
    if "meta" not in extra or "report" not in extra:
        raise CommandError(f"{str(files[0])!r} was not written by `occluders robustness`")
    report = Report.from_json(extra["report"], args)
    with ResultsDir(args.out, overwrite=args.overwrite, keep_shards=True) as out:
        return _write_results(table, out, dict(extra["meta"]), report)


def _plot_metrics(table: Any, pck: tuple[float, ...]) -> list[str]:
    """Return the metrics that get a plot: the error, each PCK and the change, where present."""
    metrics = ["error", *(f"pck@{t:g}" for t in sorted(set(pck))), "change"]
    return [m for m in metrics if table.select(metric=m).rows]


def _plots(table: Any, report: Report, out: Path, metrics: list[str]) -> list[Path]:
    from ..robustness.plots import MissingMatplotlib, default_ylabel, plot_degree_curves

    unit = NORMALIZE_UNITS.get(report.normalize or "") or UNITS.get(report.error_name)
    written: list[Path] = []
    for metric in metrics:
        # The change of an MPJPE model is in the units of its predictions, like its error.
        ylabel = report.ylabel if report.ylabel and metric == "error" else None
        try:
            written += plot_degree_curves(
                table, out / f"{metric}.png", metric, ylabel=ylabel or default_ylabel(metric, unit)
            )
        except MissingMatplotlib:
            print(
                "occluders: warning: matplotlib is not installed, so no plots were made "
                "(pip install matplotlib)",
                file=sys.stderr,
            )
            break
    return written


def _speed(text: str) -> float:
    """Parse a speed: a number of pixels per frame, from 0 to :data:`occluders.video.MAX_SPEED`."""
    from ..video import MAX_SPEED

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= MAX_SPEED:
        raise argparse.ArgumentTypeError(
            f"a speed is a number of pixels per frame from 0 to {MAX_SPEED:g}; got {text}"
        )
    return value


_speed.__name__ = "number"  # how argparse names the type in its own messages


class _SpeedRange(argparse.Action):
    """Store ``--speed LO HI`` as a pair, refusing ``LO > HI``."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
        option_string: str | None = None,
    ) -> None:  # fmt: skip
        lo, hi = values
        if lo > hi:
            raise argparse.ArgumentError(self, f"LO must be at most HI; got {lo:g} {hi:g}")
        setattr(namespace, self.dest, (lo, hi))


def _schedule(text: str) -> tuple[str, Any]:
    """Parse ``--schedule``: ``(text, schedule)``, the schedule an ``evaluate_clips`` one.

    ``START:STOP`` is a :class:`~occluders.robustness.Window`, ``ramp[:FLOOR[:RISE[:FALL]]]``
    an :class:`~occluders.Ramp` of those settings, ``F,F,...`` an array of factors.
    """
    from ..robustness.clips import Window
    from ..video import Ramp

    forms = (
        "a schedule is START:STOP (a window of frames), ramp[:FLOOR[:RISE[:FALL]]] or F,F,... "
        "(one factor per frame)"
    )
    head, _, rest = text.partition(":")
    if head == "ramp":
        parts = rest.split(":") if rest else []
        try:
            values = [float(v) for v in parts]
            if len(values) > 3:
                raise ValueError("at most FLOOR, RISE and FALL")
            return text, Ramp(1.0, *values)
        except (TypeError, ValueError) as e:
            raise argparse.ArgumentTypeError(
                f"bad ramp {text!r}: {e}; a ramp is ramp[:FLOOR[:RISE[:FALL]]], FLOOR in (0, 1], "
                "RISE and FALL fractions of the clip"
            ) from None
    if ":" in text:
        try:
            start, stop = (int(v) for v in text.split(":"))
            return text, Window(start, stop)
        except ValueError:
            raise argparse.ArgumentTypeError(
                "a window is START:STOP, frame indices with 0 <= START < STOP (it occludes "
                f"frames START to STOP - 1); got {text!r}"
            ) from None
    try:
        factors = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{forms}; got {text!r}") from None
    if not (np.isfinite(factors).all() and (factors >= 0).all() and (factors <= 1).all()):
        raise argparse.ArgumentTypeError(f"schedule factors must be in [0, 1]; got {text!r}")
    if factors.max() != 1.0:
        raise argparse.ArgumentTypeError(
            f"schedule factors must have maximum 1 (the table's degree is the peak); got {text!r}"
        )
    return text, factors


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``robustness`` subcommand."""
    import occluders as occ

    from ..robustness.cases import MIXTURE_KINDS
    from ..video import MOTIONS

    kinds = [*occ.kind_names(), *MIXTURE_KINDS]
    p = subparsers.add_parser(
        "robustness",
        help="measure how a model's error grows with the degree of occlusion",
        description=(
            "Occlude every sample of DATA with each kind at each degree (seeded, reproducible), "
            "run the model in batches, and write a tidy table (kind, degree, metric, mean, std, "
            "count), the per-case values and a plot per metric. Without --predict, only write "
            "the occluded test set and its manifest."
        ),
        epilog=(
            'DATA is a JSON file: {"samples": [{"image": "a.jpg", "bbox": [x0, y0, x1, '
            'y1], "keypoints": [[x, y], ...]}, ...]}; paths relative to the file; images are '
            'read as RGB uint8. With --clips: {"samples": [{"clip": "a.npy", "boxes": [[x0, '
            'y0, x1, y1], ...], "keypoints": [[[x, y], ...], ...]}, ...]}, a box and keypoints '
            'per frame, the clip a (T, H, W[, C]) .npy array or "frames": a folder of frame '
            "images. Exit status: 0 on success, 1 when every prediction failed, 2 for bad "
            "input, 3 when the model's code raised. See docs/robustness.md."
        ),
    )
    cli_args.add_model_options(
        p,
        predict_required=False,
        error_help="keypoints (pixel distance to the sample keypoints), mpjpe (distance per "
        "joint to the sample's target joints), none (prediction change only), or "
        "MODULE:FUNCTION with FUNCTION(prediction, sample) -> number or one per keypoint "
        "(default: keypoints when every sample has keypoints, else none)",
    )
    p.add_argument(
        "--change",
        action="store_true",
        help="also measure the prediction change against the unoccluded prediction (Euclidean "
        "distance per keypoint; on by default with --error none)",
    )
    p.add_argument(
        "--kinds",
        nargs="+",
        choices=kinds,
        metavar="KIND",
        help=f"occluder kinds; choose from {', '.join(kinds)} (default: the geometric kinds, "
        "and objects with --bank)",
    )
    cli_args.add_bank_option(p, "the objects kind (its test split is used)")
    cli_args.add_degrees_option(p, DEFAULT_DEGREES)
    cli_args.add_fill_option(p, "the geometric kinds")
    cli_args.add_seed_option(p, "the test set")
    cli_args.add_batch_size_option(
        p, None, f"{IMAGE_BATCH_SIZE}, or {CLIP_BATCH_SIZE} clips with --clips"
    )
    cli_args.add_out_option(p, "robustness")
    p.add_argument(
        "--shard",
        type=cli_args.shard,
        metavar="I/N",
        help="evaluate only shard I of N (0-based: the samples whose index is I modulo N), or "
        "auto (RANK/WORLD_SIZE from torchrun), and write OUT/shards/shard-I-of-N.npz; then "
        "`occluders robustness merge OUT` writes the results of the whole run",
    )
    p.add_argument(
        "--write-test-set",
        action="store_true",
        help="also write the occluded images, masks and manifest to OUT/test_set",
    )
    cli_args.add_failure_options(p, "the table's")
    p.add_argument(
        "--pck",
        nargs="+",
        type=float,
        metavar="T",
        help="also report PCK@T: the fraction of keypoints within T box heights (or T units "
        "of --normalize)",
    )
    p.add_argument(
        "--per-joint", action="store_true", help="also report every keypoint's error on its own"
    )
    cli_args.add_aim_options(p, "the occluders")
    c = p.add_argument_group(
        "clips",
        "With --clips, DATA's samples are clips and the model takes clips: see the epilog.",
    )
    c.add_argument(
        "--clips",
        action="store_true",
        help="evaluate a clip model: FUNCTION(clips) gets RGB uint8 (T, H, W, 3) clips, each "
        "occluded by every kind moving with every motion; errors are per frame",
    )
    c.add_argument(
        "--motions",
        nargs="+",
        choices=MOTIONS,
        metavar="MOTION",
        help=f"with --clips: how the occluders move; choose from {', '.join(MOTIONS)} "
        "(default: all)",
    )
    c.add_argument(
        "--speed",
        nargs=2,
        type=_speed,
        action=_SpeedRange,
        metavar=("LO", "HI"),
        help="with --clips: the motions' speed range, pixels per frame (default: 1 4)",
    )
    c.add_argument(
        "--schedule",
        type=_schedule,
        metavar="SCHEDULE",
        help="with --clips: the degree over a clip's frames, peaking at the table's degree: "
        "START:STOP (occluded in frames START to STOP - 1 only, as a Python slice), ramp or "
        "ramp:FLOOR[:RISE[:FALL]] (rise from FLOOR times the degree, hold, fall back; default "
        "0.5, 0.25, 0.25), or F,F,... (one factor per frame, in [0, 1], maximum 1); adds the "
        "recovery metrics error_before, error_during, error_after (default: every frame at "
        "the degree)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="independent occluder layouts per sample, kind and degree (default: 1)",
    )
    p.add_argument(
        "--bootstrap",
        type=int,
        default=1000,
        help="bootstrap resamples of each row's 95%% interval (0: none; default: 1000)",
    )
    p.add_argument("--ylabel", help="y-axis label of the error plot (default: metric and unit)")
    cli_args.add_report_options(p, "progress bar and no summary")
    cli_args.add_progress_option(p)
    p.set_defaults(func=_run_robustness)

    # `occluders robustness merge OUT` (occluders.cli.main routes it here: DATA is positional).
    m = subparsers.add_parser(
        MERGE_COMMAND,
        prog="occluders robustness merge",
        description=(
            "Write the results of a sharded run (table.csv, cases.csv, scores.csv, the plots) "
            "from the shard files in OUT/shards, identical to those of one run over every "
            "sample. Refuses shards of different runs, and names missing or duplicate ones."
        ),
    )
    m.add_argument("out", metavar="OUT", help="the --out directory the shards were written to")
    m.add_argument(
        "--overwrite",
        action="store_true",
        help="replace OUT's other files too (its shards are kept)",
    )
    cli_args.add_report_options(m, "summary", precision="that of the run")
    m.set_defaults(func=_run_merge)


MERGE_COMMAND = "robustness-merge"
"""The parser name of ``occluders robustness merge``."""


__all__ = [
    "EXIT_ALL_FAILED",
    "EXIT_BAD_INPUT",
    "EXIT_OK",
    "EXIT_USER_CODE",
    "UserCodeError",
    "add_failure_options",
    "add_out_option",
    "add_parser",
    "as_rgb8",
    "load_callable",
    "load_clip_dataset",
    "load_dataset",
    "source_files",
]
