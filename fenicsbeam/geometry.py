"""The parent mesh of all beams, its groups and joints, and the reference fields.

Every beam is a chain of straight interval cells (gdim 3) whose vertices lie on its reference
centreline at equal arc-length spacing; a child beam's start vertex *is* its parent's end
vertex, so a joint is an interior facet (a vertex) of the parent mesh. The exact geometry is
carried by data, not by the mesh: the arc-length parameter ``s`` is linear on each chord, so
on a cell

    d/ds = (1 / jac) tau . grad,      ds = jac dx,      jac = (s_b - s_a) / |x_b - x_a|,

with ``tau`` the unit chord from its ``s_a`` end to its ``s_b`` end; the reference position
``r0`` and frame quaternion ``q0`` are interpolated from the exact curve at the Lagrange nodes.
All of these are :class:`dolfinx.fem.Function` data, so new numbers never recompile a form.

Beams are coloured into *groups* so that the beams of one group never share a vertex (a
chain alternates two groups; a tree needs as many as the most beams meeting at a point). Each
group is a codim-0 submesh with its own spaces; joints couple two groups through two-sided
point integrals on the parent. The number of groups, spaces and forms does not grow with the
number of beams.
"""

from __future__ import annotations

import collections
import functools
from dataclasses import dataclass, field
from typing import Any

from mpi4py import MPI

import basix.ufl
import dolfinx
import numpy as np
import numpy.typing as npt
import ufl

from fenicsbeam.centreline import Centreline, centreline, frame_to_quaternion
from fenicsbeam.scene import Scene, SceneError

__all__ = [
    "BeamMesh",
    "Group",
    "JointSite",
    "ReferenceFields",
    "cellwise",
    "colour_beams",
    "create_beam_mesh",
    "distinct",
    "lagrange_element",
]


@functools.cache
def lagrange_element(degree: int, shape: tuple[int, ...] = ()) -> basix.ufl._ElementBase:
    """Lagrange element on an interval with its nodes at the Gauss-Lobatto points.

    The nodal quadrature of the rotation gauge (see :mod:`fenicsbeam.problem`) needs the
    nodes to coincide with the Gauss-Lobatto-Legendre points (so for degree 3, the
    ``gll_warped`` variant). Made once per process: an element is a description, every
    problem can share it, and a set-up asks for a dozen.
    """
    return basix.ufl.element(
        "Lagrange",
        "interval",
        degree,
        lagrange_variant=basix.LagrangeVariant.gll_warped,
        shape=shape,
    )


@functools.cache
def _element(
    cell: dolfinx.mesh.CellType, family: str, degree: int, shape: tuple[int, ...] | None = None
) -> basix.ufl._ElementBase:
    """``dolfinx.fem.functionspace``'s element of ``(family, degree, shape)``, made once."""
    name = dolfinx.mesh.to_string(cell)
    return basix.ufl.element(family, name, degree, shape=shape, dtype=np.float64)


def distinct(values: npt.ArrayLike) -> npt.NDArray[Any]:
    """The sorted distinct values of ``values`` (flattened): ``np.unique(values)``.

    Without ``np.unique``, which imports ``numpy.ma`` at a process's first call (to ask
    whether its argument is masked): see :func:`fenicsbeam.canonical._domains`.
    """
    a = np.sort(np.asarray(values).ravel())
    return a[np.concatenate([[True], a[1:] != a[:-1]])] if a.size else a


def _functionspace(
    mesh: dolfinx.mesh.Mesh, element: basix.ufl._ElementBase
) -> dolfinx.fem.FunctionSpace:
    """``dolfinx.fem.functionspace(mesh, element)`` for an element of the mesh's cell.

    The same objects, without what DOLFINx's function does around them for any input: it
    tries ``element`` as ``(family, degree)`` (an exception) and compares the UFL cells of
    element and mesh (new ``ufl.Cell`` objects), which costs more than the dofmap of a beam
    (collective, as DOLFINx's).
    """
    assert element.cell_type.name == mesh.topology.cell_type.name, "the element's cell"
    dtype = mesh.geometry.x.dtype
    fe = dolfinx.fem.element.finiteelement(mesh.topology.cell_type, element, dtype)
    dofmap = dolfinx.cpp.fem.create_dofmap(mesh.comm, mesh.topology._cpp_object, fe._cpp_object)
    cpp = dolfinx.cpp.fem.FunctionSpace_float64(mesh._cpp_object, fe._cpp_object, dofmap)
    return dolfinx.fem.FunctionSpace(mesh, element, cpp)


