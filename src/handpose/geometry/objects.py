"""Rigid objects from meshes: the surface the fingers touch, mass properties, shipped objects.

The fingers touch the object's real surface (``surface="mesh"``, the default) or its convex
hull (``surface="hull"``, the paper's model: exact for its convex objects). For a closed
convex mesh the two are the same surface (to ``tol.convex_volume``), and the hull's clean
facets are used for both. The mass properties are the mesh's own when it is a closed volume (a watertight,
consistently wound mesh, convex or not) and its hull's otherwise, with a uniform density;
``mass_from`` says which. Both are decided on the mesh as given once coincident vertices
are merged: zero-area faces (a T-junction's filler, collinear corners) are part of a closed
surface and add nothing to its volume or inertia, so they stay; they are dropped only from
the hull the contacts lie on, where a facet needs a normal. Everything scale-dependent is
computed on coordinates normalized to the mesh's extent, so a millimetre file and a metre
file give the same object.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from handpose._io import read_toml
from handpose._resources import data_dir, shipped_names
from handpose._util import readonly, require_finite
from handpose.exceptions import HandposeWarning, InputError, MeshError, UnknownName
from handpose.inputs import (
    DEFAULT_SURFACE,
    MASS,
    SIZE,
    check_mass,
    check_scale,
    check_surface,
    mass_rule,
    parse_points,
)
from handpose.tolerances import tol

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio
    import trimesh

    from handpose.geometry.collision import MeshGeometry

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")
_FORMAT = {".stl": "STL", ".obj": "OBJ", ".ply": "PLY", ".off": "OFF", ".glb": "glTF binary", ".gltf": "glTF"}


@dataclass(frozen=True)
class RigidObject:
    """A rigid object: a mesh, the convex hull the fingers touch, and its mass properties.

    Attributes:
        name: short name (the shipped name or the file's stem).
        source: where the mesh came from (a path).
        scale: factor applied to the mesh's coordinates to get metres.
        mesh: the input mesh, scaled to metres, coincident vertices merged (zero-area faces
            kept), faces wound outward when it is closed.
        hull: its convex hull [m], without degenerate facets: the surface contacts lie on
            (the mass properties of a hull come from the closed hull, degenerate facets
            included).
        mass: [kg].
        density: [kg/m^3].
        mass_source: what decided the mass: ``"mass"``, ``"density"`` or ``"default density"``.
        mass_from: whose volume, COM and inertia these are: ``"mesh"`` (a closed volume) or
            ``"hull"`` (the mesh is open or inconsistently wound).
        volume: volume of that body [m^3].
        com: (3,) centre of mass in the mesh frame [m].
        inertia: (3, 3) inertia about the COM, mesh axes [kg m^2].
        convex: whether the input mesh is a closed convex volume.
        watertight: whether the input mesh is watertight.
        size: largest extent of the hull's bounding box [m]; length tolerances scale with it.
        description: free text from the object's TOML, if any.
        default_contacts: (n, 3) contacts from the object's TOML [m], or None.
        surface: the surface the fingers touch: ``"mesh"`` (the real one) or ``"hull"``.
    """

    name: str
    source: str
    scale: float
    mesh: trimesh.Trimesh = field(repr=False)
    hull: trimesh.Trimesh = field(repr=False)
    mass: float
    density: float
    mass_source: str
    mass_from: str
    volume: float
    com: np.ndarray
    inertia: np.ndarray
    convex: bool
    watertight: bool
    size: float
    description: str = ""
    default_contacts: np.ndarray | None = None
    surface: str = DEFAULT_SURFACE

    def __post_init__(self) -> None:
        require_finite("object", mass=self.mass, com=self.com, inertia=self.inertia, volume=self.volume)

    @property
    def spatial_inertia(self) -> pinocchio.Inertia:
        """The object's inertia as a ``pin.Inertia`` (mass, COM, inertia about the COM)."""
        import pinocchio as pin

        return pin.Inertia(self.mass, np.array(self.com), np.array(self.inertia))

    @functools.cached_property
    def hull_geometry(self) -> MeshGeometry:
        """The hull as collision geometry (built once, shared by every stage that needs it)."""
        from handpose.geometry.collision import MeshGeometry

        return MeshGeometry(self.hull.vertices, self.hull.faces)

    @functools.cached_property
    def mesh_geometry(self) -> MeshGeometry:
        """The input mesh's outer surface as collision geometry (the real surface fingers touch).

        Zero-area faces have no surface of their own; the faces of a closed piece that lie
        inside another closed piece (a mesh made of overlapping solids, as modelling tools
        and generated datasets write them) are inside the object: both are left out.
        """
        from handpose.geometry.collision import MeshGeometry

        keep = _facets_with_area(self.mesh) & ~_buried_faces(self.mesh)
        return MeshGeometry(self.mesh.vertices, np.asarray(self.mesh.faces)[keep])

    @property
    def on_hull(self) -> bool:
        """Whether the fingers touch the convex hull: ``surface="hull"``, or a closed convex mesh.

        A closed convex mesh is its own hull (to ``tol.convex_volume``): both surface models
        then use the hull's facets, so they give the same contacts bit for bit.
        """
        return self.surface == "hull" or self.convex

    @property
    def touched_geometry(self) -> MeshGeometry:
        """The surface the fingers touch as collision geometry (the hull's or the mesh's)."""
        return self.hull_geometry if self.on_hull else self.mesh_geometry

    @functools.cached_property
    def touched_normals(self) -> np.ndarray:
        """(f, 3) outward unit normals of the touched geometry's faces (read-only).

        The hull's facet normals; a closed mesh's face normals (it is wound outward); for an
        open or inconsistently wound mesh, the winding is made consistent per connected
        piece and each piece is turned so that its normals point away from the hull's
        centroid on average (area-weighted): an open surface has no inside, so this is a
        convention, right for open containers and shells.
        """
        if self.on_hull:
            return readonly(np.asarray(self.hull.face_normals, dtype=float))
        geometry = self.mesh_geometry
        tri = geometry.triangles
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals = cross / np.linalg.norm(cross, axis=1, keepdims=True)
        if self.mass_from == "hull":  # open or inconsistently wound
            centre = np.asarray(self.hull.centroid)
            normals = _oriented_normals(geometry.vertices, geometry.faces, normals, centre)
        return readonly(normals)

    def with_surface(self, surface: str) -> RigidObject:
        """The same object with the fingers on another surface model (``"mesh"`` or ``"hull"``)."""
        return dataclasses.replace(self, surface=check_surface(surface))


MAX_PIECES_BURIED = 64  # connected pieces beyond which buried faces are not looked for


def _buried_faces(mesh: trimesh.Trimesh) -> np.ndarray:
    """(f,) faces whose centre lies inside another closed connected piece of the mesh.

    Decided per face (a face half inside another piece is kept); meshes of one piece, or of
    more than ``MAX_PIECES_BURIED`` pieces, have none.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(mesh.faces)
    buried = np.zeros(n, dtype=bool)
    pairs = np.asarray(mesh.face_adjacency)
    ones = np.ones(len(pairs))
    graph = coo_matrix((ones, (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else None
    count, labels = connected_components(graph, directed=False) if graph is not None else (n, np.arange(n))
    if count < 2 or count > MAX_PIECES_BURIED:
        return buried
    centres = np.asarray(mesh.triangles_center)
    for k in range(count):
        # append=True gives one mesh, not a list
        piece = cast(
            "trimesh.Trimesh", mesh.submesh([np.flatnonzero(labels == k)], append=True, repair=False)
        )
        if not (piece.is_watertight and piece.is_winding_consistent):
            continue
        others = np.flatnonzero(labels != k)
        buried[others] |= piece.contains(centres[others])
    return buried


def _oriented_normals(
    vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, centre: np.ndarray
) -> np.ndarray:
    """Face normals made consistent per connected piece, each piece facing away from ``centre``.

    Two faces that share an edge are wound consistently when they run along it in opposite
    directions; a breadth-first walk over the face adjacency flips the faces that are not.
    """
    import scipy.sparse as sp
    import trimesh
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pairs = np.asarray(mesh.face_adjacency)
    edges = np.asarray(mesh.face_adjacency_edges)
    if len(pairs):  # across edges of exactly two faces only: a non-manifold edge joins pieces
        ring = np.sort(np.asarray(mesh.edges), axis=1)
        _, inverse, counts = np.unique(ring, axis=0, return_inverse=True, return_counts=True)
        lookup = {tuple(e): c for e, c in zip(np.unique(ring, axis=0), counts)}
        manifold = np.array([lookup[tuple(e)] == 2 for e in np.sort(edges, axis=1)], dtype=bool)
        pairs, edges = pairs[manifold], edges[manifold]
    out = normals.copy()
    n = len(faces)
    if len(pairs):

        def forward(f: np.ndarray, e: np.ndarray) -> np.ndarray:  # face f runs e[0] -> e[1]
            rows = faces[f]
            i = np.argmax(rows == e[:, :1], axis=1)
            return rows[np.arange(len(f)), (i + 1) % 3] == e[:, 1]

        same = forward(pairs[:, 0], edges) == forward(pairs[:, 1], edges)  # inconsistent pair
        graph = sp.coo_matrix((same.astype(float) + 1.0, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
        graph = graph + graph.T
        count, labels = connected_components(graph, directed=False)
        flip = np.zeros(n, dtype=bool)
        seen = np.zeros(n, dtype=bool)
        for root in range(n):
            if seen[root]:
                continue
            order, parent = breadth_first_order(graph, root, directed=False)
            seen[order] = True
            for f in order[1:]:
                flip[f] = flip[parent[f]] ^ (graph[f, parent[f]] > 1.5)
        out[flip] *= -1
    else:
        labels = np.arange(n)
    away = np.asarray(mesh.triangles_center) - centre
    score = np.asarray(mesh.area_faces) * np.einsum("ij,ij->i", out, away)
    for label in np.unique(labels):
        piece = labels == label
        if score[piece].sum() < 0:
            out[piece] *= -1
    return out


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
    kind = _FORMAT[suffix]
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except (ValueError, OSError) as err:  # a reader's own message about the file's content
        detail = " ".join(str(err).split())[:120]
        raise MeshError(f"cannot read mesh '{path}': not a valid {kind} file ({detail})", str(path)) from err
    except Exception as err:  # readers fail on corrupt files with internal errors: hide those
        raise MeshError(f"cannot read mesh '{path}': not a valid {kind} file", str(path)) from err
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        # a reader may decode garbage as an empty mesh instead of failing (trimesh parses a
        # corrupt binary STL as text when charset_normalizer is installed)
        message = f"cannot read mesh '{path}': not a valid {kind} file (it holds no triangles)"
        raise MeshError(message, str(path))
    return loaded


@dataclass(frozen=True)
class _Solid:
    mesh: Any  # scaled input mesh
    hull: Any  # its convex hull, degenerate facets removed
    closed_hull: Any  # the convex hull as computed, closed: its mass properties are the hull's
    watertight: bool
    closed: bool  # a closed, consistently wound volume
    convex: bool
    hull_ratio: float  # hull volume / mesh volume (closed meshes), else nan


def _normalized_mesh(raw: trimesh.Trimesh, path: str) -> tuple[Any, np.ndarray, float]:
    """The raw mesh's used vertices centred and divided by its extent, merged and cleaned.

    Cleaning drops what is not a triangle of the surface: faces that use one vertex twice
    once coincident vertices are merged, and repeated faces. Zero-area faces with three
    distinct corners stay (removing them would open a closed mesh).

    Returns (mesh in normalized coordinates, centre, extent) in the file's units.
    """
    import trimesh

    vertices = np.asarray(raw.vertices, dtype=float)
    faces = np.asarray(raw.faces)
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise MeshError(f"mesh '{path}' has {bad} vertices with non-finite coordinates", path)
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(f"mesh '{path}' has faces that index missing vertices", path)
    used = np.unique(faces)
    points = vertices[used]
    lo, hi = points.min(axis=0), points.max(axis=0)
    extent = float((hi - lo).max())
    if not extent > 0.0:
        raise MeshError(f"mesh '{path}' is a single point", path)
    centre = 0.5 * (lo + hi)
    mesh = trimesh.Trimesh((points - centre) / extent, np.searchsorted(used, faces), process=False)
    mesh.merge_vertices(digits_vertex=int(round(-np.log10(tol.merge))))
    f = np.asarray(mesh.faces)
    mesh.update_faces((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0]))
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    return mesh, centre, extent


def _solid(raw: trimesh.Trimesh, scale: float, path: str) -> _Solid:
    """Scale a raw mesh, orient it, and compute its convex hull (all in normalized units)."""
    import trimesh

    mesh, centre, extent = _normalized_mesh(raw, path)
    metres = extent * scale
    if not SIZE[0] <= metres <= SIZE[1]:
        raise InputError(
            f"mesh '{Path(path).name}' is {metres:.3g} m across after scale {scale:g}: handpose handles "
            f"objects from {SIZE[0] * 1000:g} mm to {SIZE[1]:g} m across; check the scale "
            "(contacts and sizes are in metres)"
        )
    if not _facets_with_area(mesh).any():
        raise MeshError(f"mesh '{path}' is flat: all its triangles are degenerate", path)
    watertight = bool(mesh.is_watertight)
    closed = watertight and bool(mesh.is_winding_consistent)
    if closed and mesh.volume < 0:
        mesh.invert()  # wound inward throughout: the same solid
    closed = closed and mesh.volume > tol.flat
    try:
        closed_hull = trimesh.convex.convex_hull(np.asarray(mesh.vertices))
    except Exception as err:  # scipy.spatial.QhullError for flat or degenerate input
        raise MeshError(
            f"mesh '{path}' is flat (all its points lie in a plane or on a line): it has no volume to hold",
            path,
        ) from err
    if not (closed_hull.volume > tol.flat):
        raise MeshError(f"mesh '{path}' is flat: its convex hull has no volume", path)
    hull = closed_hull.copy()
    keep = _facets_with_area(hull)
    if not keep.all():  # zero-area facets (coincident or collinear corners) have no normal
        hull.update_faces(keep)
        hull.remove_unreferenced_vertices()
    ratio = float(closed_hull.volume / mesh.volume) if closed else float("nan")
    convex = closed and ratio <= 1.0 + tol.convex_volume
    for m in (mesh, hull, closed_hull):
        m.apply_transform(_affine(metres, centre * scale))
    return _Solid(mesh, hull, closed_hull, watertight, closed, convex, ratio)


def _facets_with_area(mesh: trimesh.Trimesh) -> np.ndarray:
    """(f,) which faces have an area (above ``tol.degenerate_facet`` times the extent squared)."""
    extent = float(np.ptp(np.asarray(mesh.vertices), axis=0).max())
    return np.asarray(mesh.area_faces) > tol.degenerate_facet * extent**2


def _affine(factor: float, offset: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] *= factor
    T[:3, 3] = offset
    return T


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


def load_object(
    source: str | os.PathLike[str],
    *,
    scale: float | None = None,
    mass: float | None = None,
    density: float | None = None,
    surface: str = DEFAULT_SURFACE,
) -> RigidObject:
    """Load a rigid object from a shipped name, an object TOML or a mesh file.

    The mass is ``mass`` if given, else follows from ``density``, else from the
    description's mass or density, else from 1000 kg/m^3; the volume, COM and inertia are
    the mesh's when it is a closed volume, else its convex hull's.

    Args:
        source: a shipped object name (``"box"``), an object TOML, or a mesh file
            (STL, OBJ, PLY, OFF, GLB, glTF).
        scale: mesh units -> metres (e.g. 0.001 for a millimetre file); overrides the
            description's scale. Default 1.
        mass: object mass [kg]; overrides everything else.
        density: uniform density [kg/m^3], used when ``mass`` is not given.
        surface: what the fingers touch: ``"mesh"`` (the real surface) or ``"hull"`` (its
            convex hull, the paper's model).

    Returns:
        The object, with read-only arrays.

    Raises:
        MeshError: missing, unreadable, empty, non-finite or flat mesh.
        InputError: scale, mass, density or surface out of range (see :mod:`handpose.inputs`).
        UnknownName: no shipped object has that name.

    Warns:
        HandposeWarning: the input is not a closed volume, or not convex with
            ``surface="hull"``, or its size suggests a wrong scale.
    """
    check_surface(surface)
    name, mesh_path, desc = _resolve_source(source)
    rule = mass_rule(mass, density, desc)
    scale_v = check_scale(desc.get("scale", 1.0) if scale is None else scale)
    contacts = desc.get("contacts")
    default_contacts = None if contacts is None else parse_points(contacts, f"contacts of '{name}'")
    raw = _read_mesh(mesh_path)
    return _build(
        raw,
        name=name,
        source=str(mesh_path),
        scale=scale_v,
        rule_mass=rule.mass,
        rule_density=rule.density,
        mass_source=rule.source,
        description=str(desc.get("description", "")),
        default_contacts=default_contacts,
        surface=surface,
    )


def object_from_mesh(
    mesh: trimesh.Trimesh,
    *,
    name: str = "mesh",
    scale: float = 1.0,
    mass: float | None = None,
    density: float | None = None,
    surface: str = DEFAULT_SURFACE,
) -> RigidObject:
    """Make a rigid object from an in-memory trimesh mesh (same rules as load_object).

    Raises:
        MeshError: empty, non-finite or flat mesh.
        InputError: scale, mass or density out of range, or both mass and density given.
    """
    rule = mass_rule(mass, density)
    check_surface(surface)
    if len(getattr(mesh, "faces", ())) == 0:
        raise MeshError(f"mesh '{name}' holds no triangles")
    return _build(
        mesh,
        name=name,
        source=f"(in memory: {name})",
        scale=check_scale(scale),
        rule_mass=rule.mass,
        rule_density=rule.density,
        mass_source=rule.source,
        surface=surface,
    )


def _build(
    raw: trimesh.Trimesh,
    *,
    name: str,
    source: str,
    scale: float,
    rule_mass: float | None,
    rule_density: float | None,
    mass_source: str,
    description: str = "",
    default_contacts: np.ndarray | None = None,
    surface: str = DEFAULT_SURFACE,
) -> RigidObject:
    """Hull, checks, warnings and mass properties of a raw (unprocessed) mesh."""
    solid = _solid(raw, scale, source)
    label = Path(source).name
    if not solid.closed:
        why = "not watertight" if not solid.watertight else "inconsistently wound"
        warnings.warn(
            f"mesh '{label}' is not a closed volume ({why}): its convex hull's volume, COM and "
            "inertia are used" + (", the fingers touch the mesh's surface" if surface == "mesh" else ""),
            HandposeWarning,
            stacklevel=3,
        )
    elif not solid.convex and surface == "hull":  # on the real surface a concavity is no problem
        warnings.warn(
            f"mesh '{label}' is not convex (its convex hull's volume is {(solid.hull_ratio - 1) * 100:.3g} % "
            "larger than its own): "
            "the fingers touch the hull; the mass properties are the mesh's own",
            HandposeWarning,
            stacklevel=3,
        )
    size = float(np.ptp(np.asarray(solid.hull.vertices), axis=0).max())
    if size < tol.size_warn_small or size > tol.size_warn_large:
        warnings.warn(
            f"object '{name}' is {size:.4g} m across after scale {scale:g}: is the scale right? "
            "(contacts and sizes are in metres)",
            HandposeWarning,
            stacklevel=3,
        )
    body = solid.mesh if solid.closed else solid.closed_hull
    volume = float(body.volume)
    if rule_mass is None:
        if rule_density is None:
            raise InputError(f"object '{name}' needs a mass or a density")
        mass_v = check_mass_from_density(float(rule_density), volume, name)
    else:
        mass_v = float(rule_mass)
    density_v = mass_v / volume
    body.density = density_v  # trimesh's mass properties are exact for a closed mesh
    com = np.asarray(body.center_mass, dtype=float)
    inertia = np.asarray(body.moment_inertia, dtype=float)  # about the COM, mesh axes
    return RigidObject(
        name=name,
        source=source,
        scale=scale,
        mesh=solid.mesh,
        hull=solid.hull,
        mass=mass_v,
        density=density_v,
        mass_source=mass_source,
        mass_from="mesh" if solid.closed else "hull",
        volume=volume,
        com=readonly(com),
        inertia=readonly(0.5 * (inertia + inertia.T)),
        convex=solid.convex,
        watertight=solid.watertight,
        size=size,
        description=description,
        default_contacts=None if default_contacts is None else readonly(default_contacts),
        surface=surface,
    )


def check_mass_from_density(density: float, volume: float, name: str) -> float:
    """The mass a density gives, refused when outside the accepted mass range."""
    mass = density * volume
    if not MASS[0] <= mass <= MASS[1]:
        raise InputError(
            f"object '{name}': its volume {volume:.3g} m^3 at {density:g} kg/m^3 gives {mass:.3g} kg, "
            f"outside the accepted {MASS[0]:g} to {MASS[1]:g} kg: check the scale, or give its mass"
        )
    return check_mass(mass)


def shipped_objects() -> list[str]:
    """Return the names of the objects shipped with handpose."""
    return shipped_names("objects")
