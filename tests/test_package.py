"""The package: public API, lazy imports, and a wheel that carries its data."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import handpose
from tests.conftest import ROOT


def test_all_is_sorted_and_every_name_resolves():
    """__all__ is sorted and each exported name exists."""
    assert handpose.__all__ == sorted(handpose.__all__)
    for name in handpose.__all__:
        assert getattr(handpose, name) is not None


def test_a_module_with_all_exports_every_public_function_and_class():
    """`from handpose.planning.planner import *` gives plan: each __all__ lists the module's own API too."""
    import importlib
    import inspect

    for name in ("planning.planner",):
        module = importlib.import_module(f"handpose.{name}")
        own = {
            n
            for n, v in vars(module).items()
            if not n.startswith("_")
            and (inspect.isfunction(v) or inspect.isclass(v))
            and v.__module__ == module.__name__
        }
        assert own <= set(module.__all__), (name, own - set(module.__all__))
        assert all(hasattr(module, n) for n in module.__all__)


def test_import_is_lazy():
    """`import handpose` loads neither trimesh, Pinocchio, scipy, meshcat, matplotlib nor asyncio."""
    code = (
        "import sys, handpose;"
        "heavy = ['trimesh', 'pinocchio', 'scipy', 'meshcat', 'matplotlib', 'fcl', 'asyncio'];"
        "print([m for m in heavy if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_cli_help_is_lazy():
    """`handpose --help` imports none of the heavy libraries either."""
    code = (
        "import sys\nfrom handpose import cli\ntry:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = ('trimesh', 'pinocchio', 'scipy', 'meshcat')\n"
        "print([m for m in heavy if m in sys.modules], file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stderr.strip().splitlines()[-1] == "[]"


def test_python_api_mirrors_the_cli():
    """load_object -> project_contacts -> build_grasp -> optimal_posture gives the CLI's answer."""
    obj = handpose.load_object("box")
    contacts = handpose.project_contacts(obj, obj.default_contacts)
    grasp = handpose.build_grasp(obj, contacts)
    res = handpose.optimal_posture(grasp)
    sol = handpose.solve(handpose.Scene(object="box"))
    assert sol.posture.cost == pytest.approx(res.cost, rel=1e-15)
    doc = sol.to_dict()
    json.dumps(doc, allow_nan=False)
    assert doc["posture"]["cost"] == res.cost


@pytest.mark.slow
def test_wheel_carries_objects_and_robots(tmp_path):
    """A built wheel contains the shipped objects and robots and solves 'box' from them."""
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    wheel = next(tmp_path.glob("handpose-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "handpose/_data/objects/box.toml" in names and "handpose/_data/objects/box.stl" in names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = dict(os.environ, PYTHONPATH=str(site))
    code = (
        "import handpose, json; from handpose.cli import main; print(handpose.__file__);"
        "raise SystemExit(main(['solve', '--object', 'box', '--json', '-']))"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stderr
    first, rest = run.stdout.split("\n", 1)
    assert Path(first).is_relative_to(site)
    doc = json.loads(rest)
    assert Path(doc["object"]["source"]).is_relative_to(site)
