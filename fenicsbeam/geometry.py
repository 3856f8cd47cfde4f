"""The parent mesh of all beams and the reference fields that describe their geometry.

Every beam is a chain of straight interval cells (gdim 3) whose vertices lie on its reference
centreline at equal arc-length spacing. The exact geometry is carried by data, not by the
mesh: the arc-length parameter ``s`` is linear on each chord, so on a cell

    d/ds = (1 / jac) tau . grad,      ds = jac dx,      jac = (s_b - s_a) / |x_b - x_a|,

with ``tau`` the unit chord from its ``s_a`` end to its ``s_b`` end; the reference position
``r0`` and frame quaternion ``q0`` are interpolated from the exact curve at the Lagrange nodes.
All of these are :class:`dolfinx.fem.Function` data, so new numbers never recompile a form.
"""

from __future__ import annotations

from dataclasses import dataclass

from mpi4py import MPI

import basix.ufl
import dolfinx
import numpy as np
import numpy.typing as npt
import ufl

from fenicsbeam.centreline import Centreline, centreline, frame_to_quaternion
from fenicsbeam.scene import Scene

__all__ = ["BeamMesh", "ReferenceFields", "create_beam_mesh", "lagrange_element"]


def lagrange_element(degree: int, shape: tuple[int, ...] = ()) -> basix.ufl._ElementBase:
    """Lagrange element on an interval with its nodes at the Gauss-Lobatto points.

    The nodal quadrature of the rotation gauge (see :mod:`fenicsbeam.problem`) needs the
    nodes to coincide with the Gauss-Lobatto-Legendre points (so for degree 3, the
    ``gll_warped`` variant).
    """
    return basix.ufl.element(
        "Lagrange",
        "interval",
        degree,
        lagrange_variant=basix.LagrangeVariant.gll_warped,
        shape=shape,
    )


@dataclass
class BeamMesh:
    """The parent mesh and its bookkeeping.

    Attributes:
        mesh: interval mesh in 3D holding every beam.
        curves: reference centreline of each beam (scene order).
        cell_beam: beam index of each local cell (owned and ghost), shape (num_cells,).
        cell_s: arc length of the two ends of each local cell, shape (num_cells, 2).
        cell_x: reference position of those ends, shape (num_cells, 2, 3).
        end_vertices: local vertex of ``(beam index, "start" | "end")``, for the vertices
            present on this rank (owned or ghost).
        vertex_s: arc length of the vertices of each beam (the same on every rank).
    """

    mesh: dolfinx.mesh.Mesh
    curves: tuple[Centreline, ...]
    cell_beam: npt.NDArray[np.int32]
    cell_s: npt.NDArray[np.float64]
    cell_x: npt.NDArray[np.float64]
    end_vertices: dict[tuple[int, str], int]
    vertex_s: tuple[npt.NDArray[np.float64], ...]

    @property
    def comm(self) -> MPI.Comm:
        """The mesh communicator."""
        return self.mesh.comm

    def owned_vertex(self, beam: int, at: str) -> int | None:
        """Local index of an end vertex if this rank owns it, else ``None``."""
        v = self.end_vertices.get((beam, at))
        if v is None or v >= self.mesh.topology.index_map(0).size_local:
            return None
        return v


def create_beam_mesh(scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> BeamMesh:
    """Mesh every beam of ``scene`` as one parent mesh (cells distributed over ``comm``).

    The input is built identically on every rank (it is small: two numbers per vertex), and
    rank 0 alone hands it to :func:`dolfinx.mesh.create_mesh`.
    """
    curves = tuple(centreline(b) for b in scene.beams)
    counts = np.array([b.elements for b in scene.beams], dtype=np.int64)
    cell_offsets = np.concatenate([[0], np.cumsum(counts)])
    vertex_offsets = cell_offsets + np.arange(len(counts) + 1)

    s_nodes = [np.linspace(0.0, c.length, n + 1) for c, n in zip(curves, counts, strict=True)]
    x_nodes = np.vstack([c.position(s) for c, s in zip(curves, s_nodes, strict=True)])
    cells = np.vstack(
        [
            np.column_stack([np.arange(n), np.arange(1, n + 1)]) + vo
            for n, vo in zip(counts, vertex_offsets, strict=False)
        ]
    )

    element = ufl.Mesh(basix.ufl.element("Lagrange", "interval", 1, shape=(3,)))
    partitioner = dolfinx.mesh.create_cell_partitioner(  # type: ignore[call-arg]
        dolfinx.mesh.GhostMode.shared_facet, 2
    )
    if comm.rank == 0:
        msh = dolfinx.mesh.create_mesh(comm, cells, element, x_nodes, partitioner)
    else:
        msh = dolfinx.mesh.create_mesh(
            comm, np.empty((0, 2), dtype=np.int64), element, np.empty((0, 3)), partitioner
        )
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim, 0)
    msh.topology.create_connectivity(0, tdim)
    msh.topology.create_connectivity(tdim - 1, tdim)

    original = np.asarray(msh.topology.original_cell_index, dtype=np.int64)
    cell_beam = (np.searchsorted(cell_offsets, original, side="right") - 1).astype(np.int32)
    element_index = original - cell_offsets[cell_beam]
    spacing = np.array([c.length for c in curves])[cell_beam] / counts[cell_beam]
    cell_s = np.column_stack([element_index * spacing, (element_index + 1) * spacing])
    first = vertex_offsets[cell_beam] + element_index
    cell_x = np.stack([x_nodes[first], x_nodes[first + 1]], axis=1)

    # Input vertex index of each local vertex, through the P1 geometry dofmap.
    c2v = msh.topology.connectivity(tdim, 0).array.reshape(-1, 2)
    geometry_dofs = msh.geometry.dofmaps[0].reshape(-1, 2)
    num_vertices = msh.topology.index_map(0).size_local + msh.topology.index_map(0).num_ghosts
    input_vertex = np.empty(num_vertices, dtype=np.int64)
    input_vertex[c2v.ravel()] = msh.geometry.input_global_indices[geometry_dofs.ravel()]
    lookup = {int(iv): v for v, iv in enumerate(input_vertex)}
    end_vertices: dict[tuple[int, str], int] = {}
    for b, (vo, n) in enumerate(zip(vertex_offsets, counts, strict=False)):
        for at, iv in (("start", vo), ("end", vo + n)):
            if int(iv) in lookup:
                end_vertices[(b, at)] = lookup[int(iv)]

    return BeamMesh(msh, curves, cell_beam, cell_s, cell_x, end_vertices, tuple(s_nodes))