def colour_beams(scene: Scene) -> tuple[list[int], list[int]]:
    """Group of each beam, and slot of each joint among the joints at its vertex.

    Beams meeting at a vertex (a parent and its children there) get distinct groups, chosen
    greedily from the roots down; joints at one vertex are numbered 0, 1, ... in scene order.
    """
    index = {b.name: i for i, b in enumerate(scene.beams)}
    group = [-1] * len(scene.beams)
    children: dict[int, list[int]] = {}
    slots = []
    for j in scene.joints:
        kids = children.setdefault(index[j.parent], [])
        slots.append(len(kids))
        kids.append(index[j.child])
    is_child = {index[j.child] for j in scene.joints}
    stack = [b for b in range(len(scene.beams)) if b not in is_child]
    for b in stack:
        group[b] = 0
    while stack:
        p = stack.pop()
        used = {group[p]}
        for c in children.get(p, []):
            g = min(set(range(len(used) + 1)) - used)
            group[c] = g
            used.add(g)
            stack.append(c)
    return group, slots


@dataclass
class Group:
    """One group of beams: a submesh of the parent (or the parent itself).

    Attributes:
        index: group number.
        mesh: the submesh (the parent mesh when there is a single group).
        entity_map: cell map to the parent, ``None`` when ``mesh`` is the parent.
        parent_cells: parent cell of each local cell of ``mesh``.
        vertex_to_sub: local sub-mesh vertex of each local parent vertex (-1: not in group).
    """

    index: int
    mesh: dolfinx.mesh.Mesh
    entity_map: dolfinx.mesh.EntityMap | None
    parent_cells: npt.NDArray[np.int32]
    vertex_to_sub: npt.NDArray[np.int32]


@dataclass
class JointSite:
    """Where a joint sits in the meshes (local data of this rank).

    Attributes:
        joint: index in ``scene.joints``.
        slot: its number among the joints at its vertex.
        vertex: local parent vertex, or -1 if this rank does not hold it.
        owned: this rank owns the vertex (and so integrates the joint).
        parent_cell: local parent-mesh cell of the parent beam at the joint (-1 if absent).
        child_cell: local parent-mesh cell of the child beam at the joint (-1 if absent).
    """

    joint: int
    slot: int
    vertex: int
    owned: bool
    parent_cell: int
    child_cell: int


@dataclass
class BeamMesh:
    """The parent mesh and its bookkeeping.

    Attributes:
        mesh: interval mesh in 3D holding every beam.
        curves: reference centreline of each beam (scene order).
        beam_group: group of each beam.
        cell_beam: beam index of each local cell (owned and ghost), shape (num_cells,).
        cell_s: arc length of the two ends of each local cell, shape (num_cells, 2).
        cell_x: reference position of those ends, shape (num_cells, 2, 3).
        end_vertices: local vertex of ``(beam index, "start" | "end")``, for the vertices
            present on this rank (owned or ghost).
        vertex_s: arc length of the vertices of each beam (the same on every rank).
        groups: the beam groups.
        joints: where each joint sits (scene order).
        slot_meshes: per slot, the point submesh of the joint vertices and its entity map
            (empty without joints).
        facet_tags: exterior facets (free beam ends) tagged with their cell's group.
    """

    mesh: dolfinx.mesh.Mesh
    curves: tuple[Centreline, ...]
    beam_group: list[int]
    cell_beam: npt.NDArray[np.int32]
    cell_s: npt.NDArray[np.float64]
    cell_x: npt.NDArray[np.float64]
    end_vertices: dict[tuple[int, str], int]
    vertex_s: tuple[npt.NDArray[np.float64], ...]
    groups: list[Group]
    joints: list[JointSite]
    slot_meshes: list[tuple[dolfinx.mesh.Mesh, dolfinx.mesh.EntityMap]]
    facet_tags: dolfinx.mesh.MeshTags
    _spaces: dict[tuple[int, Any], dolfinx.fem.FunctionSpace] = field(
        default_factory=dict, repr=False, compare=False
    )

    def space(self, mesh: dolfinx.mesh.Mesh, element: Any) -> dolfinx.fem.FunctionSpace:
        """``dolfinx.fem.functionspace(mesh, element)``, made once per mesh and element.

        Collective the first time. A problem's fields share their spaces: each new space
        builds a dofmap, and a set-up made a dozen, several of them of the same element.
        """
        key = (id(mesh), element)
        V = self._spaces.get(key)
        if V is None:
            if isinstance(element, tuple):  # (family, degree[, shape]): the process's element
                element = _element(mesh.topology.cell_type, *element)
            V = self._spaces[key] = _functionspace(mesh, element)
        return V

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

    def cell_group(self) -> npt.NDArray[np.int32]:
        """Group of each local parent cell."""
        return np.asarray(self.beam_group, dtype=np.int32)[self.cell_beam]


