"""Numerical tolerances, kept in one place.

Lengths are fractions of the object's size (the largest extent of its bounding box), so the
same rules hold for a 2 cm die and a 30 cm bottle.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """Tolerances used across handpose.

    Attributes:
        contact_distance: largest allowed distance of a requested contact from the surface,
            as a fraction of the object size.
        contact_separation: smallest allowed distance between two contacts, as a fraction
            of the object size (closer ones count as coincident).
        collinear: smallest allowed distance of the contacts from their best-fit line, as a
            fraction of the object size.
        centroid_on_com: distance between the contact centroid and the COM, as a fraction
            of the object size, below which every posture is optimal (theorem's degenerate
            case).
        vertical: ``hypot(n_x, n_y)`` below which a normal counts as parallel to Z (the
            contact-frame azimuth is then undefined and set to 0).
        on_edge: barycentric weight below which a projected point counts as lying on a
            facet's edge or vertex.
        flat: hull volume over size**3 below which the mesh counts as flat.
        size_warn_small: object size [m] below which a scale mistake is suspected.
        size_warn_large: object size [m] above which a scale mistake is suspected.
    """

    contact_distance: float = 0.10
    contact_separation: float = 1e-3
    collinear: float = 1e-3
    centroid_on_com: float = 1e-9
    vertical: float = 1e-12
    on_edge: float = 1e-9
    flat: float = 1e-9
    size_warn_small: float = 0.005
    size_warn_large: float = 2.0


tol = Tolerances()
