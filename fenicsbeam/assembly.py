r"""The residual and Newton-matrix callbacks of the SNES (PETSc only).

They assemble what DOLFINx's ``assemble_residual`` and ``assemble_jacobian``
(``dolfinx.fem.petsc``) assemble, for one form or a block of forms (``kind="mpi"``), with
differences that matter on the small and medium problems, where those callbacks' Python is
most of a Newton iteration:

* what does not change between calls is made once: the blocks' index sets and the list of
  blocks with a diagonal, and the Dirichlet conditions by block (made again when the list
  of conditions changes, as the end stops change it);
* the residual is lifted, :math:`b \mathrel{-}= J\,(g - x)` on the constrained columns, only
  when the iterate violates a condition, :math:`x_i \ne g_i` for a constrained :math:`i`
  (checked every call): after the first Newton step of a solve it satisfies them all, and
  the lifting, an assembly of every block of the matrix, is zero;
* the iterate is assigned to the unknowns, the residual assembled by DOLFINx's C++ calls
  (:class:`VectorAssembly`, also the planar half-angle Newton's vector of D) and the
  conditions' rows set by one numpy operation, on a layout of the blocks made once, where
  DOLFINx's Python wrappers dispatch, pack and slice by block, and set each condition by a
  call, at every call (the report's chain: its solve 87 -> 75 ms, Lee's frame's 518 -> 451
  ms, ``benchmarks/bench_scenes.py``);
* a single form of at least :data:`fenicsbeam.cells.MIN_CELLS` cells on one process (a
  beam, or beams that share no joint, serially) is assembled by the cells' C loop of
  :mod:`fenicsbeam.cells` where it applies, without
  DOLFINx's packing of every coefficient, the matrix's zeroing and PETSc's
  ``MatSetValuesBlocked`` (the 10 000-element beam's Newton matrix: 20.7 -> 14.3 ms, its
  residual 3.5 -> 2.5 ms, ``benchmarks/bench_newton.py``); the matrix's first assembly, which
  makes its pattern, is DOLFINx's.

The vectors and matrices are those of DOLFINx to the last bit
(``tests/unit/test_assembly.py``, ``tests/unit/test_cells.py``). On the report's two-beam
chain (54 unknowns, 9 blocks) a residual takes 0.11 ms instead of 0.30 ms and a Newton
matrix 0.27 ms instead of 0.45 ms.

:func:`create_matrix` makes the block matrix those callbacks fill, with the nonzeros the
forms' integrals touch and no more: DOLFINx 0.11's pattern of the joints' facet integrals
adds dense rows.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from itertools import pairwise
from typing import Any

from petsc4py import PETSc

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import numpy.typing as npt
from dolfinx import cpp as _cpp

from fenicsbeam.cells import CellAssembly
from fenicsbeam.geometry import distinct

__all__ = ["Callbacks", "VectorAssembly", "block_lgmaps", "create_matrix"]

_INSERT: Any = PETSc.InsertMode.INSERT
_ADD: Any = PETSc.InsertMode.ADD
_FORWARD: Any = PETSc.ScatterMode.FORWARD
_REVERSE: Any = PETSc.ScatterMode.REVERSE
_FLUSH: Any = PETSc.Mat.AssemblyType.FLUSH


class VectorAssembly:
    """``dolfinx.fem.petsc.assemble_vector(b, F)`` into a zeroed ``b``, its block layout made once.

    DOLFINx's Python wrapper dispatches on the arguments, packs the data and slices the
    vector by block at every call; this calls DOLFINx's C++ assembly on arrays made once
    (per block: its compiled form, where its owned and ghost entries lie in the vector's
    local form, an array to assemble it in). The same vector to the last bit.

    Args:
        F: the compiled form, or one per block.
        blocks: the block layout of the vectors (their ``"_blocks"`` attribute), ``None``
            for one form.
    """

    def __init__(self, F: Any, blocks: Any = None):
        """Make the layout (not collective)."""
        dtype: Any = PETSc.ScalarType
        self.parts: list[tuple[Any, slice | None, slice | None, Any]] = []
        # one form on one process: its cells' C loop where it applies (cells.py)
        self._cells = None if isinstance(F, Sequence) else CellAssembly.of(F)
        if isinstance(F, Sequence):
            owned, ghosts = blocks
            for f, o, g in zip(F, pairwise(owned), pairwise(ghosts), strict=True):
                block = np.zeros(o[1] - o[0] + g[1] - g[0], dtype)
                self.parts.append((f._cpp_object, slice(*o), slice(*g), block))
        else:
            self.parts.append((F._cpp_object, None, None, None))

    def __call__(self, b: PETSc.Vec) -> None:
        """``b`` = the forms' vector (owned and ghost entries, not yet accumulated)."""
        if self._cells is not None:
            self._cells.vector(b)
            return
        with b.localForm() as local:
            values = local.array_w
            values[:] = 0.0
            for a, owned, ghosts, block in self.parts:
                packed = _cpp.fem.pack_constants(a), _cpp.fem.pack_coefficients(a)
                if owned is None:
                    _cpp.fem.assemble_vector(values, a, *packed)
                    continue
                block[:] = 0.0
                _cpp.fem.assemble_vector(block, a, *packed)
                n = owned.stop - owned.start
                values[owned] += block[:n]
                values[ghosts] += block[n:]


