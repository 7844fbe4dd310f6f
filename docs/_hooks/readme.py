"""mkdocs hook: the site's home page is the repository's README.md.

The README links to the site's pages as ``docs/PAGE.md`` so that the links work on GitHub; on
the site, where the pages sit at the root, those links lose their ``docs/`` prefix. One copy of
the text (and of its commands, which ``tests/cli/test_readme.py`` runs in order) is kept.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

README = Path(__file__).resolve().parents[2] / "README.md"


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    """The README's text for ``index.md``, every other page unchanged."""
    if page.file.src_uri != "index.md":
        return markdown
    text = README.read_text(encoding="utf-8")
    return re.sub(r"\]\(docs/", "](", text)
