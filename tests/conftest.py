"""Shared factories for the tests: objects, contact sets and messy meshes."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import settings

from handpose.core.contacts import ContactSet, contact_frame
from handpose.geometry.decomposition import DecompositionSettings
from handpose.geometry.objects import RigidObject

# CI and `make test` run a fixed hypothesis profile (the same examples every run); the
# suite also passes with random ones: pytest --hypothesis-profile=dev --hypothesis-seed=N
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HANDPOSE_HYPOTHESIS_PROFILE", "ci"))

ROOT = Path(__file__).resolve().parent.parent
VERSIONED = ("numpy", "scipy", "clarabel", "pin", "trimesh", "mujoco")  # numerical results depend on these


def pytest_report_header(config) -> list[str]:
    """The versions of the numerical dependencies and the BLAS this run used (first lines of the report)."""
    from importlib.metadata import PackageNotFoundError, version

    found = []
    for name in VERSIONED:
        try:
            found.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            found.append(f"{name} (not installed)")
    return [f"handpose dependencies: {', '.join(found)}; python {sys.version.split()[0]}; {_blas_core()}"]


def _blas_core() -> str:
    """The kernel numpy's OpenBLAS picked for this CPU (results differ in the last bits between kernels)."""
    import ctypes
    import re

    import numpy  # noqa: F401  (loads its OpenBLAS)

    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:  # not Linux
        return "blas core: unknown"
    for lib in sorted(set(re.findall(r"(/\S*openblas\S*\.so\S*)", maps))):
        for symbol in ("scipy_openblas_get_config64_", "openblas_get_config64_", "openblas_get_config"):
            get = getattr(ctypes.CDLL(lib), symbol, None)
            if get is not None:
                get.restype = ctypes.c_char_p
                core = os.environ.get("OPENBLAS_CORETYPE") or "auto"
                return f"blas: {get().decode()} (OPENBLAS_CORETYPE={core})"
    return "blas core: unknown"


SHIPPED = ["bottle", "box", "cylinder", "egg", "sphere"]
CHEAP_DECOMPOSITION = DecompositionSettings(
    threshold=0.1, resolution=500, mcts_iterations=30, mcts_nodes=8, preprocess_resolution=20
)


def point_object(mass: float = 1.0, com=(0.0, 0.0, 0.0), inertia=None) -> RigidObject:
    """A RigidObject with given mass properties (its mesh is a unit-size box placeholder).

    The grasp model uses only mass, COM and inertia, so the paper's point examples need no
    mesh of their own.
    """
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    com = np.array(com, dtype=float)
    inertia = np.eye(3) * 0.01 if inertia is None else np.array(inertia, dtype=float)
    return RigidObject(
        name="points",
        source="(test)",
        scale=1.0,
        mesh=box,
        hull=box,
        mass=mass,
        density=mass,
        mass_source="mass",
        mass_from="mesh",
        volume=1.0,
        com=com,
        inertia=inertia,
        convex=True,
        watertight=True,
        size=1.0,
    )


def contact_set(points, normals=None, seed: int = 0) -> ContactSet:
    """A ContactSet at given points (random unit normals unless given)."""
    points = np.asarray(points, dtype=float)
    if normals is None:
        rng = np.random.default_rng(seed)
        normals = rng.normal(size=points.shape)
    normals = np.asarray(normals, dtype=float)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    return ContactSet(
        requested=points,
        positions=points,
        normals=normals,
        distances=np.zeros(len(points)),
        frames=np.array([contact_frame(n) for n in normals]),
        facets=-np.ones(len(points), dtype=np.int64),
    )


# ---- the paper's worked examples (units as in the paper) ----
S3 = math.sqrt(3.0)
EQUILATERAL = np.array([[6.0, -2 * S3, 4.0], [-6.0, -2 * S3, 4.0], [0.0, 4 * S3, 4.0]])  # (18-20)
ISOSCELES = np.array([[4 * S3, 0.0, 4.0], [-4 * S3, 0.0, 4.0], [0.0, 4 * S3, 4.0]])  # (23-25)


# ---- messy meshes, as users have them ----
def noisy_sphere(path: Path, radius: float = 0.04, noise: float = 0.0008, seed: int = 1) -> Path:
    """A 'scanned' sphere: 10k-ish faces with radial noise (non-convex), written as PLY."""
    rng = np.random.default_rng(seed)
    m = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    m.vertices *= (1.0 + noise / radius * rng.standard_normal(len(m.vertices)))[:, None]
    m.export(path)
    return path


def open_box(path: Path) -> Path:
    """A box with its top face removed (not watertight), written as STL."""
    m = trimesh.creation.box(extents=(0.06, 0.08, 0.10))
    keep = m.face_normals[:, 2] < 0.5
    m.update_faces(keep)
    m.export(path)
    return path


def ring(path: Path) -> Path:
    """A non-convex thick ring (annulus, watertight), written as OBJ."""
    m = trimesh.creation.annulus(r_min=0.02, r_max=0.035, height=0.05)
    m.export(path)
    return path


def mm_box(path: Path) -> Path:
    """A 60 x 80 x 100 mm box in millimetre units, written as OFF."""
    m = trimesh.creation.box(extents=(60.0, 80.0, 100.0))
    m.export(path)
    return path


@pytest.fixture
def tmp_meshes(tmp_path: Path) -> dict[str, Path]:
    """The messy meshes, written into a temporary folder."""
    return {
        "noisy": noisy_sphere(tmp_path / "scan.ply"),
        "open": open_box(tmp_path / "open_box.stl"),
        "ring": ring(tmp_path / "ring.obj"),
        "mm": mm_box(tmp_path / "box_mm.off"),
    }


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``handpose`` in a subprocess with this interpreter."""
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    script = Path(sys.executable).parent / "handpose"
    command = [str(script)] if script.exists() else [sys.executable, "-m", "handpose.cli"]
    return subprocess.run(
        [*command, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        env=env,
    )


@pytest.fixture(autouse=True, scope="session")
def _decomposition_cache(tmp_path_factory):
    """Decompositions go to a session folder (never the user's cache), with cheap CoACD settings."""
    from handpose.geometry import decomposition

    folder = tmp_path_factory.mktemp("cache")
    old_env, old_settings = os.environ.get(decomposition.CACHE_ENV), decomposition.DEFAULT_SETTINGS
    os.environ[decomposition.CACHE_ENV] = str(folder)
    decomposition.DEFAULT_SETTINGS = CHEAP_DECOMPOSITION
    yield folder
    decomposition.DEFAULT_SETTINGS = old_settings
    if old_env is None:
        os.environ.pop(decomposition.CACHE_ENV, None)
    else:
        os.environ[decomposition.CACHE_ENV] = old_env
