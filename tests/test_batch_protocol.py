"""What the batched controller needs of a layout is declared, not looked up by attribute name."""

import pytest

torch = pytest.importorskip("torch")

from occluders.torch import batch_control  # noqa: E402
from occluders.torch.batch_layouts import COUNTINGS, LAYOUTS, BatchLayout  # noqa: E402
from occluders.torch.batch_mixture import MixedLayout  # noqa: E402
from occluders.torch.batch_objects import ObjectLayout  # noqa: E402


@pytest.mark.parametrize(
    "layout", [*LAYOUTS.values(), ObjectLayout, MixedLayout], ids=lambda c: c.__name__
)
def test_every_layout_says_how_it_is_counted(layout):
    assert layout.COUNTING in COUNTINGS
    if layout.COUNTING == "spans":  # counted by the controller from its row spans
        assert layout.at_rows is not BatchLayout.at_rows
        assert layout.cover_in_box is BatchLayout.cover_in_box  # and not by itself
    else:
        assert layout.cover_in_box is not BatchLayout.cover_in_box
    if layout.COUNTING == "levels":
        assert layout.count_and_level is not BatchLayout.count_and_level
    if layout.COUNTING == "kinds":
        assert callable(layout.cover_in_box_where)


def test_the_controller_finds_no_method_by_name():
    import inspect

    source = inspect.getsource(batch_control)
    assert 'getattr(layout, "' not in source and "hasattr(layout" not in source
