"""Rigid objects from meshes: convex hull, mass properties, shipped objects.

The paper's objects are convex, so handpose works on the convex hull of whatever mesh it is
given (a non-convex or open mesh is accepted with a warning). Mass properties are those of
the hull, with a uniform density.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._io import read_toml
from ._resources import data_dir, shipped_names
from ._util import positive_number, readonly
from .exceptions import HandposeWarning, InputError, MeshError, UnknownName
from .tolerances import tol

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio
    import trimesh

DEFAULT_DENSITY = 1000.0  # [kg/m^3] water; used when neither mass nor density is given

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")


@dataclass(frozen=True)
class RigidObject:
    """A rigid convex object: the convex hull of a mesh with uniform density.

    Attributes:
        name: short name (the shipped name or the file's stem).
        source: where the mesh came from (a path).
        scale: factor applied to the mesh's coordinates to get metres.
        mesh: the input mesh, scaled to metres (what the user gave, for display).
        hull: its convex hull, the body handpose computes with [m].
        mass: [kg].
        density: [kg/m^3].
        mass_source: ``"mass"``, ``"density"`` or ``"default density"``.
        volume: hull volume [m^3].
        com: (3,) centre of mass in the mesh frame [m].
        inertia: (3, 3) inertia about the COM, mesh axes [kg m^2].
        convex: whether the input mesh was convex.
        watertight: whether the input mesh was watertight.
        size: largest extent of the hull's bounding box [m]; length tolerances scale with it.
        description: free text from the object's TOML, if any.
        default_contacts: (n, 3) contacts from the object's TOML [m], or None.
    """

    name: str
    source: str
    scale: float
    mesh: trimesh.Trimesh = field(repr=False)
    hull: trimesh.Trimesh = field(repr=False)
    mass: float
    density: float
    mass_source: str
    volume: float
    com: np.ndarray
    inertia: np.ndarray
    convex: bool
    watertight: bool
    size: float
    description: str = ""
    default_contacts: np.ndarray | None = None

    @property
    def spatial_inertia(self) -> pinocchio.Inertia:
        """The object's inertia as a ``pin.Inertia`` (mass, COM, inertia about the COM)."""
        import pinocchio as pin

        return pin.Inertia(self.mass, np.array(self.com), np.array(self.inertia))


def _read_mesh(path: Path) -> trimesh.Trimesh:
    """Read a mesh file without any repair (so non-finite values are seen, not dropped)."""
    import trimesh

    if not path.exists():
        raise MeshError(f"mesh file not found: '{path}'", str(path))
    if path.is_dir():
        raise MeshError(f"'{path}' is a directory, not a mesh file", str(path))
    if path.stat().st_size == 0:
        raise MeshError(f"mesh file '{path}' is empty", str(path))
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError(
            f"'{path}': unsupported mesh format '{suffix or '(none)'}'; "
            f"use one of {', '.join(MESH_SUFFIXES)}",
            str(path),
        )
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for broken files
        raise MeshError(f"cannot read mesh '{path}': {err or type(err).__name__}", str(path)) from err
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"mesh file '{path}' holds no triangles", str(path))
    return loaded


def _solid(raw: trimesh.Trimesh, scale: float, path: str) -> tuple[Any, Any, bool, bool]:
    """Scale a raw mesh and return (mesh, hull, convex, watertight)."""
    import trimesh

    vertices = np.asarray(raw.vertices, dtype=float)
    faces = np.asarray(raw.faces)
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise MeshError(f"mesh '{path}' has {bad} vertices with non-finite coordinates", path)
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(f"mesh '{path}' has faces that index missing vertices", path)
    used = np.unique(faces)
    mesh = trimesh.Trimesh(vertices[used], np.searchsorted(used, faces), process=True)
    mesh.apply_scale(scale)
    points = np.asarray(mesh.vertices)
    extent = np.ptp(points, axis=0).max() if len(points) else 0.0
    if extent <= 0.0:
        raise MeshError(f"mesh '{path}' is a single point", path)
    try:
        hull = trimesh.convex.convex_hull(points, qhull_options="QbB Pp Qt")
    except Exception as err:  # scipy.spatial.QhullError for flat or degenerate input
        raise MeshError(
            f"mesh '{path}' is flat (all its points lie in a plane or on a line): it has no volume to hold",
            path,
        ) from err
    if not (hull.volume > tol.flat * extent**3):
        raise MeshError(f"mesh '{path}' is flat: its convex hull has no volume", path)
    watertight = bool(mesh.is_watertight)
    convex = bool(watertight and mesh.is_convex)
    return mesh, hull, convex, watertight