@dataclass
class ReferenceFields:
    """Data fields describing the reference configuration (no unknowns).

    Attributes:
        tau: unit chord direction of increasing s, DG0, shape (3,).
        jac: ds/dx on each chord, DG0 scalar.
        r0: reference centreline position, Lagrange of the solution degree, shape (3,).
        q0: reference frame quaternion, R(q0) = [D1, D2, D3], same space, shape (4,).
        s: arc length of each node of the space of ``r0`` (local, owned then ghost).
        node_beam: beam index of each of those nodes.
    """

    tau: dolfinx.fem.Function
    jac: dolfinx.fem.Function
    r0: dolfinx.fem.Function
    q0: dolfinx.fem.Function
    s: npt.NDArray[np.float64]
    node_beam: npt.NDArray[np.int32]

    @classmethod
    def create(cls, beam_mesh: BeamMesh, degree: int) -> ReferenceFields:
        """Interpolate the exact reference geometry of every beam."""
        msh = beam_mesh.mesh
        chord = beam_mesh.cell_x[:, 1] - beam_mesh.cell_x[:, 0]
        h = np.linalg.norm(chord, axis=1)

        tau = dolfinx.fem.Function(dolfinx.fem.functionspace(msh, ("DG", 0, (3,))), name="tau")
        jac = dolfinx.fem.Function(dolfinx.fem.functionspace(msh, ("DG", 0)), name="jac")
        cellwise(tau, chord / h[:, None])
        cellwise(jac, (beam_mesh.cell_s[:, 1] - beam_mesh.cell_s[:, 0]) / h)

        V = dolfinx.fem.functionspace(msh, lagrange_element(degree))
        dofs = V.dofmap.list
        x = V.tabulate_dof_coordinates()
        # Arc length at each node: linear along the chord of (any) cell holding it.
        t = np.linalg.norm(x[dofs] - beam_mesh.cell_x[:, :1], axis=2) / h[:, None]
        s_cell = beam_mesh.cell_s[:, :1] + t * (beam_mesh.cell_s[:, 1:] - beam_mesh.cell_s[:, :1])
        s = np.empty(x.shape[0])
        beam = np.empty(x.shape[0], dtype=np.int32)
        s[dofs.ravel()] = s_cell.ravel()
        beam[dofs.ravel()] = np.repeat(beam_mesh.cell_beam, dofs.shape[1])

        r0 = dolfinx.fem.Function(dolfinx.fem.functionspace(msh, lagrange_element(degree, (3,))))
        q0 = dolfinx.fem.Function(dolfinx.fem.functionspace(msh, lagrange_element(degree, (4,))))
        r0.name, q0.name = "r0", "q0"
        r0_values = r0.x.array.reshape(-1, 3)
        q0_values = q0.x.array.reshape(-1, 4)
        for b, curve in enumerate(beam_mesh.curves):
            nodes = np.flatnonzero(beam == b)
            r0_values[nodes] = curve.position(s[nodes])
            # q and -q are one rotation: take the sign continuous from s = 0, through the
            # vertices (the same on every rank), so that ghosts agree with their owners.
            s_vertex = beam_mesh.vertex_s[b]
            q_vertex = frame_to_quaternion(curve.frame(s_vertex))
            q = frame_to_quaternion(curve.frame(s[nodes]))
            k = np.clip(np.searchsorted(s_vertex, s[nodes], side="right") - 1, 0, len(s_vertex) - 1)
            q *= np.where(np.einsum("ij,ij->i", q, q_vertex[k]) < 0.0, -1.0, 1.0)[:, None]
            q0_values[nodes] = q
        return cls(tau, jac, r0, q0, s, beam)


def cellwise(f: dolfinx.fem.Function, values: npt.NDArray[np.float64]) -> None:
    """Set a DG0 function from per-local-cell values, shape (num_cells, *value_shape)."""
    dofs = f.function_space.dofmap.list[:, 0]
    bs = f.function_space.dofmap.bs
    f.x.array.reshape(-1, bs)[dofs] = np.asarray(values).reshape(len(dofs), bs)
