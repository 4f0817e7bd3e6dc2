"""Plots that read well: every kind visible where curves coincide, bands apart, honest n=."""

from __future__ import annotations

import numpy as np
import pytest

from occluders.robustness import plots
from occluders.robustness.table import Row, Table

pytest.importorskip("matplotlib")

DEGREES = (0.0, 0.35, 0.7)


def _table():
    rows = []
    for kind in ("circles", "rectangle", "bars"):
        for d in DEGREES:
            failed = kind == "rectangle" and d == 0.7  # every rectangle prediction failed at 70 %
            if not failed:
                rows.append(Row(kind, d, "error", 1.0, 0.0, 16, 16, 0.1, 0.8, 1.2))  # coincide
            rows.append(Row(kind, d, "failure", 1.0 if failed else 0.0, 0.0, 16, 16, 0.0, 0, 0))
    return Table(tuple(rows))


@pytest.fixture
def figure(monkeypatch, tmp_path):
    saved = {}

    def capture(fig, path):
        saved["fig"] = fig
        path.write_bytes(b"")
        return path

    monkeypatch.setattr(plots, "_save_png", capture)
    plots.plot_degree_curves(_table(), tmp_path / "e.png", "error")
    return saved["fig"]


def _curves(ax):
    """The mean lines (those with markers) by legend label."""
    return {ln.get_label(): ln for ln in ax.get_lines() if ln.get_marker() not in ("None", None)}


def test_coinciding_curves_stay_apart(figure):
    error_ax, failure_ax = figure.axes[:2]
    for ax in (error_ax, failure_ax):
        lines = list(_curves(ax).values())
        assert len(lines) == 3
        assert len({ln.get_marker() for ln in lines}) == 3
        assert len({ln.get_linestyle() for ln in lines}) == 3
        xs = [tuple(ln.get_xdata()[:2]) for ln in lines]
        assert len(set(xs)) == 3  # dodged sideways: no two kinds on the same points
        first = sorted(x[0] for x in xs)
        assert max(abs(v) for v in first) <= 0.15 * 35 / 2 + 1e-9  # a small dodge only
        # every kind is there at 0 % failure too
        if ax is failure_ax:
            assert all(ln.get_ydata()[0] == 0 for ln in lines)


def test_band_edges_are_drawn_in_each_kinds_style(figure):
    ax = figure.axes[0]
    edges = [ln for ln in ax.get_lines() if ln.get_marker() in ("None", None)]
    assert len(edges) == 2 * 3  # a lower and an upper edge per kind
    assert len({(ln.get_color(), ln.get_linestyle()) for ln in edges}) == 3


def test_the_legend_counts_each_degree(figure):
    labels = set(_curves(figure.axes[0]))
    assert "rectangle (n=0–16)" in labels  # no error at 70 %: every prediction failed
    assert "circles (n=16)" in labels


def test_the_csv_keeps_the_true_degrees(tmp_path):
    _, csv_path = plots.plot_degree_curves(_table(), tmp_path / "e.png", "error")
    import csv

    with open(csv_path) as f:
        degrees = {float(r["degree"]) for r in csv.DictReader(f)}
    assert degrees == set(DEGREES)
    assert np.isfinite(sorted(degrees)).all()