def _resolve_source(source: str | os.PathLike[str]) -> tuple[str, Path, dict[str, Any]]:
    """Return (name, mesh path, object description) for a shipped name, a TOML or a mesh."""
    text = os.fspath(source)
    path = Path(text)
    if path.suffix.lower() == ".toml":
        desc = read_toml(path)
        return path.stem, _mesh_of(desc, path), desc
    if path.suffix == "" and os.sep not in text and "/" not in text and not path.exists():
        folder = data_dir("objects")
        toml_path = folder / f"{text}.toml"
        if not toml_path.is_file():
            raise UnknownName("object", text, shipped_names("objects"))
        desc = read_toml(toml_path)
        return text, _mesh_of(desc, toml_path), desc
    return path.stem, path, {}


def _mesh_of(desc: dict[str, Any], toml_path: Path) -> Path:
    mesh = desc.get("mesh")
    if not isinstance(mesh, str) or not mesh:
        raise InputError(f"object description '{toml_path}' needs a 'mesh' file name")
    return (toml_path.parent / mesh).resolve()


def parse_points(value: Any, what: str = "contacts") -> np.ndarray:
    """Parse contact points from a TOML list or a CLI string into an (n, 3) array.

    Args:
        value: a list of 3-lists, an (n, 3) array, or a string ``"x,y,z;x,y,z;..."``.
        what: the name used in error messages.

    Raises:
        InputError: malformed or non-finite values.
    """
    if isinstance(value, str):
        rows = [r for r in value.replace("\n", ";").split(";") if r.strip()]
        if not rows:
            raise InputError(f"{what}: no points given")
        parsed = []
        for k, row in enumerate(rows):
            parts = row.replace(" ", ",").split(",")
            parts = [p for p in parts if p]
            if len(parts) != 3:
                raise InputError(f"{what}: point {k + 1} '{row.strip()}' must have 3 coordinates x,y,z")
            try:
                parsed.append([float(p) for p in parts])
            except ValueError as err:
                raise InputError(f"{what}: point {k + 1} '{row.strip()}' is not numeric") from err
        arr = np.array(parsed, dtype=float)
    else:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise InputError(f"{what}: expected a list of [x, y, z] points, got {value!r}") from err
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise InputError(f"{what}: expected a list of [x, y, z] points, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{what}: coordinates must be finite")
    return arr


def load_object(
    source: str | os.PathLike[str],
    *,
    scale: float | None = None,
    mass: float | None = None,
    density: float | None = None,
) -> RigidObject:
    """Load a rigid object from a shipped name, an object TOML or a mesh file.

    The object is the convex hull of the mesh. Its mass properties are those of the hull
    with a uniform density: from ``mass`` if given, else from ``density``, else from the
    description's mass or density, else 1000 kg/m^3.

    Args:
        source: a shipped object name (``"box"``), an object TOML, or a mesh file
            (STL, OBJ, PLY, OFF, GLB, glTF).
        scale: mesh units -> metres (e.g. 0.001 for a millimetre file); overrides the
            description's scale. Default 1.
        mass: object mass [kg]; overrides everything else.
        density: uniform density [kg/m^3], used when ``mass`` is not given.

    Returns:
        The object, with read-only arrays.

    Raises:
        MeshError: missing, unreadable, empty, non-finite or flat mesh.
        InputError: scale, mass or density not positive and finite.
        UnknownName: no shipped object has that name.

    Warns:
        HandposeWarning: the input was not convex or not watertight (its hull is used), or
            its size suggests a wrong scale.
    """
    name, mesh_path, desc = _resolve_source(source)
    if mass is not None and density is not None:
        raise InputError("give either mass or density, not both")
    if scale is None:
        scale = desc.get("scale", 1.0)
    scale = positive_number("scale", scale)
    if mass is not None:
        mass_v, mass_source = positive_number("mass", mass), "mass"
    elif density is not None:
        mass_v, mass_source = None, "density"
        density = positive_number("density", density)
    elif "mass" in desc:
        mass_v, mass_source = positive_number("mass", desc["mass"]), "mass"
    elif "density" in desc:
        mass_v, mass_source = None, "density"
        density = positive_number("density", desc["density"])
    else:
        mass_v, mass_source, density = None, "default density", DEFAULT_DENSITY

    raw = _read_mesh(mesh_path)
    contacts = desc.get("contacts")
    return _build(
        raw,
        name=name,
        source=str(mesh_path),
        scale=scale,
        mass=mass_v,
        density=density,
        mass_source=mass_source,
        description=str(desc.get("description", "")),
        default_contacts=None if contacts is None else parse_points(contacts, f"contacts of '{name}'"),
    )


