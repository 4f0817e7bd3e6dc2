"""Robustness evaluation: how a model's error grows with the degree of occlusion.

The toolkit runs any ``predict(images) -> predictions`` callable over a seeded, reproducible
occluded test set (every sample, occluder kind and target degree) and reports a tidy table of
errors per kind and degree, as in Figs. 4 and 5 of Sárándi et al. (2018).

* :func:`occluded_test_set` yields the occluded cases on the fly; :func:`write_test_set` writes
  them to disk with a manifest (sample, kind, target and achieved degree, seed), and
  :func:`read_manifest` reads it back. Both give identical images for identical arguments.
* :func:`evaluate` predicts in batches, computes a per-sample ``error(prediction, sample)``
  against ground truth and/or the *prediction change* against the unoccluded prediction (for
  models without ground truth), splits per-keypoint values into occluded and visible keypoints,
  and returns a :class:`Table`.
* :func:`transfer_matrix` arranges the tables of models trained with different kinds into the
  train kind x test kind matrix of Fig. 5. Plots live in :mod:`occluders.eval_plots`
  (matplotlib, the ``plot`` extra).

Seeds. Case ``(sample, kind)`` draws all its randomness from
``numpy.random.default_rng(case_seed(seed, sample, kind))``, whatever the degree: the same
layout of shapes grows with the degree (a paired design that makes curves smooth), and adding
samples, kinds or degrees never changes the other cases.
"""

from __future__ import annotations

import csv
import json
import math
import numbers
import os
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from .atomic import atomic_path, write_image
from .occluder import Occluder
from .occlusion import Box, Occlusion, check_fraction, check_image, clip_box, empty_occlusion
from .policy import Mixture, RandomOcclusion, build_occluder
from .shapes import GEOMETRIC_KINDS

DEFAULT_DEGREES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
"""Target degrees evaluated by default: 0 to 70 %, the range of the paper's Fig. 4."""

METRICS = (
    "error",
    "error_occluded",
    "error_visible",
    "change",
    "change_occluded",
    "change_visible",
)
"""Metric names of a :class:`Table`, besides ``"degree"`` (the achieved degree)."""

KindSpec = str | Occluder | Mixture
"""A kind: a registered kind name, ``"mixture"``, an occluder or a :class:`~occluders.Mixture`."""

MANIFEST = "manifest.csv"
"""File name of a written test set's manifest (written last: its presence means complete)."""

TEST_SET_INFO = "test_set.json"
"""File name of a written test set's settings (seed, degrees, kinds)."""


# --------------------------------------------------------------------------------------------
# Samples, kinds, cases


@dataclass(frozen=True, eq=False)
class Sample:
    """One test sample.

    Attributes
    ----------
    image : numpy.ndarray
        (H, W) or (H, W, C) image that the occluders accept (uint8, uint16, float32, float64).
    box : sequence of 4 numbers or None
        Person box ``(x0, y0, x1, y1)`` in pixels, ``x1``, ``y1`` exclusive; None is the whole
        image. The degree of occlusion refers to it.
    keypoints : numpy.ndarray or None
        (K, 2+) keypoint positions ``x, y`` in image pixels (further columns ignored; NaN for
        unlabelled ones). When given and the error is per keypoint, errors are split into
        occluded and visible keypoints with :meth:`Occlusion.occluded`.
    target : object
        Ground truth handed to the ``error`` function (anything it understands).
    """

    image: np.ndarray
    box: Sequence[float] | None = None
    keypoints: np.ndarray | None = None
    target: Any = None


