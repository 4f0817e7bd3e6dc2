"""The 0.1.0 import paths keep working for one release, with a DeprecationWarning."""

import importlib
import subprocess
import sys

import pytest

from occluders._moved import MOVED


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_path_is_the_new_module_and_warns(old):
    code = (
        "import importlib, warnings\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        f"    old = importlib.import_module({old!r})\n"
        f"new = importlib.import_module({MOVED[old]!r})\n"
        "assert old is new, (old, new)\n"
        "msgs = [str(w.message) for w in caught if w.category is DeprecationWarning]\n"
        f"assert any({old!r} in m and {MOVED[old]!r} in m for m in msgs), msgs\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_old_submodule_attribute_of_the_package_warns():
    import occluders

    new = importlib.import_module("occluders.kinds.geometric")
    with pytest.warns(DeprecationWarning, match="occluders.kinds.geometric"):
        assert occluders.shapes is new  # as `import occluders; occluders.shapes` did in 0.1.0


def test_unknown_attribute_still_raises():
    import occluders

    with pytest.raises(AttributeError, match="no_such_name"):
        occluders.no_such_name  # noqa: B018


def test_importing_the_package_warns_of_nothing():
    code = (
        "import warnings\n"
        "warnings.simplefilter('error')\n"
        "import occluders, occluders.albumentations\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