def object_from_mesh(
    mesh: trimesh.Trimesh,
    *,
    name: str = "mesh",
    scale: float = 1.0,
    mass: float | None = None,
    density: float | None = None,
) -> RigidObject:
    """Make a rigid object from an in-memory trimesh mesh (same rules as load_object).

    Raises:
        MeshError: empty, non-finite or flat mesh.
        InputError: scale, mass or density not positive and finite, or both given.
    """
    if mass is not None and density is not None:
        raise InputError("give either mass or density, not both")
    if mass is not None:
        mass_v, mass_source, dens = positive_number("mass", mass), "mass", None
    elif density is not None:
        mass_v, mass_source, dens = None, "density", positive_number("density", density)
    else:
        mass_v, mass_source, dens = None, "default density", DEFAULT_DENSITY
    if len(getattr(mesh, "faces", ())) == 0:
        raise MeshError(f"mesh '{name}' holds no triangles")
    return _build(
        mesh,
        name=name,
        source=f"(in memory: {name})",
        scale=positive_number("scale", scale),
        mass=mass_v,
        density=dens,
        mass_source=mass_source,
    )


def _build(
    raw: trimesh.Trimesh,
    *,
    name: str,
    source: str,
    scale: float,
    mass: float | None,
    density: float | None,
    mass_source: str,
    description: str = "",
    default_contacts: np.ndarray | None = None,
) -> RigidObject:
    """Hull, checks, warnings and mass properties of a raw (unprocessed) mesh."""
    mesh, hull, convex, watertight = _solid(raw, scale, source)
    problems = []
    if not watertight:
        problems.append("not watertight")
    elif not convex:
        problems.append("not convex")
    if problems:
        ratio = hull.volume / mesh.volume if watertight and mesh.volume > 0 else float("nan")
        extra = f" (hull volume {ratio:.3g} x the mesh's)" if math.isfinite(ratio) else ""
        warnings.warn(
            f"mesh '{Path(source).name}' is {' and '.join(problems)}: its convex hull is used{extra}",
            HandposeWarning,
            stacklevel=3,
        )
    size = float(np.ptp(np.asarray(hull.vertices), axis=0).max())
    if size < tol.size_warn_small or size > tol.size_warn_large:
        warnings.warn(
            f"object '{name}' is {size:.4g} m across after scale {scale:g}: is the scale right? "
            "(contacts and sizes are in metres)",
            HandposeWarning,
            stacklevel=3,
        )
    volume = float(hull.volume)
    mass_v = float(density) * volume if mass is None else float(mass)
    density_v = mass_v / volume
    # trimesh's mass properties are exact for a closed triangle mesh (divergence theorem)
    hull.density = density_v
    com = np.asarray(hull.center_mass, dtype=float)
    inertia = np.asarray(hull.moment_inertia, dtype=float)  # about the COM, mesh axes
    inertia = 0.5 * (inertia + inertia.T)
    return RigidObject(
        name=name,
        source=source,
        scale=scale,
        mesh=mesh,
        hull=hull,
        mass=mass_v,
        density=density_v,
        mass_source=mass_source,
        volume=volume,
        com=readonly(com),
        inertia=readonly(inertia),
        convex=convex,
        watertight=watertight,
        size=size,
        description=description,
        default_contacts=None if default_contacts is None else readonly(default_contacts),
    )


def shipped_objects() -> list[str]:
    """Return the names of the objects shipped with handpose."""
    return shipped_names("objects")