def as_sample(item: Sample | Mapping[str, Any] | Sequence[Any]) -> Sample:
    """Return ``item`` as a :class:`Sample`.

    Accepted: a :class:`Sample`; a mapping with keys ``image`` and optionally ``box``,
    ``keypoints``, ``target``; or a tuple ``(image, box[, keypoints[, target]])``.

    Raises
    ------
    TypeError
        For anything else, or an image that is not an image array.
    """
    if isinstance(item, Sample):
        sample = item
    elif isinstance(item, Mapping):
        unknown = set(item) - {"image", "box", "keypoints", "target"}
        if "image" not in item or unknown:
            raise TypeError(
                "a sample mapping needs the key 'image' and may have 'box', 'keypoints', "
                f"'target'; got keys {sorted(item)}"
            )
        sample = Sample(**item)
    elif isinstance(item, tuple | list) and 1 <= len(item) <= 4:
        sample = Sample(*item)
    else:
        raise TypeError(
            "a sample must be an occluders.eval.Sample, a mapping with 'image' or a tuple "
            f"(image, box[, keypoints[, target]]); got {type(item).__name__}"
        )
    check_image(sample.image)
    if sample.keypoints is not None:
        kp = np.asarray(sample.keypoints, dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] < 2:
            raise ValueError(f"sample keypoints must have shape (K, 2+); got {kp.shape}")
        if kp is not sample.keypoints:
            sample = Sample(sample.image, sample.box, kp, sample.target)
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
        :class:`~occluders.Mixture` of the geometric kinds, plus objects when ``bank`` is
        given), an occluder or a Mixture. Names are built with
        :func:`occluders.build_occluder`. An object's label is its ``name``; use a mapping to
        give several occluders of one kind distinct labels. None: the geometric kinds, plus
        ``"objects"`` when ``bank`` is given.
    bank : path, optional
        Segment bank directory for ``"objects"`` given by name; its **test** split is used, so
        a model trained on the train split is tested on unseen objects. (For another split or
        bank object, pass an ``occluders.Objects`` occluder as the kind.)
    fill : fill spec
        Fill of the non-objects kinds given by name (see :mod:`occluders.fill`).

    Returns
    -------
    list of (str, occluder)

    Raises
    ------
    TypeError
        If a kind is of the wrong type (a RandomOcclusion is refused: it draws its own degree).
    ValueError
        If a name is unknown, ``"objects"`` has no bank, or two kinds share a label.
    """
    if kinds is None:
        kinds = [*GEOMETRIC_KINDS, *(["objects"] if bank is not None else [])]
    if isinstance(kinds, str | Occluder | Mixture):
        kinds = [kinds]
    if isinstance(kinds, Mapping):
        items = list(kinds.items())
    elif isinstance(kinds, Sequence):
        items = [(None, k) for k in kinds]
    else:
        raise TypeError(f"kinds must be a kind, a sequence or a mapping of kinds; got {kinds!r}")
    if not items:
        raise ValueError("kinds must not be empty")

    def build(name: str) -> Occluder | Mixture:
        uses_objects = name == "objects" or (name == "mixture" and bank is not None)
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
    """Validate target degrees; return them sorted, without duplicates.

    Raises
    ------
    TypeError
        If a degree is not a number.
    ValueError
        If a degree is outside [0, 1] or none is given.
    """
    if isinstance(degrees, numbers.Real):
        degrees = [degrees]
    out = sorted({check_fraction(d, "degrees") for d in degrees})
    if not out:
        raise ValueError("degrees must not be empty")
    return tuple(out)


def case_seed(seed: int, sample: int, kind: str) -> int:
    """Return the seed of the occlusions of sample ``sample`` by kind ``kind`` (at any degree).

    A deterministic function of the base ``seed``, the sample index and the kind label (through
    its CRC-32), so that the occluded test set does not depend on the order or number of kinds,
    samples and degrees. Reproduce one case with
    ``occluder(image, box, degree=target, rng=numpy.random.default_rng(case_seed(...)))``.
    """
    key = zlib.crc32(kind.encode("utf-8"))
    return int(np.random.SeedSequence([seed, sample, key]).generate_state(1, np.uint64)[0])


@dataclass(frozen=True, slots=True)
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
    target : float
        Requested degree of occlusion.
    degree : float
        Achieved degree (0 for the unoccluded cases, target 0).
    seed : int
        Seed of the case's generator, :func:`case_seed`.
    box : tuple of int
        Clipped person box ``(x0, y0, x1, y1)``, exclusive ends.
    """

    index: int
    sample: int
    kind: str
    target: float
    degree: float
    seed: int
    box: Box


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise TypeError(f"seed must be a non-negative int; got {seed!r}")
    return int(seed)