def _check_joint_positions(scene: Scene, curves: tuple[Centreline, ...]) -> None:
    index = {b.name: i for i, b in enumerate(scene.beams)}
    for j in scene.joints:
        p, c = curves[index[j.parent]], curves[index[j.child]]
        gap = float(
            np.linalg.norm(p.position(np.array([p.length]))[0] - c.position(np.zeros(1))[0])
        )
        if gap > 1e-8 * max(p.length, c.length):
            raise SceneError(
                f"{scene.source}: [[joint]] {j.name!r}: the end of {j.parent!r} and the start of "
                f"{j.child!r} are {gap:.3g} apart; they must coincide"
            )


def create_beam_mesh(scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> BeamMesh:
    """Mesh every beam of ``scene`` as one parent mesh (cells distributed over ``comm``).

    The input is built identically on every rank (it is small: two numbers per vertex), and
    rank 0 alone hands it to :func:`dolfinx.mesh.create_mesh`.
    """
    curves = tuple(centreline(b) for b in scene.beams)
    _check_joint_positions(scene, curves)  # before any collective call
    index = {b.name: i for i, b in enumerate(scene.beams)}
    beam_group, slots = colour_beams(scene)
    parent_of = {index[j.child]: index[j.parent] for j in scene.joints}

    counts = np.array([b.elements for b in scene.beams], dtype=np.int64)
    cell_offsets = np.concatenate([[0], np.cumsum(counts)])
    s_nodes = [np.linspace(0.0, c.length, n + 1) for c, n in zip(curves, counts, strict=True)]
    # Vertex ids: every beam owns its vertices but a child's start, which is its parent's end.
    own = [n + (0 if b in parent_of else 1) for b, n in enumerate(counts)]
    first_own = np.concatenate([[0], np.cumsum(own)])
    beam_vertices = []
    for b in range(len(counts)):
        ids = np.arange(first_own[b], first_own[b + 1])
        beam_vertices.append(ids if b not in parent_of else np.concatenate([[-1], ids]))
    for b in parent_of:  # a parent's end is always one of its own vertices
        beam_vertices[b][0] = beam_vertices[parent_of[b]][-1]
    x_nodes = np.empty((int(first_own[-1]), 3))
    for b, (c, s) in enumerate(zip(curves, s_nodes, strict=True)):
        start = 0 if b not in parent_of else 1
        x_nodes[beam_vertices[b][start:]] = c.position(s[start:])
    cells = np.vstack([np.column_stack([v[:-1], v[1:]]) for v in beam_vertices])

    children = collections.Counter(j.parent for j in scene.joints)
    links = max(1 + max(children[b.name] for b in scene.beams), 2)
    element = ufl.Mesh(basix.ufl.element("Lagrange", "interval", 1, shape=(3,)))
    partitioner = None  # (one rank: the same mesh, without the partitioner's dual graph)
    if comm.size > 1:
        partitioner = dolfinx.mesh.create_cell_partitioner(  # type: ignore[call-arg]
            dolfinx.mesh.GhostMode.shared_facet, links
        )
    if comm.rank == 0:
        msh = dolfinx.mesh.create_mesh(comm, cells, element, x_nodes, partitioner, links)
    else:
        msh = dolfinx.mesh.create_mesh(
            comm, np.empty((0, 2), dtype=np.int64), element, np.empty((0, 3)), partitioner, links
        )
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim, 0)
    msh.topology.create_connectivity(0, tdim)

    original = np.asarray(msh.topology.original_cell_index, dtype=np.int64)
    cell_beam = (np.searchsorted(cell_offsets, original, side="right") - 1).astype(np.int32)
    element_index = original - cell_offsets[cell_beam]
    spacing = np.array([c.length for c in curves])[cell_beam] / counts[cell_beam]
    cell_s = np.column_stack([element_index * spacing, (element_index + 1) * spacing])
    all_vertices = np.concatenate(beam_vertices)
    vertex_offsets = np.concatenate([[0], np.cumsum(counts + 1)])
    first = vertex_offsets[cell_beam] + element_index
    cell_x = np.stack([x_nodes[all_vertices[first]], x_nodes[all_vertices[first + 1]]], axis=1)

    # Input vertex index of each local vertex, through the P1 geometry dofmap.
    c2v = msh.topology.connectivity(tdim, 0).array.reshape(-1, 2)
    geometry_dofs = msh.geometry.dofmaps[0].reshape(-1, 2)
    vmap = msh.topology.index_map(0)
    num_vertices = vmap.size_local + vmap.num_ghosts
    input_vertex = np.empty(num_vertices, dtype=np.int64)
    input_vertex[c2v.ravel()] = msh.geometry.input_global_indices[geometry_dofs.ravel()]
    lookup = {int(iv): v for v, iv in enumerate(input_vertex)}
    end_vertices: dict[tuple[int, str], int] = {}
    for b, ids in enumerate(beam_vertices):
        for at, iv in (("start", ids[0]), ("end", ids[-1])):
            if int(iv) in lookup:
                end_vertices[(b, at)] = lookup[int(iv)]

    num_groups = max(beam_group) + 1
    cell_group = np.asarray(beam_group, dtype=np.int32)[cell_beam]
    groups = []
    for g in range(num_groups):
        if num_groups == 1:
            sub, emap = msh, None
            parent_cells = np.arange(len(cell_beam), dtype=np.int32)
            vertex_to_sub = np.arange(num_vertices, dtype=np.int32)
        else:
            sub, emap, vertex_map, _ = dolfinx.mesh.create_submesh(
                msh, tdim, np.flatnonzero(cell_group == g).astype(np.int32)
            )
            sub.topology.create_connectivity(tdim, 0)
            sub.topology.create_connectivity(0, tdim)
            ncells = sub.topology.index_map(tdim)
            parent_cells = emap.sub_topology_to_topology(
                np.arange(ncells.size_local + ncells.num_ghosts, dtype=np.int32), inverse=False
            )
            vertex_to_sub = vertex_map.sub_topology_to_topology(
                np.arange(num_vertices, dtype=np.int32), inverse=True
            )
        groups.append(Group(g, sub, emap, np.asarray(parent_cells), np.asarray(vertex_to_sub)))

    v2c = msh.topology.connectivity(0, tdim)
    sites = []
    for i, j in enumerate(scene.joints):
        v = end_vertices.get((index[j.parent], "end"), -1)
        pc = cc = -1
        if v >= 0:
            for c in v2c.links(v):
                if cell_beam[c] == index[j.parent]:
                    pc = int(c)
                elif cell_beam[c] == index[j.child]:
                    cc = int(c)
        sites.append(JointSite(i, slots[i], v, 0 <= v < vmap.size_local, pc, cc))
    slot_meshes = []
    for k in range(max(slots, default=-1) + 1):
        verts = distinct([s.vertex for s in sites if s.slot == k and s.vertex >= 0])
        point_mesh, pmap, _, _ = dolfinx.mesh.create_submesh(msh, 0, verts.astype(np.int32))
        slot_meshes.append((point_mesh, pmap))

    msh.topology.create_connectivity(tdim - 1, tdim)
    exterior = dolfinx.mesh.exterior_facet_indices(msh.topology)
    exterior_cell = np.array([v2c.links(f)[0] for f in exterior], dtype=np.int32)
    facet_tags = dolfinx.mesh.meshtags(
        msh, 0, exterior.astype(np.int32), cell_group[exterior_cell].astype(np.int32)
    )
    return BeamMesh(
        msh, curves, beam_group, cell_beam, cell_s, cell_x, end_vertices, tuple(s_nodes),
        groups, sites, slot_meshes, facet_tags,
    )  # fmt: skip