class Callbacks:
    """The SNES callbacks of a ``NonlinearProblem`` on ``F`` and ``J``, made once.

    Args:
        F: the compiled residual: one form, or one per block.
        J: the compiled Newton matrix: one form, or the blocks (``None`` for a zero block).
        u: the unknowns the forms read (one function, or one per block).
        bcs: the Dirichlet conditions: a list that may change in place between calls.
        blocks: the block layout of the vectors (their ``"_blocks"`` attribute), ``None``
            for one form.
        after_assign: called once ``u`` holds the iterate, before any assembly (the planar
            half-angle problem sets its forms' unknowns from it).
        before_matrix: called after ``after_assign`` before each Newton matrix (the
            ``"mip"`` tangent moves its last iterate on).
    """

    def __init__(
        self,
        F: Any,
        J: Any,
        u: Any,
        bcs: list[dolfinx.fem.DirichletBC],
        blocks: Any = None,
        *,
        after_assign: Callable[[], None] | None = None,
        before_matrix: Callable[[], None] | None = None,
    ):
        """Make the block layout (not collective)."""
        self._blocked = isinstance(F, Sequence)
        self.F, self.J, self.u, self.bcs, self._blocks = F, J, u, bcs, blocks
        self._after_assign, self._before_matrix = after_assign, before_matrix
        self._key: tuple[int, ...] | None = None
        self._comm = (u[0] if self._blocked else u).function_space.mesh.comm
        if self._blocked:
            spaces: Any = dolfinx.fem.petsc._extract_function_spaces
            rows, cols = spaces(J, 0), spaces(J, 1)
            self._is0 = _cpp.la.petsc.create_index_sets(
                [(V.dofmaps[0].index_map, V.dofmaps[0].index_map_bs) for V in rows]
            )
            self._is1 = _cpp.la.petsc.create_index_sets(
                [(V.dofmaps[0].index_map, V.dofmaps[0].index_map_bs) for V in cols]
            )
            # (i, j, form, its space when it has the same one for rows and columns)
            self._matrix_blocks = [
                (i, j, a._cpp_object, a.function_spaces[0] if square else None)
                for i, row in enumerate(J)
                for j, a in enumerate(row)
                if a is not None
                for square in [a.function_spaces[0] is a.function_spaces[1]]
            ]
            self._rows, self._cols = spaces(F), cols
        else:  # the space of the one form's rows and columns, if the same
            rows, cols = J.function_spaces
            self._square = rows if rows is cols else None
        # one form on one process: its cells' C loop where it applies (cells.py)
        self._cells = None if self._blocked else CellAssembly.of(J)
        # the residual's assembly, and per block (one for one form) its unknown's values and
        # where its owned and ghost entries lie in a vector's local form (None: all of it)
        self._assemble_residual = VectorAssembly(F, blocks)
        self._layout = [
            (v.x.array, owned, ghosts)
            for v, (_, owned, ghosts, _) in zip(
                u if self._blocked else [u], self._assemble_residual.parts, strict=True
            )
        ]

    def install(self, snes: PETSc.SNES, A: PETSc.Mat) -> None:
        """Make these the residual and Newton-matrix callbacks of ``snes``, the matrix ``A``.

        The residual vector stays the SNES's; ``A`` is also the preconditioning matrix.
        """
        function: Any = snes.getFunction()
        snes.setFunction(self.residual, function[0])
        snes.setJacobian(self.jacobian, A, A)

    # -- the conditions ----------------------------------------------------------------------
    def _conditions(self) -> None:
        """The conditions by block and in C++, again when the list changed."""
        key = tuple(map(id, self.bcs))
        if key == self._key:
            return
        self._key = key
        self._cpp_bcs = [bc._cpp_object for bc in self.bcs]
        self._owned: tuple[npt.NDArray[np.int32], npt.NDArray[Any]] | None = None
        if self._blocked:
            by_block = dolfinx.fem.petsc._bcs_by_block
            self._bcs0 = by_block(self._rows, self.bcs)
            self._bcs1 = by_block(self._cols, self.bcs)

    def _owned_conditions(self, b: PETSc.Vec) -> tuple[npt.NDArray[np.int32], npt.NDArray[Any]]:
        """The conditions as arrays: the owned constrained entries of ``b`` and their values.

        The values are those ``DirichletBC.set`` writes (read when the list of conditions
        changes: fenicsbeam's conditions hold constants). One numpy operation then does
        what ``set_bc`` does by a call per condition (and per block): a block's owned
        entries follow the blocks before it in the owned part of a block vector.
        """
        if self._owned is None:
            if self._blocked:
                sizes = [V.dofmap.index_map.size_local * V.dofmap.index_map_bs for V in self._rows]
                by_block = self._bcs0
            else:
                sizes, by_block = [b.getLocalSize()], [self.bcs]
            offset = 0
            dofs, values = [np.empty(0, np.int32)], [np.empty(0, PETSc.ScalarType)]
            for size, bcs in zip(sizes, by_block, strict=True):
                g = np.zeros(size, dtype=PETSc.ScalarType)
                found = [np.empty(0, np.int32)]
                for bc in bcs:
                    indices, first_ghost = bc.dof_indices()
                    found.append(indices[:first_ghost])
                    bc.set(g, None, 1.0)  # (owned entries only: the array is the owned part)
                owned = distinct(np.concatenate(found))
                dofs.append((offset + owned).astype(np.int32))
                values.append(g[owned])
                offset += size
            self._owned = np.concatenate(dofs), np.concatenate(values)
        return self._owned

    def _gaps(self, x: PETSc.Vec, b: PETSc.Vec) -> tuple[npt.NDArray[Any], bool]:
        """``g - x`` on the owned constrained entries, and whether ``x`` misses one (collective)."""
        dofs, g = self._owned_conditions(b)
        gaps = g - x.getArray(readonly=True)[dofs]
        missed = bool(gaps.any())  # (a NaN is missed too)
        if self._comm.size > 1:
            missed = self._comm.allreduce(missed)
        return gaps, missed

    def _assign(self, x: PETSc.Vec) -> None:
        """The unknowns' values from ``x`` (``dolfinx.fem.petsc.assign(x, u)``)."""
        x.ghostUpdate(addv=_INSERT, mode=_FORWARD)
        with x.localForm() as local:
            values = local.array_r
            for u, owned, ghosts in self._layout:
                if owned is None:
                    u[:] = values
                else:
                    n = owned.stop - owned.start
                    u[:n] = values[owned]
                    u[n:] = values[ghosts]
        if self._after_assign is not None:
            self._after_assign()

    # -- the callbacks -----------------------------------------------------------------------
    def residual(self, snes: PETSc.SNES, x: PETSc.Vec, b: PETSc.Vec) -> None:
        """``b`` = the residual at ``x``, lifted and set to ``x - g`` on the conditions."""
        self._assign(x)
        self._conditions()
        if self._blocks is not None:
            b.setAttr("_blocks", self._blocks)
            x.setAttr("_blocks", self._blocks)
        self._assemble_residual(b)
        gaps, violated = self._gaps(x, b)
        if violated:  # (lifted: the matrix's columns of the conditions)
            if self._blocked:
                lift_blocks: Any = dolfinx.fem.petsc.apply_lifting
                lift_blocks(b, self.J, bcs=self._bcs1, x0=x, alpha=-1.0)
            else:
                dolfinx.fem.petsc.apply_lifting(b, [self.J], bcs=[self.bcs], x0=[x], alpha=-1.0)
        b.ghostUpdate(addv=_ADD, mode=_REVERSE)
        dofs, _ = self._owned_conditions(b)  # (set_bc(b, bcs, x0=x, alpha=-1))
        b.getArray()[dofs] = -gaps
        b.ghostUpdate(addv=_INSERT, mode=_FORWARD)

    def jacobian(self, snes: PETSc.SNES, x: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
        """``A`` = the Newton matrix at ``x``, with unit rows and columns on the conditions.

        ``P`` is ``A``: the solver has no separate preconditioning matrix.
        """
        self._assign(x)
        if self._before_matrix is not None:
            self._before_matrix()
        self._conditions()
        if self._cells is not None and self._cells.matrix(A, self.bcs):
            return
        bcs = self._cpp_bcs
        A.zeroEntries()
        if not self._blocked:
            a = self.J._cpp_object
            pack = _cpp.fem.pack_constants(a), _cpp.fem.pack_coefficients(a)
            _cpp.fem.petsc.assemble_matrix(A, a, *pack, bcs)
            if self._square is not None:
                A.assemble(_FLUSH)
                _cpp.fem.petsc.insert_diagonal(A, self._square, bcs, 1.0)
            A.assemble()
            return
        is0, is1 = self._is0, self._is1
        for i, j, a, _ in self._matrix_blocks:
            block = A.getLocalSubMatrix(is0[i], is1[j])
            pack = _cpp.fem.pack_constants(a), _cpp.fem.pack_coefficients(a)
            _cpp.fem.petsc.assemble_matrix(block, a, *pack, bcs, True)
            A.restoreLocalSubMatrix(is0[i], is1[j], block)
        A.assemble(_FLUSH)
        for i, j, _, V in self._matrix_blocks:
            if V is not None:
                block = A.getLocalSubMatrix(is0[i], is1[j])
                _cpp.fem.petsc.insert_diagonal(block, V, bcs, 1.0)
                A.restoreLocalSubMatrix(is0[i], is1[j], block)
        A.assemble()


# -- the block matrix's nonzero pattern --------------------------------------------------------
def _topology(mesh: Any) -> Any:
    """The C++ topology of a mesh (Python or C++)."""
    topology = mesh.topology
    return getattr(topology, "_cpp_object", topology)


class _Unsupported(Exception):
    """An integral whose entities this module cannot map to a space's cells."""


def _argument_cells(
    V: dolfinx.fem.FunctionSpace,
    mesh: Any,
    cells: npt.NDArray[np.int32],
    facets: npt.NDArray[np.int32] | None,
    entity_maps: Sequence[dolfinx.mesh.EntityMap],
) -> npt.NDArray[np.int32]:
    """The cells of ``V``'s mesh at integration entities of ``mesh`` (-1: not there).

    An entity is a cell of ``mesh``, with its local facet ``facets`` for a facet integral; a
    space on a codim-1 submesh (the joints' points) sees the facet itself.
    """
    parent, own = _topology(mesh), _topology(V.mesh)
    if own is parent:
        return cells
    for emap in entity_maps:
        if emap.sub_topology._cpp_object is not own or emap.topology._cpp_object is not parent:
            continue
        if emap.dim == parent.dim:
            return emap.sub_topology_to_topology(cells, inverse=True)
        if emap.dim == parent.dim - 1 and facets is not None:
            c2f = parent.connectivity(parent.dim, parent.dim - 1)
            entities = c2f.array[c2f.offsets[cells] + facets]
            return emap.sub_topology_to_topology(entities.astype(np.int32), inverse=True)
    raise _Unsupported(f"no entity map from the integration mesh to the mesh of {V}")


def _node_dofs(V: dolfinx.fem.FunctionSpace) -> npt.NDArray[np.int32]:
    """The cells' nodes of ``V`` (its dofmap's blocks), shape (cells, nodes per cell)."""
    dofmap: Any = V.dofmap.map()  # type: ignore[attr-defined]
    return np.asarray(dofmap, dtype=np.int32)


def _expanded(
    R: npt.NDArray[np.int64], C: npt.NDArray[np.int64], V: dolfinx.fem.FunctionSpace,
    W: dolfinx.fem.FunctionSpace, row0: int, col0: int, ncols: int,
) -> npt.NDArray[np.int64]:  # fmt: skip
    """The entries (row * ncols + column) of the node pairs (R, C), in order.

    The pairs come sorted by (R, C); each is a block of V's by W's components, and the
    blocks' entries are placed in row-then-column order without sorting them.
    """
    bs0, bs1 = V.dofmap.index_map_bs, W.dofmap.index_map_bs
    n = len(R)
    first = np.concatenate([[True], R[1:] != R[:-1]])
    start = np.maximum.accumulate(np.where(first, np.arange(n), 0))  # of the row's pairs
    count = np.diff(np.append(np.flatnonzero(first), n))[np.cumsum(first) - 1]
    a = np.arange(bs0)[None, :, None]
    b = np.arange(bs1)[None, None, :]
    p = np.arange(n)[:, None, None]
    at = (start[:, None, None] * bs0 * bs1 + a * count[:, None, None] * bs1
          + (p - start[:, None, None]) * bs1 + b)  # fmt: skip
    out = np.empty(n * bs0 * bs1, dtype=np.int64)
    out[at.ravel()] = (
        (row0 + bs0 * R[:, None, None] + a) * ncols + col0 + bs1 * C[:, None, None] + b
    ).ravel()
    return out


def _num_nodes(V: dolfinx.fem.FunctionSpace) -> int:
    """Owned and ghost nodes of ``V``."""
    return int(V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts)


def _touched(
    rows: npt.NDArray[np.int32],
    cols: npt.NDArray[np.int32],
    at0: npt.NDArray[np.int32],
    at1: npt.NDArray[np.int32],
) -> list[tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]]:
    """The dense blocks an integral touches, grouped by the sides present at its entities.

    Args:
        rows: the cells' nodes of the test space (``_node_dofs``).
        cols: the same of the trial space.
        at0: each entity's cell of the test space's mesh on each side (-1: not there).
        at1: the same for the trial space.

    Returns:
        Pairs of arrays (entities, row nodes) and (entities, column nodes).
    """
    weights = 1 << np.arange(at0.shape[1])
    present0, present1 = at0 >= 0, at1 >= 0
    code = (present0 @ weights) * (1 << at0.shape[1]) + present1 @ weights
    out = []
    for value in distinct(code):
        which = np.flatnonzero(code == value)
        m0, m1 = present0[which[0]], present1[which[0]]
        if m0.any() and m1.any():
            r = rows[at0[which][:, m0]].reshape(len(which), -1)
            c = cols[at1[which][:, m1]].reshape(len(which), -1)
            out.append((r, c))
    return out