def occluded_test_set(
    samples: Sequence[Sample | Any],
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    *,
    seed: int = 0,
    bank: Any = None,
) -> Iterator[tuple[Case, Occlusion]]:
    """Yield the occluded test set on the fly: one ``(case, occlusion)`` per sample, kind, degree.

    Order: kinds, then degrees (ascending), then samples. A target degree of 0 yields the
    unoccluded image (kind ``"none"`` in the :class:`~occluders.Occlusion`, the kind label in
    the case).

    Parameters
    ----------
    samples : sequence of Sample (or what :func:`as_sample` accepts)
    kinds, bank
        See :func:`resolve_kinds`.
    degrees : float or iterable of float
        Target degrees in [0, 1]. Default :data:`DEFAULT_DEGREES`.
    seed : int
        Base seed; see :func:`case_seed`.
    """
    samples = [as_sample(s) for s in samples]
    resolved = resolve_kinds(kinds, bank)
    degrees = check_degrees(degrees)
    seed = _check_seed(seed)
    index = 0
    for label, occluder in resolved:
        for target in degrees:
            for i, sample in enumerate(samples):
                occlusion, case = _occlude_case(occluder, sample, i, label, target, seed, index)
                yield case, occlusion
                index += 1


def _occlude_case(
    occluder: Occluder | Mixture,
    sample: Sample,
    i: int,
    label: str,
    target: float,
    seed: int,
    index: int,
) -> tuple[Occlusion, Case]:
    s = case_seed(seed, i, label)
    if target == 0.0:
        res = empty_occlusion(sample.image, clip_box(sample.box, sample.image.shape))
    else:
        res = occluder(sample.image, sample.box, degree=target, rng=np.random.default_rng(s))
    return res, Case(index, i, label, target, float(res.degree), s, res.box)


# --------------------------------------------------------------------------------------------
# The test set on disk


def _write_csv(
    path: str | os.PathLike[str], header: Sequence[str], rows: Iterable[Sequence]
) -> Path:
    """Write a CSV file atomically; floats are written losslessly (``repr``)."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return path


def _save_array_image(path: Path, image: np.ndarray) -> str:
    """Save an image: PNG for uint8, ``.npy`` otherwise (lossless); return the file name used."""
    if image.dtype == np.uint8:
        write_image(path.with_suffix(".png"), image)
        return path.with_suffix(".png").name
    with atomic_path(path.with_suffix(".npy")) as tmp:
        np.save(tmp, image)
    return path.with_suffix(".npy").name


MANIFEST_COLUMNS = (
    "case", "sample", "kind", "target", "degree", "seed", "x0", "y0", "x1", "y1", "image", "mask",
)  # fmt: skip
"""Columns of :data:`MANIFEST`; ``image`` and ``mask`` are paths relative to the test set."""


def write_test_set(
    directory: str | os.PathLike[str],
    samples: Sequence[Sample | Any],
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    *,
    seed: int = 0,
    bank: Any = None,
    progress: bool = True,
) -> list[Case]:
    """Write the occluded test set of :func:`occluded_test_set` to ``directory``.

    Layout::

        directory/
          manifest.csv     one row per case: MANIFEST_COLUMNS (written last)
          test_set.json    seed, degrees, kinds (their repr), number of samples
          clean/000000.png the unoccluded sample images (every target-0 case points here)
          images/000123.png, masks/000123.png   occluded image and mask (0/255) per case

    uint8 images are PNG; other dtypes are ``.npy`` (lossless). Every file is written
    atomically, and an existing manifest is removed first and rewritten last, so a directory
    with a manifest always holds a complete test set.

    Returns
    -------
    list of Case
        The manifest's entries.
    """
    root = Path(directory)
    samples = [as_sample(s) for s in samples]
    resolved = resolve_kinds(kinds, bank)
    degrees = check_degrees(degrees)
    seed = _check_seed(seed)
    for sub in ("clean", "images", "masks"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    (root / MANIFEST).unlink(missing_ok=True)
    clean = [
        "clean/" + _save_array_image(root / "clean" / f"{i:06d}", s.image)
        for i, s in enumerate(samples)
    ]
    rows: list[tuple] = []
    cases: list[Case] = []
    total = len(samples) * len(resolved) * len(degrees)
    with tqdm(total=total, desc="writing test set", unit="img", disable=not progress) as bar:
        for case, res in occluded_test_set(samples, dict(resolved), degrees, seed=seed):
            if case.target == 0.0:
                image, mask = clean[case.sample], ""
            else:
                image = "images/" + _save_array_image(
                    root / "images" / f"{case.index:06d}", res.image
                )
                mask = f"masks/{case.index:06d}.png"
                write_image(root / mask, res.mask.view(np.uint8) * np.uint8(255))
            cases.append(case)
            rows.append(
                (case.index, case.sample, case.kind, case.target, case.degree, case.seed,
                 *case.box, image, mask)
            )  # fmt: skip
            bar.update()
    info = {
        "seed": seed,
        "degrees": list(degrees),
        "kinds": {label: repr(o) for label, o in resolved},
        "samples": len(samples),
    }
    with atomic_path(root / TEST_SET_INFO) as tmp:
        tmp.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    _write_csv(root / MANIFEST, MANIFEST_COLUMNS, rows)
    return cases


@dataclass(frozen=True, slots=True)
class ManifestEntry:
    """One row of a written test set's manifest: the case and its files (absolute paths)."""

    case: Case
    image: Path
    mask: Path | None


