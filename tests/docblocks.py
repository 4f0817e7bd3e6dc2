"""The one way the tests run a documentation page's code blocks: in order, in one namespace.

As a reader runs them: each ``python`` block is executed after the ones before it, in one
namespace; each ``bash`` block's lines are ``occluders ...`` commands, run through
:func:`occluders.cli.main`, each of which must exit 0. Any other fenced block with a language
(``json``, ``text``, ...) is shown, not run. The working directory is the caller's (tests pass
``tmp_path`` through ``monkeypatch.chdir``).
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.M | re.S)


def blocks(page: str | Path) -> list[tuple[str, str]]:
    """Return ``(language, code)`` of every fenced block of ``page`` (relative to the repo)."""
    return BLOCK.findall((ROOT / page).read_text())


def run_page(page: str | Path, *, bash: bool = False, name: str = "__main__") -> dict[str, Any]:
    """Run ``page``'s python blocks (and, with ``bash``, its bash blocks); return the namespace.

    Raises
    ------
    AssertionError
        If the page has no python block, or a bash line is not a successful ``occluders`` call.
    """
    found = blocks(page)
    assert any(lang == "python" for lang, _ in found), f"{page} has no python blocks"
    namespace: dict[str, Any] = {"__name__": name}
    for lang, code in found:
        if lang == "python":
            exec(compile(code, str(page), "exec"), namespace)
        elif lang == "bash" and bash:
            from occluders.cli import main

            for line in code.strip().splitlines():
                argv = shlex.split(line)
                assert argv[0] == "occluders", f"{page}: {line}"
                assert main(argv[1:]) == 0, f"{page}: {line}"
    return namespace