_SIDES = {
    dolfinx.fem.IntegralType.cell: 1,
    dolfinx.fem.IntegralType.exterior_facet: 1,
    dolfinx.fem.IntegralType.interior_facet: 2,
}


def _offsets(spaces: list[dolfinx.fem.FunctionSpace]) -> npt.NDArray[np.int64]:
    """The blocks' offsets in a block matrix's local layout (owned, ghosts, next block)."""
    sizes = [
        V.dofmap.index_map_bs * (V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts)
        for V in spaces
    ]
    return np.cumsum([0, *sizes], dtype=np.int64)


def _owned(spaces: list[dolfinx.fem.FunctionSpace]) -> tuple[int, int]:
    """(owned, global) unknowns of the blocks ``spaces`` together."""
    sizes = [
        (V.dofmap.index_map_bs * V.dofmap.index_map.size_local,
         V.dofmap.index_map_bs * V.dofmap.index_map.size_global)
        for V in spaces
    ]  # fmt: skip
    return sum(n for n, _ in sizes), sum(N for _, N in sizes)


def block_lgmaps(
    rows: list[dolfinx.fem.FunctionSpace], cols: list[dolfinx.fem.FunctionSpace]
) -> tuple[PETSc.LGMap, PETSc.LGMap]:
    """The local-to-global maps DOLFINx gives the block matrix (``kind="mpi"``) of these spaces.

    The stacked numbering of ``dolfinx::common::stack_index_maps``: a rank's unknowns follow
    those of the ranks before it, block after block, and a ghost takes its number on its
    owner. Local order: each block's owned unknowns, then its ghosts, block after block.
    Made from the spaces' index maps, without the matrix (collective).
    """
    maps: list[PETSc.LGMap] = []
    for spaces in (rows, cols):
        if spaces is not rows and len(spaces) == len(rows) and all(map(operator.is_, spaces, rows)):
            maps.append(maps[0])  # (square: the same map, as DOLFINx shares it)
            continue
        comm = spaces[0].mesh.comm
        bs = [V.dofmap.index_map_bs for V in spaces]
        imaps = [V.dofmap.index_map for V in spaces]
        local = np.cumsum([0] + [b * m.size_local for b, m in zip(bs, imaps, strict=True)])
        offset = comm.exscan(int(local[-1])) or 0
        # per rank: its offset, each block's offset in it and each block's first global index
        table = np.array(
            comm.allgather([offset, *local[:-1], *(m.local_range[0] for m in imaps)]),
            dtype=np.int64,
        ).reshape(comm.size, 1 + 2 * len(spaces))
        indices = []
        for f, (b, m) in enumerate(zip(bs, imaps, strict=True)):
            indices.append(offset + local[f] + np.arange(b * m.size_local, dtype=np.int64))
            owner = m.owners
            start = table[owner, 0] + table[owner, 1 + f]
            first = start + b * (m.ghosts - table[owner, 1 + len(spaces) + f])
            indices.append((first[:, None] + np.arange(b)).ravel())
        numbers: Any = np.concatenate(indices).astype(PETSc.IntType)
        lgmap = PETSc.LGMap().create(numbers, comm=PETSc.COMM_SELF)
        maps.append(lgmap)
    return maps[0], maps[1]


