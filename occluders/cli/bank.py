"""The ``occluders bank`` subcommands: build segment banks, inspect, merge and split them.

``occluders bank from-voc`` builds a bank from a Pascal VOC devkit, ``from-coco`` from COCO
instances, ``from-folder`` from RGBA cut-outs; ``from-coco --people`` and ``from-folder
--keypoints FILE`` build people banks (person segments with their keypoints). ``occluders voc
extract`` is the old spelling of ``bank from-voc`` (the same options): it prints a deprecation
line on stderr and goes in 0.3.0.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..bank import (
    REPORT,
    BankError,
    BuildError,
    BuildReport,
    SegmentBank,
    format_counts,
    leftovers,
    merge_banks,
    split_bank,
)
from ..bank.writer import check_target
from . import args as cli_args
from .args import (
    CommandError,
    add_progress_option,
    progress_enabled,
    refuse_output_onto_input,
    seed,
)


def _add_build_options(
    p: argparse.ArgumentParser, *, scale: float, border: int, min_area: int
) -> None:
    p.add_argument("--out", required=True, metavar="BANK", help="bank directory to write")
    p.add_argument(
        "--min-area",
        type=int,
        default=min_area,
        metavar="PX",
        help=f"skip objects with fewer pixels than this at full resolution (default: {min_area})",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=scale,
        help=f"storage scale of the segments (default: {scale:g})",
    )
    p.add_argument(
        "--border",
        type=int,
        default=border,
        metavar="PX",
        help="diameter of the elliptical erosion that makes the soft border, 0 for a hard edge "
        f"(default: {border})",
    )
    p.add_argument(
        "--border-opacity",
        type=float,
        default=0.75,
        metavar="O",
        help="opacity of the soft border band (default: 0.75)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes (default: the number of available CPUs)",
    )
    p.add_argument(
        "--shard",
        type=cli_args.shard_of,
        default=None,
        metavar="I/N",
        help="build only shard I of N (counted from 0): every N-th source image in build order, "
        "from the I-th; join the N shard banks with `occluders bank merge` into the bank one "
        "build would write (default: the whole source)",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="fail, writing no bank, if any input file is missing or corrupt (default: skip "
        "such files, list them in BANK/report.json and on stderr, exit 0)",
    )
    add_progress_option(p)


def _add_class_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--keep-classes",
        nargs="+",
        metavar="CLASS",
        default=None,
        help="keep only objects of these classes (default: every class not excluded)",
    )
    p.add_argument(
        "--exclude-classes",
        nargs="*",
        metavar="CLASS",
        default=None,
        help="skip objects of these classes; give the flag alone to exclude none (default: person)",
    )


def _excluded(args: argparse.Namespace) -> tuple[str, ...]:
    return ("person",) if args.exclude_classes is None else tuple(args.exclude_classes)


def _progress(args: argparse.Namespace) -> bool:
    return progress_enabled(args.no_progress)


def _finish(run, args: argparse.Namespace) -> int:
    try:
        report: BuildReport = run()
    except BuildError as e:
        print(e.report.summary(), file=sys.stderr)
        print(f"occluders: error: {e}", file=sys.stderr)
        return 1
    if report.problems:
        print(
            f"{len(report.problems)} file(s) skipped as missing or corrupt:",
            file=sys.stderr,
        )
        for f, reason in report.problems:
            print(f"  {f}: {reason}", file=sys.stderr)
    print(f"wrote {args.out}: " + report.summary().splitlines()[0])
    if report.shard is not None:
        i, n = report.shard
        print(f"shard {i} of {n}: join all {n} shards with `occluders bank merge OUT SHARD...`")
    if report.problems:
        print(f"{len(report.problems)} input file(s) skipped (listed on stderr)")
    if report.skipped:
        parts = ", ".join(f"{r}: {n}" for r, n in sorted(report.skipped.items()))
        print(f"objects skipped by rule: {parts}")
    print(f"report: {Path(args.out) / REPORT}")
    return 0


def _cut_fields(args: argparse.Namespace) -> dict[str, Any]:
    """Return the rule options every source shares (area, storage scale, soft border)."""
    return {
        "min_area": args.min_area,
        "scale": args.scale,
        "border": args.border,
        "border_opacity": args.border_opacity,
    }


def _build(
    args: argparse.Namespace,
    extract: Callable[..., Any],
    *sources: tuple[str, str],
    rules: Any,
) -> int:
    """Run ``extract(*paths, out, rules, ...)`` with the common options and print its report.

    ``sources`` are the ``(name in the usage, path)`` of the inputs. ``--out`` is checked
    first, as reading a large source (a devkit tar, a COCO json) takes a while.
    """
    refuse_output_onto_input(args.out, sources)
    check_target(Path(args.out))
    return _finish(
        lambda: extract(
            *(path for _, path in sources),
            args.out,
            rules,
            workers=args.workers,
            progress=_progress(args),
            strict=args.strict,
            shard=args.shard,
        ),
        args,
    )


def _run_from_voc(args: argparse.Namespace) -> int:
    from ..voc import VocRules, extract_voc

    rules = VocRules(
        include_truncated=args.include_truncated,
        include_difficult=args.include_difficult,
        keep_classes=args.keep_classes,
        exclude_classes=_excluded(args),
        **_cut_fields(args),
    )
    return _build(args, extract_voc, ("ROOT", args.root), rules=rules)


VOC_EXTRACT_DEPRECATION = (
    "occluders: warning: `occluders voc extract` is deprecated; use `occluders bank from-voc` "
    "(the same options); `voc extract` goes in 0.3.0"
)
"""The line ``occluders voc extract`` prints on stderr before it runs ``bank from-voc``."""


def _run_voc_extract(args: argparse.Namespace) -> int:
    print(VOC_EXTRACT_DEPRECATION, file=sys.stderr)
    return _run_from_voc(args)


def _add_voc_parser(subparsers: argparse._SubParsersAction, name: str, **kwargs: Any) -> None:
    """Add the VOC build (``bank from-voc``, and ``voc extract``) under ``name``."""
    p = subparsers.add_parser(
        name,
        description=(
            "Build a segment bank from the object segments of a VOC 2012 devkit, with the "
            "rules of Sarandi et al. (2018) by default: segmented images only; no person, "
            "difficult or truncated objects; instance i+1 of SegmentationObject/<id>.png is "
            "XML object i (255 is the void band); at least 500 object pixels; a soft border "
            "(8x8 elliptical erosion, opacity 0.75); stored at half resolution. Missing or "
            "corrupt files are skipped and reported (see --strict)."
        ),
        **kwargs,
    )
    p.add_argument(
        "root",
        metavar="ROOT",
        help="the VOC2012 folder, its VOCdevkit parent, or VOCtrainval_11-May-2012.tar itself",
    )
    p.add_argument("--include-truncated", action="store_true", help="keep objects marked truncated")
    p.add_argument("--include-difficult", action="store_true", help="keep objects marked difficult")
    _add_class_options(p)
    _add_build_options(p, scale=0.5, border=8, min_area=500)
    p.set_defaults(func=_run_from_voc)


def _run_from_coco(args: argparse.Namespace) -> int:
    from ..coco import CocoPeopleRules, CocoRules, _mask_utils, extract_coco, extract_coco_people

    try:
        _mask_utils()
    except ImportError as e:
        raise CommandError(str(e)) from None

    instances, images = ("INSTANCES.json", args.instances), ("IMAGES_DIR", args.images)
    if args.people:
        options = (
            ("--keep-classes", args.keep_classes),
            ("--exclude-classes", args.exclude_classes),
        )
        given = [option for option, value in options if value is not None]
        if given:
            raise CommandError(
                f"{' and '.join(given)} cannot be given with --people (it keeps the people of "
                "--category)"
            )
        people = CocoPeopleRules(
            category=args.category,
            include_crowd=args.include_crowd,
            min_keypoints=args.min_keypoints,
            **_cut_fields(args),
        )
        return _build(args, extract_coco_people, instances, images, rules=people)
    for option, value, default in (("--category", args.category, "person"),
                                   ("--min-keypoints", args.min_keypoints, 1)):  # fmt: skip
        if value != default:
            raise CommandError(f"{option} applies to people banks only: add --people")
    rules = CocoRules(
        include_crowd=args.include_crowd,
        keep_classes=args.keep_classes,
        exclude_classes=_excluded(args),
        **_cut_fields(args),
    )
    return _build(args, extract_coco, instances, images, rules=rules)


def _run_from_folder(args: argparse.Namespace) -> int:
    from ..folder import FolderRules, extract_folder, extract_folder_people

    if args.keypoints is not None:
        rules = FolderRules(class_name=args.class_name or "person", **_cut_fields(args))
        sources = (("DIR", args.folder), ("--keypoints", args.keypoints))
        return _build(args, extract_folder_people, *sources, rules=rules)
    rules = FolderRules(class_name=args.class_name or "object", **_cut_fields(args))
    return _build(args, extract_folder, ("DIR", args.folder), rules=rules)


def _run_info(args: argparse.Namespace) -> int:
    found = leftovers(args.bank)
    try:
        bank = SegmentBank(args.bank)
    except BankError as e:
        if found:
            e.args = (f"{e} ({len(found)} leftover(s) of interrupted builds beside it)",)
        raise
    meta = bank.meta
    print(f"bank {bank.path}: {len(bank)} segments from {meta.get('source', '?')}")
    if bank.skeleton is not None:
        print(
            f"people bank: keypoints of skeleton {bank.skeleton.name} "
            f"({len(bank.skeleton)} keypoints, {len(bank.skeleton.flip_pairs)} flip pairs)"
        )
    print(f"pixels: {meta['nbytes'] / 2**20:.1f} MiB (RGBA uint8)")
    shard = meta.get("shard")
    if isinstance(shard, dict):
        print(
            f"shard {shard.get('index')} of {shard.get('count')} of a build of "
            f"{shard.get('tasks')} source images (join the shards with `occluders bank merge`)"
        )
    if len(bank):
        print(format_counts(bank.counts()))
    report = bank.path / REPORT
    if report.is_file():
        import json

        try:
            data = json.loads(report.read_text(encoding="utf-8"))
            skipped = data.get("problem_files") if isinstance(data, dict) else None
        except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
            print(f"{report} cannot be read ({type(e).__name__}); the bank itself is fine")
        else:
            if skipped:
                print(f"{skipped} input file(s) were skipped as missing or corrupt")
    for item in found:
        state = (
            "in use by a running build, or made on another machine: left alone"
            if item.active
            else "removed by the next build"
        )
        print(f"leftover of an interrupted {_LEFTOVER_KIND[item.kind]}: {item.path} ({state})")
    return 0


_LEFTOVER_KIND = {"partial": "build", "old": "rebuild (the replaced bank)", "split": "split"}


def _run_split(args: argparse.Namespace) -> int:
    counts = split_bank(args.bank, args.test_fraction, args.seed)
    print(
        f"split {args.bank}: test fraction {args.test_fraction:g}, seed {args.seed} "
        "(whole source images go to one split)"
    )
    print(format_counts(counts))
    return 0


def _run_merge(args: argparse.Namespace) -> int:
    refuse_output_onto_input(args.out, [("SHARD", s) for s in args.shards], option="OUT")
    check_target(Path(args.out), "OUT")
    report = merge_banks(args.out, args.shards, progress=_progress(args))
    print(
        f"merged {len(args.shards)} shard(s) into {args.out}: " + report.summary().splitlines()[0]
    )
    if report.problems:
        print(f"{len(report.problems)} input file(s) were skipped (see the report)")
    print(f"report: {Path(args.out) / REPORT}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bank`` subcommands, and ``voc extract`` (the old spelling of ``bank from-voc``)."""
    bank = subparsers.add_parser(
        "bank",
        help="build, inspect, merge and split segment banks",
        description=(
            "Build a segment bank from Pascal VOC, COCO or a folder of cut-outs; inspect it, "
            "join the shards of a sharded build, or split it into train and test."
        ),
    )
    sub = bank.add_subparsers(dest="bank_command", required=True, metavar="COMMAND")
    _add_voc_parser(
        sub, "from-voc", help="build a bank from a Pascal VOC 2012 devkit (folder or tar)"
    )
    coco = sub.add_parser(
        "from-coco",
        help="build a bank from a COCO instances json (needs pycocotools)",
        description=(
            "Build a segment bank from COCO-format instance annotations (polygons and RLE). "
            "Same defaults as `bank from-voc`: no person, no crowd annotations, at least "
            "500 object pixels, soft border, half resolution. With --people, a people bank "
            "instead: the people of a person keypoints file, each with its keypoints."
        ),
    )
    coco.add_argument("instances", metavar="INSTANCES.json", help="COCO instances file")
    coco.add_argument("images", metavar="IMAGES_DIR", help="folder holding the images")
    coco.add_argument("--include-crowd", action="store_true", help="keep iscrowd=1 annotations")
    coco.add_argument(
        "--people",
        action="store_true",
        help="build a people bank instead: the annotations of --category with their keypoints "
        "(a person keypoints file, e.g. person_keypoints_train2017.json), for occluders.People",
    )
    coco.add_argument(
        "--category",
        default="person",
        help="with --people: the category of the people (default: person)",
    )
    coco.add_argument(
        "--min-keypoints",
        type=int,
        default=1,
        metavar="N",
        help="with --people: skip people with fewer labelled keypoints (default: 1)",
    )
    _add_class_options(coco)
    _add_build_options(coco, scale=0.5, border=8, min_area=500)
    coco.set_defaults(func=_run_from_coco)

    folder = sub.add_parser(
        "from-folder",
        help="build a bank from RGBA PNG cut-outs",
        description=(
            "Build a segment bank from the RGBA PNG cut-outs below DIR (alpha = opacity). "
            "A file's class is the first folder below DIR holding it; files directly in DIR "
            "get --class-name. Each cut-out is cropped to its non-transparent pixels. With "
            "--keypoints FILE, a people bank: each cut-out keeps its keypoints."
        ),
    )
    folder.add_argument("folder", metavar="DIR", help="folder of RGBA PNG files")
    folder.add_argument(
        "--class-name",
        default=None,
        help="class of the PNGs directly in DIR (default: object; person with --keypoints)",
    )
    folder.add_argument(
        "--keypoints",
        default=None,
        metavar="FILE",
        help='build a people bank: FILE is JSON {"skeleton": "coco", "keypoints": '
        '{"a.png": [x1, y1, v1, ...], ...}} with each cut-out\'s keypoints in its own pixels; '
        "PNGs it does not list are skipped (see docs/people.md)",
    )
    _add_build_options(folder, scale=1.0, border=0, min_area=1)
    folder.set_defaults(func=_run_from_folder)

    info = sub.add_parser(
        "info",
        help="print a bank's segment counts per class and split",
        description="Print a bank's size and its segment counts per class and split.",
    )
    info.add_argument("bank", metavar="BANK", help="bank directory")
    info.set_defaults(func=_run_info)

    merge = sub.add_parser(
        "merge",
        help="join the shard banks of a sharded build into one bank",
        description=(
            "Join the N shard banks of one build (made with --shard I/N) into the bank a single "
            "build of the same source and options writes: the same segments in the same order, "
            "byte for byte the same files. Refuses shards of different sources or options, "
            "duplicate or missing shards, and a bank that is not a shard. OUT is written "
            "atomically and may be absent, empty, or a bank (replaced)."
        ),
    )
    merge.add_argument("out", metavar="OUT", help="bank directory to write")
    merge.add_argument("shards", nargs="+", metavar="SHARD", help="the shard banks, any order")
    add_progress_option(merge)
    merge.set_defaults(func=_run_merge)

    split = sub.add_parser(
        "split",
        help="assign every segment to train or test",
        description=(
            "Assign every segment to train or test and rewrite the manifest. Whole source "
            "images go to one split (objects of one photo share context), stratified by class "
            "(each image counts for its rarest class), ranked by a hash of the image id and "
            "the seed: the same on every machine, whatever the row order."
        ),
    )
    split.add_argument("bank", metavar="BANK", help="bank directory")
    split.add_argument(
        "--test-fraction",
        type=float,
        default=0.2,
        help="fraction of each class's segments to put in test (default: 0.2)",
    )
    split.add_argument("--seed", type=seed, default=0, help="seed of the hash (default: 0)")
    split.set_defaults(func=_run_split)

    voc = subparsers.add_parser(
        "voc",
        help="deprecated: use `occluders bank from-voc` (the same options)",
        description="`occluders voc extract` is `occluders bank from-voc`; it goes in 0.3.0.",
    )
    voc_sub = voc.add_subparsers(dest="voc_command", required=True, metavar="COMMAND")
    _add_voc_parser(voc_sub, "extract", help="deprecated: use `occluders bank from-voc`")
    voc_sub.choices["extract"].set_defaults(func=_run_voc_extract)


__all__ = ["add_parser"]
