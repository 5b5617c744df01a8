"""Queries on the surface the fingers touch: area-uniform samples, ray exits, batched projection, tip fits.

The planner's geometry (:mod:`handpose.planning.planner`): where a thumb can be put
(:meth:`Surface.sample`), where a ray from it leaves the object (:meth:`Surface.exit`),
the nearest surface points of many requested contacts at once (:meth:`Surface.project`,
the screen's cheap projection; :func:`handpose.core.contacts.project_contacts` is the exact
one), and whether a fingertip fits and rests at a contact on the real mesh (:class:`TipFit`).
"""

from __future__ import annotations

import math

import numpy as np

from handpose.geometry.objects import RigidObject
from handpose.tolerances import tol

__all__ = ["EXIT_BLOCK", "FIT_ROUNDS", "PATCH", "PATCH_ANGLE", "Projection", "Surface", "TipFit"]

EXIT_BLOCK = 1 << 21  # ray-facet pairs per block of the hull's ray casting (16 MB per array)
PATCH = 0.25  # [tip radii] on the real surface, a pad rests on the surface this far around its contact ...
PATCH_ANGLE = math.radians(35.0)  # ... whose normals are within this of the contact's (not a rim or an edge)
FIT_ROUNDS = 4  # rounds of rejection sampling where a fingertip must fit (see Surface.sample)


class Projection:
    """The nearest surface points of many requested points (one batched query).

    Attributes:
        positions: (m, 3) nearest points on the touched surface [m].
        normals: (m, 3) outward unit normals there: the facet's, or off the surface beyond
            an edge or a vertex the direction from the surface to the point.
        facets: (m,) facet of each nearest point.
        distances: (m,) distance of each requested point from the surface [m].
    """

    def __init__(self, positions: np.ndarray, normals: np.ndarray, facets: np.ndarray, distances: np.ndarray):
        self.positions = positions
        self.normals = normals
        self.facets = facets
        self.distances = distances