def _csr(
    entries: npt.NDArray[np.int64], nrows: int, ncols: int
) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """Row pointers and columns of sorted entries (row * ``ncols`` + column), ``nrows`` rows."""
    starts = np.searchsorted(entries, np.arange(nrows + 1, dtype=np.int64) * ncols)
    row = np.repeat(np.arange(nrows, dtype=np.int64), np.diff(starts))
    return starts.astype(PETSc.IntType), (entries - row * ncols).astype(PETSc.IntType)


def _preallocate_rows(
    A: Any, starts: npt.NDArray[np.int32], columns: npt.NDArray[np.int32],
    lgmaps: tuple[PETSc.LGMap, PETSc.LGMap], comm: Any,
) -> None:  # fmt: skip
    """Preallocate ``A``'s owned rows for a local CSR and insert it (collective).

    ``starts`` and ``columns`` are the local rows' pointers and local columns.

    A row's counts in and out of the rank's columns come from the local entries; a ghost
    row's entries are counted at its owner, in both parts (a bound: the pattern arrives with
    the insertion, and the assembly squeezes the room left over).
    """
    rows_owned, cols_owned = A.getLocalSize()
    cols_global = A.getSize()[1]
    first_row = comm.exscan(rows_owned) or 0
    first_col = comm.exscan(cols_owned) or 0
    global_rows = lgmaps[0].getIndices().astype(np.int64)
    global_cols = lgmaps[1].getIndices()
    inside = (global_cols >= first_col) & (global_cols < first_col + cols_owned)
    before = np.concatenate([[0], np.cumsum(inside[columns], dtype=np.int64)])
    d = before[starts[1:]] - before[starts[:-1]]
    count = np.diff(starts).astype(np.int64)
    mine = (global_rows >= first_row) & (global_rows < first_row + rows_owned)
    d_nnz, o_nnz = np.zeros(rows_owned, np.int64), np.zeros(rows_owned, np.int64)
    d_nnz[global_rows[mine] - first_row] = d[mine]
    o_nnz[global_rows[mine] - first_row] = (count - d)[mine]
    ghosts = np.flatnonzero(~mine & (count > 0))
    ends = np.array(comm.allgather(first_row + rows_owned), dtype=np.int64)
    owner = np.searchsorted(ends, global_rows[ghosts], side="right")
    order = np.argsort(owner, kind="stable")
    send = np.stack([global_rows[ghosts][order], count[ghosts][order]], axis=1).ravel()
    sizes = 2 * np.bincount(owner, minlength=comm.size)
    got = np.array(comm.alltoall(sizes.tolist()), dtype=np.int64)
    received = np.empty(int(got.sum()), dtype=np.int64)
    comm.Alltoallv([send, sizes], [received, got])
    row, more = received[0::2] - first_row, received[1::2]
    np.add.at(d_nnz, row, more)
    np.add.at(o_nnz, row, more)
    np.minimum(d_nnz, cols_owned, out=d_nnz)
    np.minimum(o_nnz, cols_global - cols_owned, out=o_nnz)
    A.setPreallocationNNZ((d_nnz.astype(PETSc.IntType), o_nnz.astype(PETSc.IntType)))
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)  # (a miscount fails)
    A.setValuesLocalCSR(starts, columns, np.zeros(len(columns)), addv=_ADD)
    A.assemble()


