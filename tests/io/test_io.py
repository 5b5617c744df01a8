"""Atomic writes and TOML reading."""

from __future__ import annotations

import os

import pytest

from handpose._io import read_toml, write_atomic
from handpose.exceptions import InputError, OutputError


def test_write_atomic_replaces_the_whole_file(tmp_path):
    """The destination holds exactly the new data and no temporary file remains."""
    p = tmp_path / "a.json"
    p.write_text("old old old old")
    write_atomic(p, "new")
    assert p.read_text() == "new"
    assert os.listdir(tmp_path) == ["a.json"]


def test_write_atomic_refuses_missing_folders_and_directories(tmp_path):
    """A missing folder or a directory as destination raise OutputError, writing nothing."""
    with pytest.raises(OutputError, match="does not exist"):
        write_atomic(tmp_path / "no" / "a.json", "x")
    with pytest.raises(OutputError, match="directory"):
        write_atomic(tmp_path, "x")
    assert os.listdir(tmp_path) == []


def test_write_atomic_keeps_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    """If the write fails half-way, the old file is untouched and the temporary is removed."""
    p = tmp_path / "a.json"
    p.write_text("keep")

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OutputError, match="No space left"):
        write_atomic(p, "new")
    assert p.read_text() == "keep"
    assert os.listdir(tmp_path) == ["a.json"]


def test_read_toml_errors(tmp_path):
    """Missing and invalid TOML files raise InputError."""
    with pytest.raises(InputError, match="not found"):
        read_toml(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("a = [")
    with pytest.raises(InputError, match="not valid TOML"):
        read_toml(bad)
