"""MkDocs hook: Sphinx roles in docstrings (``:func:`x```) shown as the code they name."""

from __future__ import annotations

import re

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|exc|obj):(<code>)")


def on_page_content(html: str, **kwargs: object) -> str:
    """Drop the role prefix the Google-style docstrings keep from Sphinx."""
    return ROLE.sub(r"\1", html)