@dataclass
class ReferenceFields:
    """Data fields describing the reference configuration of one group (no unknowns).

    Attributes:
        r0: reference centreline position, Lagrange of the solution degree, shape (3,).
        q0: reference frame quaternion, R(q0) = [D1, D2, D3], same space, shape (4,).
        s: arc length of each node of the space of ``r0`` (local, owned then ghost).
        node_beam: beam index of each of those nodes.
    """

    r0: dolfinx.fem.Function
    q0: dolfinx.fem.Function
    s: npt.NDArray[np.float64]
    node_beam: npt.NDArray[np.int32]

    @classmethod
    def create(cls, beam_mesh: BeamMesh, group: Group, degree: int) -> ReferenceFields:
        """Interpolate the exact reference geometry of the beams of ``group``."""
        pc = group.parent_cells
        cell_x, cell_s = beam_mesh.cell_x[pc], beam_mesh.cell_s[pc]
        h = np.linalg.norm(cell_x[:, 1] - cell_x[:, 0], axis=1)
        r0 = dolfinx.fem.Function(beam_mesh.space(group.mesh, lagrange_element(degree, (3,))))
        q0 = dolfinx.fem.Function(beam_mesh.space(group.mesh, lagrange_element(degree, (4,))))
        # (the nodes of r0's space: its dofmap lists them, blocked, as a scalar space's would)
        dofs = r0.function_space.dofmap.list
        x = r0.function_space.tabulate_dof_coordinates()
        # Arc length at each node: linear along the chord of (any) cell holding it.
        t = np.linalg.norm(x[dofs] - cell_x[:, :1], axis=2) / h[:, None]
        s_cell = cell_s[:, :1] + t * (cell_s[:, 1:] - cell_s[:, :1])
        s = np.empty(x.shape[0])
        beam = np.empty(x.shape[0], dtype=np.int32)
        s[dofs.ravel()] = s_cell.ravel()
        beam[dofs.ravel()] = np.repeat(beam_mesh.cell_beam[pc], dofs.shape[1])

        r0.name, q0.name = f"r0_{group.index}", f"q0_{group.index}"
        r0_values = r0.x.array.reshape(-1, 3)
        q0_values = q0.x.array.reshape(-1, 4)
        order = np.argsort(beam, kind="stable")  # (each beam's nodes in increasing order)
        bounds = np.searchsorted(beam[order], np.arange(len(beam_mesh.curves) + 1))
        here = distinct(beam)
        node_lists, node_frames, vertex_frames, vertex_of_node, vertex_starts = [], [], [], [], [0]
        for b in here:
            curve = beam_mesh.curves[b]
            nodes = order[bounds[b] : bounds[b + 1]]
            node_lists.append(nodes)
            r0_values[nodes] = curve.position(s[nodes])
            s_vertex = beam_mesh.vertex_s[b]
            node_frames.append(curve.frame(s[nodes]))
            vertex_frames.append(curve.frame(s_vertex))
            k = np.clip(np.searchsorted(s_vertex, s[nodes], side="right") - 1, 0, len(s_vertex) - 1)
            vertex_of_node.append(vertex_starts[-1] + k)
            vertex_starts.append(vertex_starts[-1] + len(s_vertex))
        if len(here):
            # q and -q are one rotation: take the sign continuous from s = 0, through the
            # vertices (the same on every rank), so that ghosts agree with their owners. (All
            # beams in one call, each aligned on its own.)
            nodes = np.concatenate(node_lists)
            node_starts = np.cumsum([0] + [len(n) for n in node_lists[:-1]])
            q = frame_to_quaternion(np.concatenate(node_frames), node_starts)
            q_vertex = frame_to_quaternion(np.concatenate(vertex_frames), vertex_starts[:-1])
            k = np.concatenate(vertex_of_node)
            q *= np.where(np.einsum("ij,ij->i", q, q_vertex[k]) < 0.0, -1.0, 1.0)[:, None]
            q0_values[nodes] = q
        return cls(r0, q0, s, beam)


