"""The posture map: the cost V over every gravity direction, as PNG, PDF or SVG (matplotlib).

The map is drawn over the paper's angles of the push direction u = -gravity
(theta across, phi down from the mesh's +Z), so the paper's examples read directly: eq. (21)
is a set of horizontal bands with its minimum along phi = 0, eq. (26) has its minimum at
(theta, phi) = (90, 30) deg. With friction, directions that cannot hold are masked.
matplotlib is imported only here (the ``plot`` extra).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handpose._io import write_atomic
from handpose._util import mu_text
from handpose.exceptions import InputError
from handpose.io.types import SolutionLike


@dataclass(frozen=True)
class PostureMap:
    """V over a grid of push directions.

    Attributes:
        theta: (T,) azimuths of u [rad], -pi .. pi.
        phi: (P,) polar angles of u from the mesh's +Z [rad], 0 .. pi.
        cost: (P, T) V [N^2], a masked array: masked where no force distribution holds.
        model: ``frictionless`` or ``friction``.
        optimum: (phi, theta) of the solution's posture [rad], or None when none holds.
        paper: (phi, theta) of the paper's optimum [rad] (the one nearer the optimum).
        paper_opposite: (phi, theta) of the other, equally good centroid-aligned posture
            of the frictionless model (V(u) = V(-u)).
    """

    theta: np.ndarray
    phi: np.ndarray
    cost: np.ma.MaskedArray
    model: str
    optimum: tuple[float, float] | None
    paper: tuple[float, float]
    paper_opposite: tuple[float, float]

    def minimum(self) -> tuple[float, float, float] | None:
        """(V, phi, theta) of the grid's smallest cost, or None when nothing holds."""
        if self.cost.count() == 0:
            return None
        k = int(np.ma.argmin(self.cost))
        i, j = np.unravel_index(k, self.cost.shape)
        return float(self.cost[i, j]), float(self.phi[i]), float(self.theta[j])


def _directions(phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    P, T = np.meshgrid(phi, theta, indexing="ij")
    return np.stack([np.cos(T) * np.sin(P), np.sin(T) * np.sin(P), np.cos(P)], axis=-1).reshape(-1, 3)


def posture_map(sol: SolutionLike, n_theta: int | None = None, n_phi: int | None = None) -> PostureMap:
    """Evaluate V on a (phi, theta) grid for a solution's grasp and model."""
    from handpose.core.posture import angles_of, closed_form_direction

    grasp, post = sol.grasp, sol.posture
    fr = post.friction
    friction = fr is not None
    n_theta = n_theta or (121 if friction else 361)
    n_phi = n_phi or (61 if friction else 181)
    theta = np.linspace(-math.pi, math.pi, n_theta)
    phi = np.linspace(0.0, math.pi, n_phi)
    U = _directions(phi, theta)
    if fr is not None:
        from handpose.friction.model import FrictionModel

        model = FrictionModel(
            grasp, fr.mu, post.gravity, margin=fr.margin, min_normal=fr.min_normal, push=fr.push
        )
        cost = model.solve_many(U).cost
        paper_u = np.asarray(fr.frictionless_direction)
    else:
        Q = grasp.cost_matrix(post.gravity)
        cost = np.ma.masked_array(np.einsum("bi,ij,bj->b", U, Q, U))
        paper_u = closed_form_direction(grasp)[0]
    optimum = None if post.phi is None or post.theta is None else (float(post.phi), float(post.theta))
    return PostureMap(
        theta=theta,
        phi=phi,
        cost=cost.reshape(n_phi, n_theta),
        model="friction" if friction else "frictionless",
        optimum=optimum,
        paper=angles_of(paper_u),
        paper_opposite=angles_of(-paper_u),
    )


def plot_posture_map(sol: SolutionLike, path: str) -> PostureMap:
    """Draw the posture map of a solution into a PNG, PDF or SVG file (by its extension).

    The file is written atomically.

    Raises:
        InputError: matplotlib is not installed (``pip install 'handpose[plot]'``), or the
            extension is not .png, .pdf or .svg.
    """
    fmt = Path(path).suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise InputError(
            f"the posture map is written as {', '.join(FORMATS)} by the file's extension: '{path}'"
        )
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise InputError("--plot needs matplotlib: pip install 'handpose[plot]'") from err

    pm = posture_map(sol)
    deg = 180.0 / math.pi
    fig, ax = plt.subplots(figsize=(9.0, 5.4), dpi=110)
    cmap = plt.get_cmap("viridis").with_extremes(bad="#b0b0b0")
    values = pm.cost
    norm = None
    if values.count() and values.max() > 20 * values.min() > 0:  # near the cones' edges V soars
        from matplotlib.colors import LogNorm

        norm = LogNorm(vmin=values.min(), vmax=values.max())
    mesh = ax.pcolormesh(pm.theta * deg, pm.phi * deg, values, cmap=cmap, norm=norm, shading="auto")
    fig.colorbar(mesh, ax=ax, label="V = sum |f_i|^2  [N$^2$]")
    ax.set_xlabel("theta: azimuth of the push direction u = -gravity [deg]")
    ax.set_ylabel("phi: angle of u from the mesh's +Z [deg]")
    ax.set_xlim(-180, 180)
    ax.set_ylim(180, 0)
    ax.set_xticks(range(-180, 181, 45))
    ax.set_yticks(range(0, 181, 30))
    marks = []  # (phi, theta) [rad], marker, size, face colour, label
    if pm.optimum is not None:
        marks.append((pm.optimum, "*", 16, "w", "optimum"))
    marks.append(((0.0, 0.0), "s", 9, "#e4572e", "as loaded (u = +Z)"))
    if pm.model == "friction":
        marks.append((pm.paper, "o", 9, "#2e86ab", "paper's optimum (frictionless)"))
    else:
        marks.append((pm.paper_opposite, "*", 14, "none", "equally good (u and -u)"))
    for (phi, theta), marker, size, face, label in marks:
        # clip_on=False: markers on the map's edges (theta = 180 deg, phi = 0) stay whole
        ax.plot(
            theta * deg,
            phi * deg,
            marker=marker,
            ms=size,
            mec="k",
            mfc=face,
            ls="",
            clip_on=False,
            zorder=5,
            label=label,
        )
    if pm.model == "friction" and np.ma.getmaskarray(pm.cost).any():
        ax.plot([], [], marker="s", ms=9, mfc="#b0b0b0", mec="none", ls="", label="cannot hold")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4, fontsize=8, frameon=False)
    post = sol.posture
    model = (
        f"Coulomb friction mu = {mu_text(post.friction.mu)}, S = {post.friction.margin:g}, "
        f"FN = {post.friction.min_normal:.3g} N"
        if post.friction is not None
        else "push or pull (Ito et al. 2009)"
    )
    result = (
        f"optimum V = {post.cost:.4g} N$^2$"
        if post.feasible and post.cost is not None
        else "no posture can hold"
    )
    ax.set_title(
        f"{sol.scene.title or sol.object.name}: {len(sol.contacts)} contacts, {model}; {result}", fontsize=10
    )
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return pm


FORMATS = ("png", "pdf", "svg")