def read_manifest(directory: str | os.PathLike[str]) -> list[ManifestEntry]:
    """Read the manifest of a test set written by :func:`write_test_set`.

    Raises
    ------
    FileNotFoundError
        If the directory has no manifest (not a test set, or an interrupted write).
    ValueError
        If the manifest's columns are not :data:`MANIFEST_COLUMNS`.
    """
    root = Path(directory)
    with open(root / MANIFEST, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header) != MANIFEST_COLUMNS:
            raise ValueError(f"{root / MANIFEST} is not a test-set manifest (header {header})")
        out = []
        for r in reader:
            case = Case(
                index=int(r[0]),
                sample=int(r[1]),
                kind=r[2],
                target=float(r[3]),
                degree=float(r[4]),
                seed=int(r[5]),
                box=(int(r[6]), int(r[7]), int(r[8]), int(r[9])),
            )
            out.append(ManifestEntry(case, root / r[10], root / r[11] if r[11] else None))
    return out


# --------------------------------------------------------------------------------------------
# Evaluation


def keypoint_distance(a: Any, b: Any) -> np.ndarray:
    """Euclidean distance between two array predictions along their last axis.

    For keypoint predictions of shape (K, D) this is the per-keypoint distance (K,); for a flat
    vector (D,) it is one number. The default prediction-change measure of :func:`evaluate`.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"predictions to compare differ in shape: {a.shape} and {b.shape}")
    return np.linalg.norm(a - b, axis=-1)


@dataclass(frozen=True, slots=True)
class Row:
    """One row of a tidy result table: a metric's statistics for one kind and target degree.

    Attributes
    ----------
    kind : str
        Occluder kind label.
    degree : float
        Target degree of occlusion.
    metric : str
        ``"error"`` (per-sample error), ``"error_occluded"`` / ``"error_visible"`` (per-keypoint
        error over keypoints that are / are not occluded, pooled over samples), ``"change"``,
        ``"change_occluded"``, ``"change_visible"`` (the same for the prediction change against
        the unoccluded prediction), or ``"degree"`` (the achieved degree).
    mean, std : float
        Mean and population standard deviation (ddof 0) of the metric's values.
    count : int
        Number of values: samples, or keypoints for the ``*_occluded``/``*_visible`` metrics.
    """

    kind: str
    degree: float
    metric: str
    mean: float
    std: float
    count: int


@dataclass(frozen=True, slots=True)
class CaseResult:
    """The per-case values of an evaluation (NaN where a value was not computed)."""

    sample: int
    kind: str
    target: float
    degree: float
    seed: int
    error: float = math.nan
    change: float = math.nan


ROW_COLUMNS = tuple(f.name for f in fields(Row))
CASE_COLUMNS = tuple(f.name for f in fields(CaseResult))


@dataclass(frozen=True)
class Table(Sequence[Row]):
    """A tidy table of evaluation results: a sequence of :class:`Row`, plus the per-case values.

    Rows are ordered by kind (as given), degree, then metric.
    """

    rows: tuple[Row, ...]
    cases: tuple[CaseResult, ...] = field(default=(), repr=False)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i):  # type: ignore[override]
        return self.rows[i]

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kind labels, in order."""
        return tuple(dict.fromkeys(r.kind for r in self.rows))

    @property
    def degrees(self) -> tuple[float, ...]:
        """The target degrees, ascending."""
        return tuple(sorted({r.degree for r in self.rows}))

    @property
    def metrics(self) -> tuple[str, ...]:
        """The metric names present, in the order of ``("degree", *METRICS)``."""
        present = {r.metric for r in self.rows}
        known = ("degree", *METRICS)
        return tuple(m for m in known if m in present) + tuple(
            m for m in dict.fromkeys(r.metric for r in self.rows) if m not in known
        )

    def select(
        self, *, kind: str | None = None, metric: str | None = None, degree: float | None = None
    ) -> Table:
        """Return the rows matching every given field (the per-case values are dropped)."""
        return Table(
            tuple(
                r
                for r in self.rows
                if (kind is None or r.kind == kind)
                and (metric is None or r.metric == metric)
                and (degree is None or math.isclose(r.degree, degree, abs_tol=1e-12))
            )
        )

    def get(self, kind: str, degree: float, metric: str = "error") -> Row:
        """Return the one row for ``kind``, ``degree`` and ``metric``.

        Raises
        ------
        KeyError
            If there is none.
        """
        found = self.select(kind=kind, metric=metric, degree=degree).rows
        if not found:
            raise KeyError((kind, degree, metric))
        return found[0]

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the rows as CSV (columns :data:`ROW_COLUMNS`), atomically."""
        return _write_csv(path, ROW_COLUMNS, ((getattr(r, c) for c in ROW_COLUMNS) for r in self))

    def cases_to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the per-case values as CSV (columns :data:`CASE_COLUMNS`), atomically."""
        return _write_csv(
            path, CASE_COLUMNS, ((getattr(c, k) for k in CASE_COLUMNS) for c in self.cases)
        )

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str]) -> Table:
        """Read a table written by :meth:`to_csv`."""
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if tuple(reader.fieldnames or ()) != ROW_COLUMNS:
                raise ValueError(f"{path} has columns {reader.fieldnames}, not {ROW_COLUMNS}")
            return cls(
                tuple(
                    Row(
                        r["kind"],
                        float(r["degree"]),
                        r["metric"],
                        float(r["mean"]),
                        float(r["std"]),
                        int(r["count"]),
                    )
                    for r in reader
                )
            )

    def format(self, metric: str = "error", precision: int = 1) -> str:
        """Return a text grid of ``metric``'s means: one line per kind, one column per degree."""
        sub = self.select(metric=metric)
        degrees = self.degrees
        width = max([len(k) for k in sub.kinds] + [len(metric)])
        head = f"{metric:<{width}}" + "".join(f"{d:>9.0%}" for d in degrees)
        lines = [head]
        for kind in sub.kinds:
            cells = []
            for d in degrees:
                rows = sub.select(kind=kind, degree=d).rows
                cells.append(f"{rows[0].mean:>9.{precision}f}" if rows else f"{'-':>9}")
            lines.append(f"{kind:<{width}}" + "".join(cells))
        return "\n".join(lines)

    def __str__(self) -> str:
        return "\n\n".join(self.format(m) for m in self.metrics if m != "degree")


