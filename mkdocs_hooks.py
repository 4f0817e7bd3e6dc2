"""MkDocs hook: links from a page to repository files outside docs/ become repository paths.

The pages link to examples and sources by relative path, which works when browsing the
repository; the site holds only docs/, so there such a link is shown as the file's path in the
repository instead. A link to a file that does not exist is reported, which fails a strict build.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any

log = logging.getLogger("mkdocs.hooks.repo_links")
LINK = re.compile(r"\[([^\]]+)\]\((\.\./[^)#\s]+)(#[^)\s]*)?\)")


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """Replace ``[text](../path)`` links that leave the docs directory."""
    docs = Path(config["docs_dir"]).resolve()
    root = docs.parent
    source = (docs / page.file.src_path).parent

    def replace(match: re.Match[str]) -> str:
        text, target = match.group(1), match.group(2)
        path = (source / target).resolve()
        if path.is_relative_to(docs):
            return match.group(0)  # inside the site: MkDocs checks it
        if not path.exists() or not path.is_relative_to(root):
            log.warning("%s links to %s, which does not exist", page.file.src_path, target)
            return match.group(0)
        return f"{text} (`{path.relative_to(root).as_posix()}` in the repository)"

    return LINK.sub(replace, markdown)
