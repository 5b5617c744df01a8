"""The engine: MuJoCo is an optional extra, and its absence says how to install it."""

from __future__ import annotations

import sys

import pytest

from handpose.exceptions import InputError

pytest.importorskip("mujoco")

from handpose.sim import check as hsim  # noqa: E402
from tests.sim.grasps import planned  # noqa: E402


def test_missing_mujoco_says_how_to_install(monkeypatch, tmp_path):
    """Without MuJoCo: an InputError naming the extra; the CLI: one line, exit 2, nothing written."""
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(InputError, match=r"pip install 'handpose\[sim\]'"):
        hsim.run_check(planned("box", "none"))
    from handpose import cli

    out = tmp_path / "r.json"
    code = cli.main(["check", "--object", "box", "--mu", "0.5", "--json", str(out)])
    assert code == 2 and not out.exists()
