"""Import paths of 0.1.0 that moved in 0.2.0, kept working for one release.

``import occluders.shapes`` (and every other path in :data:`MOVED`) still works: it gives the
module at its new path, the very same module object (so attributes and ``monkeypatch`` act on
one module), with a :class:`DeprecationWarning` that names the new path. The old paths go in
0.3.0.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

MOVED: dict[str, str] = {
    "occluders.occlusion": "occluders.core.occlusion",
    "occluders.params": "occluders.core.params",
    "occluders.fill": "occluders.core.fill",
    "occluders.layout": "occluders.core.layout",
    "occluders.control": "occluders.core.control",
    "occluders.occluder": "occluders.core.occluder",
    "occluders.policy": "occluders.core.policy",
    "occluders.shapes": "occluders.kinds.geometric",
    "occluders.objects": "occluders.kinds.objects",
    "occluders._segment_kernels": "occluders.kinds._segment_kernels",
    "occluders._segment_kernels_numpy": "occluders.kinds._segment_kernels_numpy",
    "occluders.cli_args": "occluders.cli.args",
    "occluders.bank_cli": "occluders.cli.bank",
    "occluders.robustness.cli": "occluders.cli.robustness",
    "occluders.robustness.sensitivity_cli": "occluders.cli.sensitivity",
    "occluders.robustness.output": "occluders.cli.output",
    "occluders.people": "occluders.adapters",
}
"""Old module path -> new module path."""


class _Alias(importlib.abc.Loader):
    """Loads an old path as the module at its new path."""

    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(
            f"{spec.name} moved to {self.new} in occluders 0.2.0; import it from there "
            f"(the old path goes in 0.3.0)",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(self.new)

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module at the new path is already imported."""


class _Finder(importlib.abc.MetaPathFinder):
    """Finds the old paths of :data:`MOVED`."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(new))


if not any(isinstance(f, _Finder) for f in sys.meta_path):
    sys.meta_path.insert(0, _Finder())
