"""Every optional module of every command: when it is missing, one line naming how to install it, exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import ROOT

BATCH = "pip install 'handpose[batch]'"
SIM = "pip install 'handpose[sim]'"


@pytest.mark.parametrize(
    "blocked, argv, text",
    [
        (["dask", "dask.distributed", "distributed"], ["batch", "{box}", "--out", "{out}"], BATCH),
        (["pyarrow", "pyarrow.parquet"], ["batch", "{box}", "--out", "{out}", "--workers", "0"], BATCH),
        (["mujoco"], ["batch", "{box}", "--out", "{out}", "--check", "--workers", "0"], SIM),
        (["mujoco"], ["check", "--object", "box", "--mu", "0.5"], SIM),
        (["mujoco"], ["plan", "--object", "box", "--check"], SIM),
        (
            ["matplotlib"],
            ["solve", "--object", "box", "--plot", "{tmp}/map.png"],
            "pip install 'handpose[plot]'",
        ),
        (["meshcat"], ["solve", "--object", "box", "--html", "{tmp}/s.html"], "pip install meshcat"),
        (["meshcat"], ["plan", "--object", "box", "--html", "{tmp}/p.html"], "pip install meshcat"),
        (["meshcat"], ["view", "--object", "box"], "pip install meshcat"),
    ],
)
def test_a_missing_optional_module_is_one_line(tmp_path, blocked, argv, text):
    """The command stops before any work with `error: ... needs X ...: pip install ...`, exit 2."""
    box = tmp_path / "in"
    box.mkdir()
    (box / "box.stl").write_bytes((ROOT / "objects" / "box.stl").read_bytes())
    args = [a.format(box=box, out=tmp_path / "o.parquet", tmp=tmp_path) for a in argv]
    code = (
        "import sys\n"
        f"for name in {blocked!r}:\n"
        "    sys.modules[name] = None  # `import name` now raises ImportError\n"
        "from handpose.cli import main\n"
        f"sys.exit(main({args!r}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1 and text in r.stderr, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]  # nothing written