class Surface:
    """The touched surface (the hull, or the real mesh) of an object, for sampling and ray casting."""

    def __init__(self, obj: RigidObject, fits: TipFit | None = None):
        import trimesh

        self.fits = fits  # when given, sample() draws only from facets where a fingertip fits and rests
        self._fit_cache: np.ndarray | None = None  # per facet: -1 untested, 0 no, 1 fits (see facet_fits)
        self.on_hull = obj.on_hull
        self.size = obj.size
        geometry = obj.touched_geometry
        self.vertices = np.asarray(geometry.vertices)
        self.faces = np.asarray(geometry.faces)
        self.normals = np.asarray(obj.touched_normals)
        self.offsets = np.einsum("ij,ij->i", self.normals, self.vertices[self.faces[:, 0]])
        self.mesh = obj.hull if self.on_hull else trimesh.Trimesh(self.vertices, self.faces, process=False)
        hull = obj.hull
        self.hull_normals = np.asarray(hull.face_normals, dtype=float)
        self.hull_offsets = np.einsum(
            "ij,ij->i", self.hull_normals, np.asarray(hull.vertices)[np.asarray(hull.faces)[:, 0]]
        )

    def sample(self, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(points (k, 3), their facets' normals (k, 3)), uniform over the area.

        :func:`trimesh.sample.sample_surface`, drawing from ``rng``. With ``fits``, uniform
        over the facets where a fingertip fits and rests at the centroid (rejection, in at
        most ``FIT_ROUNDS`` rounds; each facet is tested once, when first drawn). A
        proposal: the planner still tests every contact it keeps. Should a mesh offer too
        few such facets, the rest are plain samples.
        """
        if self.fits is None or k <= 0:
            return self._uniform(rng, max(k, 0))
        kept_p, kept_n, found, rate = [], [], 0, 0.5
        for _ in range(FIT_ROUNDS):
            if found >= k:
                break
            draw = max(8, int(math.ceil(1.25 * (k - found) / max(rate, 0.05))))
            points, facets = self._draw(rng, draw)
            ok = self.facet_fits(facets)
            rate = max(float(ok.mean()), 1.0 / draw)
            kept_p.append(points[ok])
            kept_n.append(self.normals[facets[ok]])
            found += int(ok.sum())
        if found < k:
            p, n = self._uniform(rng, k - found)
            kept_p.append(p)
            kept_n.append(n)
        return np.concatenate(kept_p)[:k], np.concatenate(kept_n)[:k]

    def facet_fits(self, facets: np.ndarray) -> np.ndarray:
        """(m,) bool: whether a fingertip fits and rests at each facet's centroid (cached per facet).

        Without ``fits`` every facet counts as fitting (no fingertip restriction).
        """
        if self.fits is None:
            return np.ones(len(facets), dtype=bool)
        if self._fit_cache is None:
            self._fit_cache = np.full(len(self.faces), -1, dtype=np.int8)
        cache = self._fit_cache
        for f in np.unique(facets[cache[facets] < 0]):
            centroid = self.vertices[self.faces[f]].mean(axis=0)
            cache[f] = int(self.fits.at(centroid, self.normals[f]))
        return cache[facets] == 1

    def onto_fitting(self, points: np.ndarray) -> np.ndarray:
        """(m, 3) points projected onto the surface and, where their facet fits a tip, moved into it.

        A projected point often lies on an edge, where the pad does not rest; on a facet
        where a tip fits at the centroid (:meth:`facet_fits`) it moves towards the centroid
        by up to the tip radius (to the centroid on a facet smaller than the tip).
        """
        projection = self.project(points)
        moved = projection.positions.copy()
        if self.fits is None:  # no fingertip to fit: the projection
            return moved
        facets = projection.facets
        ok = self.facet_fits(facets)
        centroid = self.vertices[self.faces[facets[ok]]].mean(axis=1)
        step = centroid - moved[ok]
        length = np.linalg.norm(step, axis=1, keepdims=True)
        moved[ok] += step * np.minimum(1.0, self.fits.radius / np.maximum(length, 1e-12))
        return moved

    def _draw(self, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
        import trimesh

        points, facets = trimesh.sample.sample_surface(self.mesh, k, seed=rng)
        return np.asarray(points, dtype=float), np.asarray(facets, dtype=np.int64)

    def _uniform(self, rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
        points, facets = self._draw(rng, k)
        return points, self.normals[facets]

    def project(self, points: np.ndarray) -> Projection:
        """The nearest points of the touched surface to ``points`` (m, 3), in one query.

        :func:`trimesh.proximity.closest_point`. Inside a facet the normal is the facet's;
        off the surface beyond an edge or a vertex (more than ``tol.off_surface * size``
        away, on the outer side) it is the direction from the surface to the point. On an
        edge it is one of the facets' (the exact projection averages them): a screen's
        approximation, not the contact the pipeline solves.
        """
        import trimesh

        points = np.asarray(points, dtype=float).reshape(-1, 3)
        closest, distances, facets = trimesh.proximity.closest_point(self.mesh, points)
        closest, facets = np.asarray(closest, dtype=float), np.asarray(facets, dtype=np.int64)
        normals = self.normals[facets].copy()
        offset = points - closest
        outside = (np.asarray(distances) > tol.off_surface * self.size) & (
            np.einsum("ij,ij->i", offset, normals) > 0
        )
        normals[outside] = offset[outside] / np.asarray(distances)[outside, None]
        return Projection(closest, normals, facets, np.asarray(distances, dtype=float))

    def inward(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Surface points p (outward normals n) moved inside, where rays start (``tol.ray_start_*``)."""
        return p - (tol.ray_start_hull if self.on_hull else tol.ray_start_mesh) * self.size * n

    def exit(self, p: np.ndarray, d: np.ndarray, least: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(exit points, their facets' normals) of rays p + t d (d unit) leaving the surface.

        On the real mesh the ray leaves the object where it leaves the material it started
        in (not the hull); of the places it leaves the object (across a hole or a gap it
        enters and leaves again) the first at least ``least`` [m] away, else the farthest.
        A ray that never leaves (an open mesh) gives NaN. On the hull, rays go in blocks of
        at most ``EXIT_BLOCK`` ray-facet pairs: memory is bounded by it, not by the number
        of rays (each ray's answer does not depend on the block).
        """
        if not self.on_hull:
            return self._exit_mesh(p, d, least)
        rows = max(1, EXIT_BLOCK // len(self.normals))
        j = np.empty(len(p), dtype=np.int64)
        tj = np.empty(len(p))
        for start in range(0, len(p), rows):
            block = slice(start, start + rows)
            rate = d[block] @ self.normals.T  # (rows, F)
            room = self.offsets[None] - p[block] @ self.normals.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(rate > tol.ray_exit, room / rate, np.inf)
            j[block] = np.argmin(t, axis=1)
            tj[block] = t[np.arange(len(t)), j[block]]
        return p + tj[:, None] * d, self.normals[j]

    def enter(self, p: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(entry points, their facets' outward normals) of the lines p + t d (d unit) into the hull.

        Where a line meets the hull, the point at which it enters it moving along d (the
        least t inside); NaN where it misses. A finger pushing along d on the object touches
        there. In blocks of at most ``EXIT_BLOCK`` line-facet pairs, like :meth:`exit`.
        """
        points, normals = np.full_like(p, np.nan), np.full_like(p, np.nan)
        rows = max(1, EXIT_BLOCK // len(self.hull_normals))
        for start in range(0, len(p), rows):
            block = slice(start, start + rows)
            rate = d[block] @ self.hull_normals.T  # (rows, F)
            room = self.hull_offsets[None] - p[block] @ self.hull_normals.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = room / rate
            t_in = np.where(rate < -tol.ray_exit, t, -np.inf)  # facets the line crosses inwards ...
            t_out = np.where(rate > tol.ray_exit, t, np.inf)  # ... and outwards
            j = np.argmax(t_in, axis=1)
            first = t_in[np.arange(len(t)), j]
            parallel_outside = ((np.abs(rate) <= tol.ray_exit) & (room < 0)).any(axis=1)  # never inside
            hit = np.isfinite(first) & (first <= t_out.min(axis=1)) & ~parallel_outside
            rows_hit = np.arange(start, start + len(t))[hit]
            points[rows_hit] = p[rows_hit] + first[hit, None] * d[rows_hit]
            normals[rows_hit] = self.hull_normals[j[hit]]
        return points, normals

    def _exit_mesh(self, p: np.ndarray, d: np.ndarray, least: float) -> tuple[np.ndarray, np.ndarray]:
        """Ray exits through the real mesh, counting the closed pieces the ray is inside.

        The ray starts inside one piece (depth 1); each surface it crosses leaves a piece
        (its outward normal along the ray) or enters one; crossings within
        ``tol.exit_tie * size`` of each other count together (two pieces that touch), and the
        ray leaves the object where the depth reaches 0.
        """
        from trimesh.ray.ray_triangle import ray_triangle_id

        points, normals = np.full_like(p, np.nan), np.full_like(p, np.nan)
        tri, ray, where = ray_triangle_id(  # every hit (trimesh's intersectors merge coincident ones)
            self.mesh.triangles, p, d, triangles_normal=self.mesh.face_normals, tree=self.mesh.triangles_tree
        )
        if not len(ray):
            return points, normals
        step = np.where(np.einsum("ij,ij->i", self.normals[tri], d[ray]) > 0, -1, 1)
        # a ray through an edge or a vertex hits each face there: one crossing per direction
        key = np.column_stack([ray, step, np.round(where / (tol.exit_tie * self.size))])
        _, once = np.unique(key, axis=0, return_index=True)
        tri, ray, where, step = tri[once], ray[once], where[once], step[once]
        t = np.einsum("ij,ij->i", where - p[ray], d[ray])
        order = np.lexsort((t, ray))
        tie = tol.exit_tie * self.size
        for r in np.unique(ray):
            hits = order[ray[order] == r]
            hits = hits[t[hits] > 0]
            depth, k = 1, 0
            while k < len(hits):
                group = hits[(t[hits] >= t[hits[k]]) & (t[hits] <= t[hits[k]] + tie)]
                depth = depth + int(step[group].sum())
                if depth <= 0:  # out: an exit (the ray may enter again across a gap)
                    last = group[np.argmax(t[group])]
                    points[r], normals[r] = where[last], self.normals[tri[last]]
                    if t[last] >= least:
                        break
                    depth = 0
                k += len(group)
        return points, normals


class TipFit:
    """Whether a fingertip sphere touching the real surface at a contact fits and rests there.

    Fits: a sphere of radius r touching at p with outward normal n is centred at
    c = p + r n; it penetrates no other part of the surface (a concavity's walls, a
    neighbouring piece) when the distance from c to the mesh is at least r, within
    ``tol.tip_fit * r`` (scan noise, the facets of a curved surface).

    Rests: the surface around p is a patch the pad can press on, not a thin rim or a sharp
    edge that the pad slides off: the points ``PATCH * r`` away from p in four tangent
    directions project onto faces whose normals are within ``PATCH_ANGLE`` of n.
    """

    def __init__(self, obj: RigidObject, radius: float):
        self.radius = radius
        self.mesh = obj.mesh_geometry.placed()
        self.normals = np.asarray(obj.touched_normals)

    def __call__(self, positions: np.ndarray, normals: np.ndarray) -> bool:
        """Whether the tip fits and rests at every contact (positions, normals: (n, 3))."""
        return all(self.at(p, n) for p, n in zip(np.asarray(positions), np.asarray(normals)))

    def at(self, p: np.ndarray, n: np.ndarray) -> bool:
        """Whether the tip fits and rests at one contact (p, n: (3,))."""
        from handpose.geometry.collision import point_distance

        r = self.radius
        if point_distance(self.mesh, p + r * n)[0] < (1.0 - tol.tip_fit) * r:
            return False
        t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        cos_limit = math.cos(PATCH_ANGLE)
        for t in (t1, -t1, t2, -t2):
            _, face = point_distance(self.mesh, p + PATCH * r * t)
            if 0 <= face < len(self.normals) and self.normals[face] @ n < cos_limit:
                return False
        return True