class _Stats:
    """Running collection of one (kind, degree)'s values per metric."""

    def __init__(self) -> None:
        self.values: dict[str, list[np.ndarray]] = {}

    def add(self, metric: str, values: np.ndarray | float) -> None:
        v = np.atleast_1d(np.asarray(values, dtype=np.float64))
        v = v[np.isfinite(v)]
        if v.size:
            self.values.setdefault(metric, []).append(v)

    def rows(self, kind: str, degree: float) -> list[Row]:
        out = []
        for metric in ("degree", *METRICS):
            parts = self.values.get(metric)
            if parts:
                v = np.concatenate(parts)
                out.append(Row(kind, degree, metric, float(v.mean()), float(v.std()), int(v.size)))
        return out


def _per_value(name: str, value: Any) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.ndim > 1:
        raise ValueError(
            f"{name} must return a number or a 1-D array (one per keypoint); got {v.shape}"
        )
    return v


def _record(
    stats: _Stats,
    metric: str,
    value: np.ndarray,
    sample: Sample,
    occlusion: Occlusion,
) -> float:
    """Add one sample's metric value (scalar or per keypoint); return the sample-level value."""
    if value.ndim == 0:
        stats.add(metric, value)
        return float(value)
    finite = np.isfinite(value)
    scalar = float(value[finite].mean()) if finite.any() else math.nan
    stats.add(metric, scalar)
    if sample.keypoints is not None:
        if len(sample.keypoints) != len(value):
            raise ValueError(
                f"the {metric} function returned {len(value)} values per sample but the sample "
                f"has {len(sample.keypoints)} keypoints"
            )
        hidden = occlusion.occluded(sample.keypoints)
        stats.add(f"{metric}_occluded", value[hidden])
        stats.add(f"{metric}_visible", value[~hidden])
    return scalar