def create_matrix(
    J: list[list[dolfinx.fem.Form | None]], maps: Sequence[dolfinx.mesh.EntityMap]
) -> PETSc.Mat | None:
    r"""The matrix of the blocks ``J`` (``kind="mpi"``) with the nonzeros their integrals touch.

    DOLFINx 0.11 builds the pattern of an interior-facet integral from both cells of every
    facet, also for a space that lives on one side only (a group's beams at a joint): the
    missing side's dofs are read as those of its block's first node, and the assembler
    writes zeros there. The joints of a chain then give each block's first 8 rows a dense
    row (38 000 entries on the 1000-beam chain) and every joint row 8 columns more, and the
    factorisation fills them in: 4.1 million stored entries, 2.5 million of them zeros,
    where the integrals touch 2.9 million. Here each integral's pattern is made from the
    cells that exist on each side (through the entity maps), with every diagonal entry of
    the square blocks (for the Dirichlet rows); the zeros written outside it are ignored
    (``MAT_IGNORE_ZERO_ENTRIES``) and a nonzero there is an error
    (``MAT_NEW_NONZERO_ALLOCATION_ERR``), so a form this pattern misses fails loudly.

    The pattern is made by pairs of nodes (every component of a node couples with every
    component of the nodes it touches), sorted by merging, and set with DOLFINx's
    local-to-global maps (:func:`block_lgmaps`): DOLFINx's own matrix is not needed. On one
    rank the sorted entries are the rows as they are (CSR preallocation). On more, each
    owned row is preallocated from its counts (:func:`_preallocate_rows`) and the local CSR
    inserted, its ghost rows' entries going to their owners. The "block matrix" phase of
    ``bench_setup.py --chain 1000 --chain 4000``, serially: 108-138 ms at 1000 beams
    (174-177 ms by PETSc's COO preallocation), 0.62-0.68 s at 4000 (0.63-0.76 s by COO;
    1.05 s from the entries one by one, and DOLFINx's matrix, made first, took 0.61 s more).
    On 2 ranks PETSc's COO was slower than the serial CSR, and a CSR made on each rank in
    global numbers (the ghost rows' entries sent first) slower still.

    Args:
        J: the compiled blocks (``None``: a zero block).
        maps: the entity maps from the forms' integration mesh to the spaces' meshes.

    Returns:
        The matrix, or ``None`` (before any collective call) for a form with integrals this
        cannot map: other than cell and facet ones, or on a mesh without an entity map.
    """
    spaces: Any = dolfinx.fem.petsc._extract_function_spaces
    rows, cols = spaces(J, 0), spaces(J, 1)
    forms = [(i, j, a) for i, row in enumerate(J) for j, a in enumerate(row) if a is not None]
    if any(t not in _SIDES for _, _, a in forms for t in a._cpp_object.integral_types):
        return None
    off0, off1 = _offsets(rows), _offsets(cols)
    # the touched blocks of nodes, by pair of blocks: (entities, rows), (entities, columns)
    touched: dict[tuple[int, int], list[tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]]]
    touched = {}
    for i, j, a in forms:
        form = a._cpp_object
        nodes = _node_dofs(rows[i]), _node_dofs(cols[j])
        for kind in form.integral_types:
            for k in range(form.num_integrals(kind, 0)):
                data = form.domains(kind, k)
                if kind == dolfinx.fem.IntegralType.cell:
                    sides = [(data, None)]
                else:
                    data = data.reshape(-1, 2 * _SIDES[kind])
                    sides = [(data[:, 2 * s], data[:, 2 * s + 1]) for s in range(_SIDES[kind])]
                try:
                    at = [
                        np.stack([_argument_cells(V, form.mesh, c, f, maps) for c, f in sides], 1)
                        for V in (rows[i], cols[j])
                    ]
                except _Unsupported:
                    return None
                touched.setdefault((i, j), []).extend(_touched(*nodes, *at))
    # every component of a node couples with every one of the nodes it touches: the entries
    # are the node pairs' blocks (each pair once), then the diagonal of the square blocks
    # (Dirichlet rows) where no pair holds it
    square = [i for i, V in enumerate(rows) if i < len(cols) and cols[i] is V]
    assert all(off0[i] == off1[i] for i in square)
    ncols = int(off1[-1])
    runs = []  # sorted runs of entries (row * ncols + column), one per pair of blocks
    diagonal_pairs: dict[int, npt.NDArray[np.int64]] = {}  # square block -> nodes R of (R, R)
    for (i, j), pairs in touched.items():
        if not pairs:  # (none of its entities on this rank)
            continue
        width = _num_nodes(cols[j])
        keys = np.concatenate(
            [(r[:, :, None].astype(np.int64) * width + c[:, None, :]).ravel() for r, c in pairs]
        )
        keys = np.sort(keys)  # (np.unique's hashing is 10 times slower)
        keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
        R, C = keys // width, keys % width
        if i in square and j == i:
            diagonal_pairs[i] = R[R == C]
        runs.append(_expanded(R, C, rows[i], cols[j], int(off0[i]), int(off1[j]), ncols))
    for i in square:
        bs, owned = rows[i].dofmap.index_map_bs, rows[i].dofmap.index_map.size_local
        free = np.ones(owned, dtype=bool)
        held = diagonal_pairs.get(i, np.empty(0, dtype=np.int64))
        free[held[held < owned]] = False
        diagonal = off0[i] + (bs * np.flatnonzero(free)[:, None] + np.arange(bs)).ravel()
        runs.append(diagonal.astype(np.int64) * (ncols + 1))
    # a merge of sorted runs (timsort): the local rows and columns in order
    entries = np.sort(np.concatenate(runs), kind="stable")
    comm = forms[0][2].mesh.comm
    A: Any = PETSc.Mat().create(comm)
    A.setSizes((_owned(rows), _owned(cols)))
    A.setType(PETSc.Mat.Type.AIJ)
    lgmaps = block_lgmaps(rows, cols)
    A.setLGMap(*lgmaps)
    csr = _csr(entries, int(off0[-1]), ncols)
    if comm.size == 1:  # the local numbering is the global one: the entries are the pattern
        A.setPreallocationCSR(csr)
    else:  # (the ghost rows' entries go to their owners with the insertion)
        _preallocate_rows(A, *csr, lgmaps, comm)
    A.setOption(PETSc.Mat.Option.IGNORE_ZERO_ENTRIES, True)
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
    return A
