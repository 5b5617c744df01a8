"""The posture map: the cost V over every gravity direction, as a PNG (matplotlib).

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
from typing import TYPE_CHECKING

import numpy as np

from ._io import write_atomic
from ._util import mu_text
from .exceptions import InputError

if TYPE_CHECKING:  # pragma: no cover
    from .pipeline import Solution


@dataclass(frozen=True)
class PostureMap:
    """V over a grid of push directions.

    Attributes:
        theta: (T,) azimuths of u [rad], -pi .. pi.
        phi: (P,) polar angles of u from the mesh's +Z [rad], 0 .. pi.
        cost: (P, T) V [N^2]; NaN where no force distribution holds the object.
        model: ``frictionless`` or ``friction``.
        optimum: (phi, theta) of the solution's posture [rad].
        paper: (phi, theta) of the paper's optimum [rad] (for the friction model; else the
            same as ``optimum`` when it is the optimal frictionless posture).
    """

    theta: np.ndarray
    phi: np.ndarray
    cost: np.ndarray
    model: str
    optimum: tuple[float, float]
    paper: tuple[float, float]

    def minimum(self) -> tuple[float, float, float]:
        """(V, phi, theta) of the grid's smallest cost."""
        k = int(np.nanargmin(self.cost))
        i, j = np.unravel_index(k, self.cost.shape)
        return float(self.cost[i, j]), float(self.phi[i]), float(self.theta[j])


def _directions(phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    P, T = np.meshgrid(phi, theta, indexing="ij")
    return np.stack([np.cos(T) * np.sin(P), np.sin(T) * np.sin(P), np.cos(P)], axis=-1).reshape(-1, 3)


def posture_map(sol: Solution, n_theta: int | None = None, n_phi: int | None = None) -> PostureMap:
    """Evaluate V on a (phi, theta) grid for a solution's grasp and model."""
    from .posture import angles_of, closed_form_direction

    grasp, post = sol.grasp, sol.posture
    friction = post.friction is not None
    n_theta = n_theta or (121 if friction else 361)
    n_phi = n_phi or (61 if friction else 181)
    theta = np.linspace(-math.pi, math.pi, n_theta)
    phi = np.linspace(0.0, math.pi, n_phi)
    U = _directions(phi, theta)
    if friction:
        from .friction import SWEEP_TOL, FrictionModel

        model = FrictionModel(grasp, post.friction.mu, post.gravity)
        feasible, cost, _ = model.solve_many(U, SWEEP_TOL)
        cost = np.where(feasible, cost, np.nan)
        paper = angles_of(post.friction.frictionless_direction)
    else:
        Q = grasp.cost_matrix(post.gravity)
        cost = np.einsum("bi,ij,bj->b", U, Q, U)
        paper = angles_of(closed_form_direction(grasp)[0])
    return PostureMap(
        theta=theta,
        phi=phi,
        cost=cost.reshape(n_phi, n_theta),
        model="friction" if friction else "frictionless",
        optimum=(float(post.phi), float(post.theta)),
        paper=paper,
    )


def plot_posture_map(sol: Solution, path: str) -> PostureMap:
    """Draw the posture map of a solution into a PNG file (written atomically).

    Raises:
        InputError: matplotlib is not installed (``pip install handpose[plot]``).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise InputError("--plot needs matplotlib: pip install 'handpose[plot]'") from err

    pm = posture_map(sol)
    deg = 180.0 / math.pi
    fig, ax = plt.subplots(figsize=(9.0, 5.0), dpi=110)
    cmap = plt.get_cmap("viridis").with_extremes(bad="#b0b0b0")
    values = np.ma.masked_invalid(pm.cost)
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
    opt_phi, opt_theta = pm.optimum
    ax.plot(opt_theta * deg, opt_phi * deg, marker="*", ms=16, mec="k", mfc="w", ls="", label="optimum")
    ax.plot(
        0.0, 0.0, marker="s", ms=9, mec="k", mfc="#e4572e", ls="", clip_on=False, label="as loaded (u = +Z)"
    )
    if pm.model == "friction":
        ax.plot(
            pm.paper[1] * deg,
            pm.paper[0] * deg,
            marker="o",
            ms=9,
            mec="k",
            mfc="#2e86ab",
            ls="",
            label="paper's optimum (frictionless)",
        )
        masked = np.isnan(pm.cost).any()
        if masked:
            ax.plot([], [], marker="s", ms=9, mfc="#b0b0b0", mec="none", ls="", label="cannot hold")
    ax.legend(loc="lower right", fontsize=8, framealpha=0.85)
    post = sol.posture
    model = (
        f"Coulomb friction mu = {mu_text(post.friction.mu)}"
        if post.friction is not None
        else "push or pull (Ito et al. 2009)"
    )
    result = f"optimum V = {post.cost:.4g} N$^2$" if post.feasible else "no posture can hold"
    head = f"{sol.scene.title or sol.object.name}: {len(sol.contacts)} contacts, {model}"
    ax.set_title(f"{head}\nV over gravity directions; {result}", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return pm
