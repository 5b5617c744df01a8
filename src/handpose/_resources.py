"""Where the shipped objects and hand descriptions live.

In an installed wheel they are packaged as ``handpose/_data/<kind>``; in a source checkout
(including an editable install) they are the top-level ``objects/`` and ``robots/`` folders.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def data_dir(kind: str) -> Path:
    """Return the folder holding the shipped files of one kind (``objects`` or ``robots``).

    Args:
        kind: ``"objects"`` or ``"robots"``.

    Returns:
        The folder; the packaged copy wins over the checkout's.
    """
    packaged = _PACKAGE / "_data" / kind
    if packaged.is_dir():
        return packaged
    return _PACKAGE.parent.parent / kind


def shipped_names(kind: str) -> list[str]:
    """Return the names of the shipped descriptions (TOML files) of one kind, sorted."""
    folder = data_dir(kind)
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.toml"))