def chord_fields(beam_mesh: BeamMesh) -> tuple[dolfinx.fem.Function, dolfinx.fem.Function]:
    """Chord fields on the parent mesh.

    Returns:
        ``tau`` (unit chord towards increasing s, DG0 (3,)) and ``jac`` (ds/dx, DG0).
    """
    msh = beam_mesh.mesh
    chord = beam_mesh.cell_x[:, 1] - beam_mesh.cell_x[:, 0]
    h = np.linalg.norm(chord, axis=1)
    tau = dolfinx.fem.Function(beam_mesh.space(msh, ("DG", 0, (3,))), name="tau")
    jac = dolfinx.fem.Function(beam_mesh.space(msh, ("DG", 0)), name="jac")
    cellwise(tau, chord / h[:, None])
    cellwise(jac, (beam_mesh.cell_s[:, 1] - beam_mesh.cell_s[:, 0]) / h)
    return tau, jac


def cellwise(f: dolfinx.fem.Function, values: npt.NDArray[np.float64]) -> None:
    """Set a DG0 function from per-local-cell values, shape (num_cells, *value_shape)."""
    dofs = f.function_space.dofmap.list[:, 0]
    bs = f.function_space.dofmap.bs
    f.x.array.reshape(-1, bs)[dofs] = np.asarray(values).reshape(len(dofs), bs)
