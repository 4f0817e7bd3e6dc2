"""Repeats in the written test set, the default progress bar, and the failure note's wording."""

from __future__ import annotations

import numpy as np
import pytest

from occluders import robustness as rb

H = W = 32
BOX = (4, 6, 28, 26)
KP = np.array([[6.5, 8.5], [20.5, 18.5]])


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(8)
    return [
        rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, KP, KP) for _ in range(3)
    ]


def predict(images):
    return [KP.copy() for _ in images]


def test_written_test_set_has_the_cases_of_evaluate_with_repeats(samples, tmp_path):
    table = rb.evaluate(predict, samples, rb.keypoint_error, "bars", [0, 0.3, 0.6], repeats=3,
                        seed=4, bootstrap=0, progress=False)  # fmt: skip
    written = rb.write_test_set(tmp_path / "ts", samples, "bars", [0, 0.3, 0.6], seed=4,
                                repeats=3, progress=False)  # fmt: skip
    key = lambda c: (c.requested, c.sample, c.repeat)  # noqa: E731
    evaluated = sorted(((key(c), c.seed, c.degree) for c in table.cases), key=lambda x: x[0])
    assert sorted(((key(c), c.seed, c.degree) for c in written), key=lambda x: x[0]) == evaluated
    assert len(written) == 3 + 2 * 3 * 3  # clean once per sample, 3 layouts per positive degree
    entries = rb.read_manifest(tmp_path / "ts")
    assert [e.case.repeat for e in entries] == [c.repeat for c in written]
    assert {e.case.repeat for e in entries} == {0, 1, 2}
    with pytest.raises(ValueError, match="repeats"):
        rb.write_test_set(tmp_path / "bad", samples, "bars", [0.3], repeats=0, progress=False)


def test_an_older_manifest_still_reads(samples, tmp_path):
    rb.write_test_set(tmp_path / "ts", samples, "bars", [0, 0.3], progress=False)
    path = tmp_path / "ts" / "manifest.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(",".join(line.split(",")[:12]) for line in lines) + "\n")
    entries = rb.read_manifest(tmp_path / "ts")
    assert len(entries) == 6 and {e.case.repeat for e in entries} == {0}


def test_progress_is_shown_only_on_a_terminal_by_default(samples, capsys, tmp_path):
    rb.evaluate(predict, samples, rb.keypoint_error, "bars", [0, 0.3], bootstrap=0)
    rb.write_test_set(tmp_path / "ts", samples, "bars", [0.3])
    assert capsys.readouterr().err == ""  # pytest's stderr is no terminal: no bar


def test_the_failure_note_names_only_what_was_measured(samples):
    def sometimes(images):
        return [None if k % 2 else KP.copy() for k in range(len(images))]

    args = ("bars", [0, 0.3])
    plain = rb.evaluate(sometimes, samples, rb.keypoint_error, *args, progress=False)
    assert "the error averages the other cases" in plain.notes[0]
    both = rb.evaluate(sometimes, samples, rb.keypoint_error, *args, change=True, progress=False)
    assert "the error and change average the other cases" in both.notes[0]
    penalised = rb.evaluate(sometimes, samples, rb.keypoint_error, *args, on_failure="penalty",
                            failure_error=9.0, progress=False)  # fmt: skip
    assert "each is given the error 9" in penalised.notes[0]
