"""Small file helpers: atomic writes and TOML reading."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from handpose.exceptions import InputError, OutputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib


def write_atomic(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    A reader sees either the old file or the whole new one, never a half-written file; if
    anything fails the old file is left untouched. A destination that exists and is not a
    regular file (``/dev/null``, a named pipe, a terminal) is written to in place: it
    cannot be replaced, and must not be.

    Args:
        path: destination file; its folder must exist.
        data: the bytes (or text, written as UTF-8).

    Returns:
        The destination path.

    Raises:
        OutputError: the folder does not exist or cannot be written, or ``path`` is a folder.
    """
    dest = Path(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    folder = dest.parent if str(dest.parent) else Path(".")
    if dest.is_dir():
        raise OutputError(f"cannot write '{dest}': it is a directory")
    if dest.exists() and not dest.is_file():
        try:
            with open(dest, "wb") as fh:
                fh.write(data)
        except OSError as err:
            raise OutputError(f"cannot write '{dest}': {err.strerror}") from err
        return dest
    if not folder.is_dir():
        raise OutputError(f"cannot write '{dest}': directory '{folder}' does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=folder)
    except OSError as err:
        raise OutputError(f"cannot write '{dest}': {err.strerror}") from err
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        mode = 0o666 & ~_umask()
        os.chmod(tmp, mode)
        os.replace(tmp, dest)
    except OSError as err:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise OutputError(f"cannot write '{dest}': {err.strerror}") from err
    return dest


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a TOML file.

    Raises:
        InputError: the file is missing, unreadable or not valid TOML.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as err:
        raise InputError(f"file not found: '{p}'") from err
    except IsADirectoryError as err:
        raise InputError(f"'{p}' is a directory, not a TOML file") from err
    except OSError as err:
        raise InputError(f"cannot read '{p}': {err.strerror}") from err
    except UnicodeDecodeError as err:
        raise InputError(f"'{p}' is not a TOML file: it is not UTF-8 text") from err
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"'{p}' is not valid TOML: {err}") from err
