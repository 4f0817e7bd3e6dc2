"""One command tree: `occluders bank from-voc`, the version, `python -m`, the old spellings."""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import vocgen
from packaging.version import Version

import occluders
from occluders.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def _subparser(parser, *path):
    for name in path:
        action = next(a for a in parser._actions if a.dest.endswith("command") and a.choices)
        parser = action.choices[name]
    return parser


def _options(parser):
    return sorted(
        (tuple(a.option_strings), a.dest, repr(a.default), a.nargs, a.required, a.help)
        for a in parser._actions
    )


@pytest.fixture(scope="module")
def devkit(tmp_path_factory):
    root = tmp_path_factory.mktemp("voc")
    vocgen.make_devkit(root, 8, seed=3, unsegmented=1)
    return root


def _files(bank: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(bank)): p.read_bytes() for p in sorted(bank.rglob("*")) if p.is_file()
    }


def test_bank_from_voc_writes_the_bank_voc_extract_writes(devkit, tmp_path, capsys):
    common = ["--workers", "1", "--keep-classes", "cat", "dog", "car", "bus", "--border", "4"]
    assert main(["bank", "from-voc", str(devkit), "--out", str(tmp_path / "new"), *common]) == 0
    new = capsys.readouterr()
    assert "deprecated" not in new.err
    assert main(["voc", "extract", str(devkit), "--out", str(tmp_path / "old"), *common]) == 0
    old = capsys.readouterr()
    files = _files(tmp_path / "new")
    assert {"bank.json", "manifest.csv", "pixels.npy", "report.json"} <= set(files)
    assert files == _files(tmp_path / "old")  # byte for byte
    assert json.loads(files["bank.json"])["count"] > 0
    assert old.out.replace("old", "new") == new.out
    # The old spelling says, on stderr, which command replaces it.
    assert (
        "occluders: warning: `occluders voc extract` is deprecated; use `occluders bank "
        "from-voc` (the same options); `voc extract` goes in 0.3.0"
    ) in old.err.splitlines()


def test_bank_from_voc_takes_every_option_of_voc_extract():
    parser = build_parser()
    new = _subparser(parser, "bank", "from-voc")
    old = _subparser(parser, "voc", "extract")
    assert _options(new) == _options(old)
    assert new.get_default("func") is not old.get_default("func")  # only the old one warns
    assert "--include-truncated" in new.format_help() and "ROOT" in new.format_help()


def test_help_lists_from_voc_beside_the_other_sources(capsys):
    with pytest.raises(SystemExit):
        main(["bank", "--help"])
    text = capsys.readouterr().out
    assert text.index("from-voc") < text.index("from-coco") < text.index("from-folder")
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "use `occluders bank from-voc`" in capsys.readouterr().out