def _call_predict(
    predict: Callable[..., Sequence[Any]],
    images: list[np.ndarray],
    boxes: list[Box],
    with_boxes: bool,
) -> Sequence[Any]:
    out = predict(images, boxes) if with_boxes else predict(images)
    try:
        n = len(out)
    except TypeError:
        raise TypeError(
            "predict must return a sequence of predictions, one per image; "
            f"got {type(out).__name__}"
        ) from None
    if n != len(images):
        raise ValueError(f"predict returned {n} predictions for {len(images)} images")
    return out


def evaluate(
    predict: Callable[..., Sequence[Any]],
    samples: Sequence[Sample | Any],
    error: Callable[[Any, Sample], Any] | None = None,
    kinds: KindSpec | Sequence[KindSpec] | Mapping[str, KindSpec] | None = None,
    degrees: float | Iterable[float] = DEFAULT_DEGREES,
    *,
    change: Callable[[Any, Any], Any] | bool = False,
    seed: int = 0,
    bank: Any = None,
    batch_size: int = 32,
    with_boxes: bool = False,
    progress: bool = True,
    desc: str = "robustness",
) -> Table:
    """Evaluate a model on the occluded test set; return a tidy :class:`Table`.

    Parameters
    ----------
    predict : callable
        ``predict(images) -> predictions``: ``images`` is a list of up to ``batch_size`` image
        arrays (the occluded samples, same dtype and shape as the sample images); it returns a
        sequence (list, array, tensor) with one prediction per image. With ``with_boxes``, it
        is called as ``predict(images, boxes)`` with the clipped integer person boxes.
    samples : sequence of Sample (or what :func:`as_sample` accepts)
    error : callable, optional
        ``error(prediction, sample) -> float or (K,) array``: the error of one prediction
        against the sample's ground truth. A per-keypoint array is averaged for the sample's
        error (NaN entries ignored, e.g. unlabelled keypoints) and, when the sample has
        ``keypoints``, also pooled into ``error_occluded`` and ``error_visible`` according to
        the occlusion mask. None for a model without ground truth (then give ``change``).
    kinds, bank
        See :func:`resolve_kinds`. Default: the geometric kinds (and objects with a bank).
    degrees : float or iterable of float
        Target degrees in [0, 1]. Default :data:`DEFAULT_DEGREES` (0 to 70 % in steps of 10).
    change : callable or bool
        Also measure how far each prediction moves from the sample's unoccluded prediction:
        ``change(prediction, clean_prediction) -> float or (K,) array``, split like ``error``.
        True uses :func:`keypoint_distance`. Default False.
    seed : int
        Base seed of the test set (:func:`case_seed`); the same seed gives the same images.
    batch_size : int
        Images per ``predict`` call.
    with_boxes : bool
        Pass the boxes to ``predict`` too.
    progress : bool
        Show a tqdm progress bar (on stderr).
    desc : str
        The progress bar's label.

    Returns
    -------
    Table
        Rows (kind, degree, metric, mean, std, count) for the metrics ``degree`` (achieved),
        ``error`` and/or ``change`` and their ``_occluded``/``_visible`` splits (rows with no
        values are left out, e.g. occluded keypoints at degree 0), and per-case values in
        :attr:`Table.cases`. Degree 0 is the unoccluded image; it is predicted once per sample
        and reported under every kind.

    Raises
    ------
    ValueError
        If neither ``error`` nor ``change`` is given, ``batch_size`` < 1, or ``predict``
        returns the wrong number of predictions.
    """
    if not callable(predict):
        raise TypeError(f"predict must be callable; got {type(predict).__name__}")
    if error is not None and not callable(error):
        raise TypeError(f"error must be callable or None; got {type(error).__name__}")
    if change is True:
        change = keypoint_distance
    elif change is False or change is None:
        change = None
    elif not callable(change):
        raise TypeError(f"change must be a callable or a bool; got {type(change).__name__}")
    if error is None and change is None:
        raise ValueError("give an error function, change=True, or both")
    if isinstance(batch_size, bool) or not isinstance(batch_size, numbers.Integral):
        raise TypeError(f"batch_size must be a positive int; got {batch_size!r}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be a positive int; got {batch_size}")
    samples = [as_sample(s) for s in samples]
    if not samples:
        raise ValueError("samples must not be empty")
    resolved = resolve_kinds(kinds, bank)
    degrees = check_degrees(degrees)
    seed = _check_seed(seed)
    positive = [d for d in degrees if d > 0]
    n = len(samples)
    total = n * (1 + len(resolved) * len(positive))

    stats: dict[tuple[str, float], _Stats] = {}
    cases: list[CaseResult] = []
    clean_pred: list[Any] = []
    clean_boxes = [clip_box(s.box, s.image.shape) for s in samples]
    clean_values: list[tuple[float, float]] = []

    def score(i: int, pred: Any, res: Occlusion, st: _Stats) -> tuple[float, float]:
        st.add("degree", res.degree)
        err = chg = math.nan
        if error is not None:
            err = _record(
                st, "error", _per_value("error", error(pred, samples[i])), samples[i], res
            )
        if change is not None:
            value = _per_value("change", change(pred, clean_pred[i]))
            chg = _record(st, "change", value, samples[i], res)
        return err, chg

    with tqdm(total=total, desc=desc, unit="img", disable=not progress) as bar:
        # The unoccluded predictions: degree-0 results of every kind and the change reference.
        clean_stats = _Stats()
        for start in range(0, n, batch_size):
            idx = range(start, min(start + batch_size, n))
            preds = _call_predict(
                predict,
                [samples[i].image for i in idx],
                [clean_boxes[i] for i in idx],
                with_boxes,
            )
            clean_pred.extend(preds[k] for k in range(len(idx)))
            bar.update(len(idx))
        for i, s in enumerate(samples):
            res = empty_occlusion(s.image, clean_boxes[i])
            clean_values.append(score(i, clean_pred[i], res, clean_stats))

        batch: list[tuple[Case, Occlusion]] = []

        def flush() -> None:
            preds = _call_predict(
                predict, [r.image for _, r in batch], [c.box for c, _ in batch], with_boxes
            )
            for k, (case, res) in enumerate(batch):
                err, chg = score(case.sample, preds[k], res, stats[(case.kind, case.target)])
                cases.append(
                    CaseResult(
                        case.sample, case.kind, case.target, case.degree, case.seed, err, chg
                    )
                )
            bar.update(len(batch))
            batch.clear()

        index = 0
        for label, occluder in resolved:
            if 0.0 in degrees:
                stats[(label, 0.0)] = clean_stats
                for i in range(n):
                    err, chg = clean_values[i]
                    s = case_seed(seed, i, label)
                    cases.append(CaseResult(i, label, 0.0, 0.0, s, err, chg))
            for target in positive:
                stats[(label, target)] = _Stats()
                for i, sample in enumerate(samples):
                    res, case = _occlude_case(occluder, sample, i, label, target, seed, index)
                    index += 1
                    batch.append((case, res))
                    if len(batch) == batch_size:
                        flush()
        if batch:
            flush()

    rows: list[Row] = []
    for label, _ in resolved:
        for d in degrees:
            rows.extend(stats[(label, d)].rows(label, d))
    position = {label: k for k, (label, _) in enumerate(resolved)}
    cases.sort(key=lambda c: (position[c.kind], c.target, c.sample))
    return Table(tuple(rows), tuple(cases))


