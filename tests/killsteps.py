"""Run an ``occluders`` command in a subprocess that kills itself at its k-th install step.

The steps are the calls of the functions named (``"module:function"``), of ``os.rename`` and
``os.replace``, and the middle of every ``shutil.rmtree`` (half of the files removed first).
With ``mode="no-exchange"``, directories are never exchanged (the fallback of file systems
that cannot), so an install renames the old directory aside first.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence

_KILLER = """
import importlib, json, os, shutil, signal, sys
import occluders.atomic as A
from occluders.cli import main

k, mode = int(sys.argv[1]), sys.argv[2]
wraps, argv = json.loads(sys.argv[3]), json.loads(sys.argv[4])
count = 0

def step():
    global count
    count += 1
    if count == k:
        os.kill(os.getpid(), signal.SIGKILL)

def wrap(mod, name):
    f = getattr(mod, name)
    def g(*a, **kw):
        step()
        return f(*a, **kw)
    setattr(mod, name, g)

if mode == "no-exchange":
    A.exchange_directories = lambda a, b: False
for spec in wraps:
    module, name = spec.split(":")
    wrap(importlib.import_module(module), name)
for name in ("rename", "replace"):
    wrap(os, name)
rmtree = shutil.rmtree

def half_rmtree(path, *a, **kw):
    files = sorted(p for p in os.listdir(path) if os.path.isfile(os.path.join(path, p)))
    for p in files[: len(files) // 2]:
        os.unlink(os.path.join(path, p))
    step()
    return rmtree(path, *a, **kw)

shutil.rmtree = half_rmtree
code = main(argv)
print("finished", count)
sys.exit(code)
"""

INSTALL_STEPS = ("occluders.atomic:fsync_path", "occluders.atomic:exchange_directories")
"""The steps of :func:`occluders.atomic.install_directory`."""


def kill_at(
    k: int, mode: str, argv: Sequence[str], wraps: Sequence[str] = INSTALL_STEPS, cwd=None
) -> bool:
    """Run ``occluders argv`` killed at step k; return True if it finished instead."""
    proc = subprocess.run(
        [sys.executable, "-c", _KILLER, str(k), mode, json.dumps(list(wraps)), json.dumps(argv)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )
    if proc.returncode == -9:
        return False
    assert proc.returncode == 0 and "finished" in proc.stdout, (k, proc.returncode, proc.stderr)
    return True
