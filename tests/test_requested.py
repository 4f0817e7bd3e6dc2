"""The requested degree is called ``requested``; ``target`` is the ground truth of a sample.

``Occlusion.target``, ``Case.target`` and ``CaseResult.target`` (and the ``target=`` keyword of
their constructors) still work for one release, with a DeprecationWarning naming ``requested``.
The files keep their ``target`` column: scripts that read them go on working.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import occluders as occ
from occluders import robustness as rb
from occluders.core.occlusion import Occlusion, empty_occlusion

IMAGE = np.full((40, 40, 3), 120, np.uint8)
BOX = (4, 4, 36, 36)


def _same(prediction, clean):
    return abs(prediction - clean)


def _occlusion(**kw):
    base = {"image": IMAGE, "mask": np.zeros((40, 40), bool), "degree": 0.0, "box": BOX}
    return Occlusion(**base, **kw)


def test_an_occlusion_holds_the_requested_degree():
    res = occ.Circles()(IMAGE, BOX, degree=0.3, rng=0)
    assert res.requested == 0.3
    assert abs(res.degree - res.requested) <= 0.005
    assert "requested=0.3000" in repr(res) and "target" not in repr(res)
    assert [f.name for f in dataclasses.fields(Occlusion)] == [
        "image", "mask", "degree", "box", "requested", "kind", "box_degree", "region", "aimed",
    ]  # fmt: skip
    assert _occlusion(requested=0.25, kind="x").requested == 0.25
    assert empty_occlusion(IMAGE, BOX).requested == 0.0


def test_the_requested_degree_of_a_policy_and_of_people():
    policy = occ.RandomOcclusion("circles", degree=(0.2, 0.4), p=1.0)
    res = policy(IMAGE, BOX, rng=3)
    assert 0.2 <= res.requested <= 0.4
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing in the library reads the old name
        repr(res)
        rb.evaluate(lambda ims: [0.0] * len(ims), [(IMAGE, BOX)], change=_same, kinds="circles",
                    degrees=(0, 0.3), bootstrap=0, progress=False)  # fmt: skip


def test_occlusion_target_is_a_deprecated_alias():
    res = occ.Circles()(IMAGE, BOX, degree=0.3, rng=0)
    with pytest.warns(DeprecationWarning, match=r"Occlusion\.target is deprecated.*requested"):
        assert res.target == res.requested == 0.3
    with pytest.warns(DeprecationWarning, match=r"Occlusion\(target=\.\.\.\).*requested="):
        old = _occlusion(target=0.5, kind="x")
    assert old.requested == 0.5
    with pytest.raises(TypeError, match="requested or target"):
        _occlusion(requested=0.5, target=0.5, kind="x")
    with pytest.raises(TypeError, match="requested"):
        _occlusion(kind="x")


def test_occlusion_stays_frozen_and_positional():
    res = _occlusion(requested=0.1, kind="x")
    positional = Occlusion(IMAGE, res.mask, 0.0, BOX, 0.1, "x")
    assert (positional.requested, positional.kind) == (0.1, "x")
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.requested = 0.2  # type: ignore[misc]
    assert dataclasses.replace(res, requested=0.4).requested == 0.4


def test_case_and_case_result_hold_the_requested_degree():
    (case, res), *_ = rb.occluded_test_set([(IMAGE, BOX)], "circles", [0.3], seed=1)
    assert case.requested == 0.3 == res.requested
    assert [f.name for f in dataclasses.fields(rb.Case)][3] == "requested"
    with pytest.warns(DeprecationWarning, match=r"Case\.target is deprecated.*requested"):
        assert case.target == 0.3
    with pytest.warns(DeprecationWarning, match=r"Case\(target=\.\.\.\).*requested="):
        old = rb.Case(index=0, sample=0, kind="k", target=0.2, degree=0.2, seed=1, box=BOX)
    assert old == rb.Case(0, 0, "k", 0.2, 0.2, 1, BOX)
    with pytest.raises(TypeError, match="requested or target"):
        rb.Case(0, 0, "k", 0.2, 0.2, 1, BOX, target=0.2)

    table = rb.evaluate(lambda ims: [0.0] * len(ims), [(IMAGE, BOX)], change=_same,
                        kinds="circles", degrees=(0, 0.3), bootstrap=0, progress=False)  # fmt: skip
    result = table.cases[-1]
    assert result.requested == 0.3
    with pytest.warns(DeprecationWarning, match=r"CaseResult\.target is deprecated.*requested"):
        assert result.target == 0.3
    with pytest.warns(DeprecationWarning, match=r"CaseResult\(target=\.\.\.\)"):
        assert rb.CaseResult(0, "k", target=0.3, degree=0.3, seed=1).requested == 0.3


def test_the_files_keep_their_target_column(tmp_path):
    table = rb.evaluate(lambda ims: [0.0] * len(ims), [(IMAGE, BOX)], change=_same,
                        kinds="circles", degrees=(0, 0.3), bootstrap=0, progress=False)  # fmt: skip
    table.cases_to_csv(tmp_path / "cases.csv")
    header = (tmp_path / "cases.csv").read_text().splitlines()[0]
    assert header == "sample,kind,target,degree,seed,error,change,failed,repeat,drawn"
    assert rb.CASE_COLUMNS[2] == "target"
    rb.write_test_set(tmp_path / "set", [(IMAGE, BOX)], "circles", [0.3])
    assert rb.MANIFEST_COLUMNS[3] == "target"
    (entry,) = [e for e in rb.read_manifest(tmp_path / "set") if e.case.requested > 0]
    assert entry.case.requested == 0.3


def test_the_sample_target_is_the_ground_truth():
    truth = np.ones((3, 2))
    sample = rb.as_sample({"image": IMAGE, "bbox": BOX, "target": truth})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert sample.target is truth