# --------------------------------------------------------------------------------------------
# Train kind x test kind (Fig. 5)


@dataclass(frozen=True)
class Matrix:
    """A train kind x test kind matrix of mean errors (the paper's Fig. 5).

    Attributes
    ----------
    train : tuple of str
        Row labels: what each model was trained with (e.g. ``"none"``, ``"circles"``).
    test : tuple of str
        Column labels: the test kinds.
    values : numpy.ndarray
        (len(train), len(test)) mean of ``metric`` over the selected degrees (NaN if missing).
    counts : numpy.ndarray
        The number of values behind each mean.
    metric : str
    degrees : tuple of float
        The target degrees pooled.
    """

    train: tuple[str, ...]
    test: tuple[str, ...]
    values: np.ndarray
    counts: np.ndarray
    metric: str
    degrees: tuple[float, ...]

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write one row per cell: ``train, test, metric, mean, count`` (atomic)."""
        rows = (
            (tr, te, self.metric, float(self.values[i, j]), int(self.counts[i, j]))
            for i, tr in enumerate(self.train)
            for j, te in enumerate(self.test)
        )
        return _write_csv(path, ("train", "test", "metric", "mean", "count"), rows)


def transfer_matrix(
    tables: Mapping[str, Table],
    metric: str = "error",
    degrees: Iterable[float] | None = None,
) -> Matrix:
    """Arrange models' tables into a train kind x test kind matrix.

    Parameters
    ----------
    tables : mapping
        ``{train label: Table}``, e.g. ``{"none": baseline, "circles": aug_circles}``.
    metric : str
        Which metric to pool. Default ``"error"``.
    degrees : iterable of float, optional
        Target degrees to pool (count-weighted mean of the rows' means, i.e. the mean over all
        their values). Default: every positive degree present.

    Returns
    -------
    Matrix
    """
    if not isinstance(tables, Mapping) or not tables:
        raise TypeError("tables must be a non-empty mapping {train label: Table}")
    train = tuple(str(k) for k in tables)
    test = tuple(dict.fromkeys(k for t in tables.values() for k in t.select(metric=metric).kinds))
    if degrees is None:
        chosen = sorted({d for t in tables.values() for d in t.degrees if d > 0})
    else:
        chosen = list(check_degrees(degrees))
    values = np.full((len(train), len(test)), np.nan)
    counts = np.zeros((len(train), len(test)), np.int64)
    for i, t in enumerate(tables.values()):
        for j, kind in enumerate(test):
            rows = [
                r
                for r in t.select(kind=kind, metric=metric).rows
                if any(math.isclose(r.degree, d, abs_tol=1e-12) for d in chosen)
            ]
            c = sum(r.count for r in rows)
            if c:
                values[i, j] = sum(r.mean * r.count for r in rows) / c
                counts[i, j] = c
    return Matrix(train, test, values, counts, metric, tuple(chosen))


__all__ = [
    "CASE_COLUMNS",
    "DEFAULT_DEGREES",
    "GEOMETRIC_KINDS",
    "MANIFEST",
    "MANIFEST_COLUMNS",
    "METRICS",
    "ROW_COLUMNS",
    "Case",
    "CaseResult",
    "ManifestEntry",
    "Matrix",
    "Row",
    "Sample",
    "Table",
    "as_sample",
    "case_seed",
    "check_degrees",
    "evaluate",
    "keypoint_distance",
    "occluded_test_set",
    "read_manifest",
    "resolve_kinds",
    "transfer_matrix",
    "write_test_set",
]
