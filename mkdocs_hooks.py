"""MkDocs hooks: repository links and the docstrings' cross-references.

The pages link to examples and sources by relative path, which works when browsing the
repository; the site holds only docs/, so there such a link is shown as the file's path in the
repository instead. A link to a file that does not exist is reported, which fails a strict build.

The docstrings cross-reference in Sphinx's roles (``:func:`~occluders.Circles```), which
readers of the source and of ``help()`` know; on the API pages each becomes a link to the
object's entry where the site documents it (mkdocs-autorefs resolves them), else its name.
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


ROLE = re.compile(r":(?:func|class|meth|mod|data|attr|exc|obj):<code>(~?)([\w.]+)(\(\))?</code>")


def on_page_content(html: str, page: Any, config: Any, files: Any) -> str:
    """Turn the docstrings' Sphinx roles into (optional) cross-references."""

    def replace(match: re.Match[str]) -> str:
        short, path, call = match.group(1), match.group(2), match.group(3) or ""
        title = path.rsplit(".", 1)[-1] if short else path
        return f'<autoref identifier="{path}" optional><code>{title}{call}</code></autoref>'

    return ROLE.sub(replace, html)
