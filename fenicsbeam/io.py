"""Outputs people look at: deformed centrelines and pictures of them."""

from __future__ import annotations

from pathlib import Path

import dolfinx.fem
import numpy as np
import numpy.typing as npt

from fenicsbeam.problem import BeamProblem

__all__ = ["centrelines", "plot_chain"]


def centrelines(
    problem: BeamProblem,
) -> dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    """Reference and current nodal positions of every beam, ordered by arc length.

    Collective; the arrays, shape (num_nodes, 3) each, are complete on rank 0 (empty on the
    other ranks).
    """
    local = []
    for g in problem.groups:
        ref = g.reference
        V = ref.r0.function_space
        u = dolfinx.fem.Function(V)
        points = V.element.interpolation_points
        u.interpolate(dolfinx.fem.Expression(g.u, points))
        owned = V.dofmap.index_map.size_local
        r0 = ref.r0.x.array.reshape(-1, 3)[:owned]
        r = r0 + u.x.array.reshape(-1, 3)[:owned]
        local.append((ref.node_beam[:owned], ref.s[:owned], r0, r))
    local_all = tuple(np.concatenate([item[i] for item in local]) for i in range(4))
    gathered = problem.beam_mesh.comm.gather(local_all, root=0)
    out: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}
    if gathered is None:
        return out
    beam, s, x0, x = (np.concatenate([g[i] for g in gathered]) for i in range(4))
    for b, spec in enumerate(problem.scene.beams):
        mine = np.flatnonzero(beam == b)
        mine = mine[np.argsort(s[mine])]
        out[spec.name] = (x0[mine], x[mine])
    return out


def plot_chain(problem: BeamProblem, path: str | Path, *, title: str = "") -> None:
    """PNG of the deformed beams in 3D, the reference in grey (collective; rank 0 writes)."""
    lines = centrelines(problem)
    if problem.beam_mesh.comm.rank != 0:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    plan = fig.add_subplot(1, 2, 2)
    points = np.vstack([np.vstack(v) for v in lines.values()])
    # the second view looks along the global axis in which the chain is thinnest
    thin = int(np.argmin(np.ptp(points, axis=0)))
    i1, i2 = [i for i in range(3) if i != thin]
    for name, (x0, x) in lines.items():
        ax.plot(*x0.T, color="0.7", lw=1.5)
        (line,) = ax.plot(*x.T, lw=2.5, label=name)
        ax.scatter(*x[-1], s=12, color=line.get_color())
        plan.plot(x0[:, i1], x0[:, i2], color="0.7", lw=1.5)
        plan.plot(x[:, i1], x[:, i2], lw=2.5, color=line.get_color())
        plan.plot(x[[0, -1], i1], x[[0, -1], i2], "o", ms=4, color=line.get_color())
    centre = 0.5 * (points.max(axis=0) + points.min(axis=0))
    half = 0.5 * max(float(np.ptp(points, axis=0).max()), 1e-12)
    ax.set(
        xlim=(centre[0] - half, centre[0] + half),
        ylim=(centre[1] - half, centre[1] + half),
        zlim=(centre[2] - half, centre[2] + half),
        xlabel="x",
        ylabel="y",
        zlabel="z",
    )
    ax.set_box_aspect((1, 1, 1))
    if len(lines) <= 10:
        ax.legend(loc="upper left")
    plan.set_aspect("equal")
    plan.set_xlabel("xyz"[i1])
    plan.set_ylabel("xyz"[i2])
    plan.set_title(f"view along {'xyz'[thin]} (reference in grey)", fontsize=9)
    plan.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