def _version_of_changelog() -> str:
    """Return the version of the top heading of CHANGELOG.md (``Unreleased`` as it is)."""
    for line in (ROOT / "CHANGELOG.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"## \[?([^]\s]+)\]?", line)
        if m:
            return m.group(1)
    raise AssertionError("CHANGELOG.md has no ## heading")


def _released(text: str) -> list[Version]:
    return [Version(m.group(1)) for m in re.finditer(r"^## \[?(\d+\.\d+\.\d+)\]?", text, re.M)]


def _pyproject(key: str) -> str:
    """Return a ``key = "value"`` of pyproject.toml's [project] or [project.scripts] table."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    m = re.search(rf'^{re.escape(key)} = "([^"]+)"', text, re.M)
    assert m, key
    return m.group(1)


def test_version_is_one_number_everywhere(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"occluders {occluders.__version__}"
    assert _pyproject("version") == occluders.__version__
    top = _version_of_changelog()
    if top == "Unreleased":  # changes not yet released: the version is at least the last one
        changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
        assert all(Version(occluders.__version__) >= v for v in _released(changelog))
    else:
        assert top == occluders.__version__


def test_installed_metadata_names_the_version():
    try:
        dist = importlib.metadata.distribution("occluders")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("occluders is not installed (run from a checkout)")
    url = json.loads(dist.read_text("direct_url.json") or "{}").get("url", "")
    if url.startswith("file://") and Path(url[len("file://") :]).resolve() != ROOT:
        pytest.skip(f"the installed occluders is another checkout ({url})")
    # An editable install keeps the version it was installed with: reinstall after a bump.
    assert dist.version == occluders.__version__


@pytest.mark.parametrize("module", ["occluders", "occluders.cli"])
def test_python_m_runs_the_command(module, tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", module, "--version"], capture_output=True, text=True, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"occluders {occluders.__version__}"


def test_console_script_is_the_main_of_the_package():
    module, _, name = _pyproject("occluders").partition(":")
    assert getattr(importlib.import_module(module), name) is main


@pytest.mark.parametrize("name", ["make_row_occluders", "add_parser"])
def test_names_of_the_old_cli_module_warn_and_work(name):
    from occluders.cli import preview

    with pytest.warns(DeprecationWarning, match=f"occluders.cli.preview.{name}"):
        assert getattr(importlib.import_module("occluders.cli"), name) is getattr(preview, name)


def test_user_frames_are_told_from_the_package_folder():
    from occluders.cli import robustness

    assert Path(robustness._LIBRARY[0]) == Path(occluders.__file__).resolve().parent
    assert robustness._library_frame(str(Path(occluders.__file__).parent / "kinds" / "x.py"))
    assert not robustness._library_frame(str(ROOT / "examples" / "model.py"))


# -- an option several subcommands take is one option ---------------------------------------

SHARED = {
    "--fill": ["preview", "robustness", "sensitivity"],
    "--seed": ["preview", "robustness", "sensitivity", "bank split"],
    "--degrees": ["preview", "robustness"],
    "--bank": ["preview", "robustness", "sensitivity"],
    "--predict": ["robustness", "sensitivity"],
    "--error": ["robustness", "sensitivity"],
    "--with-boxes": ["robustness", "sensitivity"],
    "--batch-size": ["robustness", "sensitivity"],
    "--precision": ["robustness", "robustness-merge", "sensitivity"],
    "--no-plot": ["robustness", "robustness-merge", "sensitivity"],
    "--quiet": ["robustness", "robustness-merge", "sensitivity"],
    "--on-failure": ["robustness", "sensitivity"],
    "--failure-error": ["robustness", "sensitivity"],
    "--normalize": ["robustness", "sensitivity"],
    "--no-progress": ["preview", "robustness", "sensitivity", "bank from-voc", "bank merge"],
}


def _action(command: str, option: str):
    parser = _subparser(build_parser(), *command.split())
    return next(a for a in parser._actions if option in a.option_strings)


@pytest.mark.parametrize("option", sorted(SHARED))
def test_an_option_of_several_subcommands_is_parsed_and_worded_alike(option):
    actions = [_action(command, option) for command in SHARED[option]]
    first = actions[0]
    for a in actions[1:]:
        assert (a.type, a.metavar, a.choices, a.const) == (
            first.type,
            first.metavar,
            first.choices,
            first.const,
        ), a
    # Each help names what the option is for in its own command, in one wording.
    pattern = {
        "--fill": r"^fill( of .+)?: black, white, ",
        "--seed": r"^seed of .+ \(default: 0\)$",
        "--degrees": r"^requested degrees of occlusion in \[0, 1\]",
        "--bank": r"^segment bank directory for ",
    }.get(option)
    if pattern:
        for a in actions:
            assert re.search(pattern, a.help), a.help


BATCH = "argument --batch-size: must be an integer of at least 1; got 0"
PRECISION = "argument --precision: must be a non-negative integer; got -1"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["robustness", "D", "--batch-size", "0"], BATCH),
        (["sensitivity", "D", "--predict", "m:f", "--batch-size", "0"], BATCH),
        (["robustness", "D", "--precision", "-1"], PRECISION),
        (["robustness", "merge", "OUT", "--precision", "-1"], PRECISION),
        (["sensitivity", "D", "--predict", "m:f", "--precision", "-1"], PRECISION),
    ],
)
def test_a_bad_shared_option_is_refused_alike_before_any_work(argv, message, capsys):
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith(f"error: {message}")
