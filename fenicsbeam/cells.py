r"""A serial form's cell and end-point integrals assembled in one C loop (PETSc BAIJ).

DOLFINx assembles a form in C++, but a Newton matrix of a single beam pays, around FFCx's
kernels, for steps that a beam does not need at every call: the packing of all the form's
coefficients into an array (72 per element for the 3D ``"mip"`` matrix, most of them data
that never change), the zeroing of the whole matrix, and PETSc's ``MatSetValuesBlocked``,
which looks each element block up in its row. On 10 000 P1 elements these take 9 of the
matrix's 21 ms, the kernels 12 (``benchmarks/bench_newton.py``).

:class:`CellAssembly` does the same assembly in one C loop per integral (``cells.c``): per
entity, the coefficients are gathered from the functions' arrays into the kernel's ``w``
(as DOLFINx packs them), the kernel is called, and the element tensor is added to the
vector, or written into the matrix's blocks at offsets found once from its pattern. The
first contribution to a block is written, the others added, so the matrix is never zeroed
(the pattern's blocks no integral touches are). Dirichlet conditions are applied as
DOLFINx applies them: their rows and columns left out of every element matrix, a unit
diagonal. The vectors and matrices are DOLFINx's to the last bit
(``tests/unit/test_cells.py``).

An integral of at least :data:`THREAD_CELLS` entities per thread is shared between
threads (:func:`fenicsbeam.clib.thread_count`; POSIX threads made at each call), each over
a contiguous range of its entities. A thread adds to the blocks that no other range
touches; the blocks that two ranges touch (on a beam, the node between two ranges) are
added to after the threads end, on one thread, by the entities that touch them in their
order. Each block thus receives its contributions in the order of one loop, and the vectors
and matrices are the same to the last bit on any number of threads (tested with 1, 2 and
3). On 10 000 P1 elements, 2 threads take the "mip" matrix from 14.5 to 8.0 ms and the
residual from 2.5 to 1.4 ms (``benchmarks/bench_newton.py``).

It takes a form of cell and exterior facet integrals (a beam's ends) on one process, whose
spaces' elements need no dof transformations (Lagrange and DG on intervals), and a matrix
of type ``seqbaij`` of the arguments' block size; :meth:`CellAssembly.of` returns ``None``
for anything else, which DOLFINx then assembles.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path
from typing import Any

from petsc4py import PETSc

import dolfinx.fem
import numpy as np
import numpy.typing as npt
from dolfinx import cpp as _cpp
from dolfinx.fem import IntegralType

from fenicsbeam import clib
from fenicsbeam.geometry import distinct

__all__ = ["MAX_THREADS", "MIN_CELLS", "THREAD_CELLS", "CellAssembly"]

#: The fewest cells of a form that the loop assembles: its set-up (0.4 ms per form) pays
#: for itself in about ten Newton iterations at 300 cells (0.3 ms saved per iteration at
#: 1000, the matrix's and the residual's: ``benchmarks/bench_newton.py``); smaller forms
#: are DOLFINx's.
MIN_CELLS = 300

#: The fewest entities per thread of an integral that is shared between threads, by the
#: form's rank: a thread is made and joined at each call (about 0.07 ms). On P1 beams in 3D
#: with 2 threads (``benchmarks/bench_threads.py``), the residual's loop took 0.171 instead
#: of 0.156 ms at 600 cells, 0.217 instead of 0.249 at 1000; the "mip" Newton matrix's
#: 0.311 instead of 0.437 at 300 cells, 0.160 instead of 0.169 at 100.
THREAD_CELLS = {1: 400, 2: 100}

#: The most threads an integral is shared between (``cells.c``'s ``MAX_THREADS``).
MAX_THREADS = 64

_SOURCE = Path(__file__).with_name("cells.c")
_PTR, _I8, _I32, _I64 = ctypes.c_void_p, ctypes.c_int8, ctypes.c_int32, ctypes.c_int64
#: the integrals it assembles, and their entities' stride (cells; (cell, local facet) pairs)
_STRIDES = {IntegralType.cell: 1, IntegralType.exterior_facet: 2}


class _Form(ctypes.Structure):
    """``fb_form`` of ``cells.c``: what a form's integrals share."""

    _fields_ = [
        ("num_coefficients", _I32),
        ("values", _PTR),
        ("dofs", _PTR),
        ("num_dofs", _PTR),
        ("bs", _PTR),
        ("constants", _PTR),
        ("x", _PTR),
        ("x_dofs", _PTR),
        ("x_num_dofs", _I32),
        ("arguments", _PTR),
        ("num_arguments", _I32),
        ("w", _PTR),
        ("coordinates", _PTR),
        ("element", _PTR),
        ("w_size", _I64),
        ("coordinates_size", _I64),
        ("element_size", _I64),
    ]


class _Integral(ctypes.Structure):
    """``fb_integral`` of ``cells.c``: one integral's kernel, entities and matrix blocks."""

    _fields_ = [
        ("kernel", _PTR),
        ("active", _PTR),
        ("n", _I64),
        ("entities", _PTR),
        ("stride", _I32),
        ("at", _PTR),
        ("first", _PTR),
        ("threads", _I32),
        ("vector_shared", _PTR),
        ("matrix_shared", _PTR),
        ("num_boundary", _I64),
        ("boundary", _PTR),
    ]


@functools.cache
def library(folder: Path, bs: int) -> ctypes.CDLL:
    """The compiled ``cells.c`` of the arguments' block size ``bs`` in ``folder``.

    Compiled there first if it is not, in about 0.3 s.
    """
    target = clib.build(_SOURCE, folder, f"fenicsbeam_cells{bs}", [f"BLOCK_SIZE={bs}"])
    lib = ctypes.CDLL(str(target))
    lib.fb_vector.restype = lib.fb_matrix.restype = None
    lib.fb_vector.argtypes = [_PTR, _I32, _PTR, _I64, _PTR]
    lib.fb_matrix.argtypes = [_PTR, _I32, _PTR, _PTR, _I64, _PTR, _I64, _PTR, _PTR]
    return lib


def _shared(blocks: npt.NDArray[np.int64], threads: int) -> npt.NDArray[np.uint8]:
    """Whether the ranges of more than one of ``threads`` threads touch each block.

    ``blocks``: the blocks' ids, entity by entity; ``cells.c``'s ranges: entities t n / T to
    (t + 1) n / T on thread t.
    """
    n = blocks.shape[0]
    thread = np.repeat(np.arange(threads), np.diff(np.arange(threads + 1) * n // threads))
    ids = distinct(blocks)  # (not np.unique: see geometry.distinct)
    index = np.searchsorted(ids, blocks.reshape(n, -1))
    each = np.broadcast_to(thread[:, None], index.shape)
    low, high = np.full(len(ids), threads), np.full(len(ids), -1)
    np.minimum.at(low, index, each)
    np.maximum.at(high, index, each)
    return (low[index] != high[index]).astype(np.uint8).ravel()


def _address(array: npt.NDArray[Any]) -> int:
    """Where ``array``'s data lie (numpy's ``ctypes.data``, several times faster)."""
    return int(array.__array_interface__["data"][0])


def _kernels(form: dolfinx.fem.Form) -> list[tuple[Any, int, int, npt.NDArray[np.int8]]] | None:
    """(type, index, kernel pointer, active coefficients) of each integral; ``None``: unknown.

    From the form's UFCx form (a form joined from pieces compiled apart, :mod:`fenicsbeam.jit`,
    has none: DOLFINx assembles it). ``index`` is the integral's position among those of its
    type (DOLFINx's ``domains``).
    """
    a = form._cpp_object
    n = len(a.coefficients)
    found = []
    ufcx, module = form.ufcx_form, getattr(form, "module", None)
    if ufcx is None or module is None:
        return None
    offsets = ufcx.form_integral_offsets
    for kind in a.integral_types:
        for index, j in enumerate(range(offsets[kind.value], offsets[kind.value + 1])):
            integral = ufcx.form_integrals[j]
            pointer = int(module.ffi.cast("uintptr_t", integral.tabulate_tensor_float64))
            active = np.array([integral.enabled_coefficients[k] for k in range(n)], np.int8)
            found.append((kind, index, pointer, active))
    return found


class CellAssembly:
    """The vector or matrix of a form, assembled by ``cells.c`` (see the module).

    Made by :meth:`of`, which checks that it applies. Not collective (one process).

    Args:
        form: the compiled form (rank 1 or 2).
        kernels: its integrals (:func:`_kernels`).
        folder: where the compiled ``cells.c`` is kept.
        threads: the most threads an integral is shared between.
    """

    def __init__(
        self,
        form: dolfinx.fem.Form,
        kernels: list[tuple[Any, int, int, npt.NDArray[np.int8]]],
        folder: Path,
        threads: int = 1,
    ):
        """Gather the form's arrays and make its integrals' C calls (no assembly)."""
        a = self._a = form._cpp_object
        spaces = [c.function_space for c in a.coefficients]
        self._values = [c.x.array for c in a.coefficients]  # (kept alive: read by address)
        self._dofs = [np.ascontiguousarray(V.dofmap.map(), dtype=np.int32) for V in spaces]
        num_dofs = np.array([d.shape[1] for d in self._dofs], np.int32)
        bs = np.array([V.dofmap.bs for V in spaces], np.int32)
        V = a.function_spaces[0]
        self.bs = V.dofmap.bs
        self._lib = library(folder, self.bs)
        self._arguments = np.ascontiguousarray(V.dofmap.map(), dtype=np.int32)
        geometry = a.mesh.geometry
        self._x = np.ascontiguousarray(geometry.x, dtype=np.float64)
        self._x_dofs = np.ascontiguousarray(geometry.dofmaps[0], dtype=np.int32)
        m = self._arguments.shape[1] * self.bs
        # each thread's scratch on cache lines of its own (64 bytes; 8 doubles more apart)
        sizes = [
            -(-size // 8) * 8 + 8
            for size in (max(int(np.dot(num_dofs, bs)), 1), 3 * self._x_dofs.shape[1], m**a.rank)
        ]
        self._scratch = tuple(np.zeros(max(threads, 1) * size) for size in sizes)
        self._tables = (
            np.array([_address(v) for v in self._values], np.uintp),
            np.array([_address(d) for d in self._dofs], np.uintp),
            num_dofs,
            bs,
        )
        self._constants = _cpp.fem.pack_constants(a)
        self._form = _Form(
            len(spaces), *(_address(t) for t in self._tables), _address(self._constants),
            _address(self._x), _address(self._x_dofs), self._x_dofs.shape[1],
            _address(self._arguments), self._arguments.shape[1],
            *(_address(s) for s in self._scratch), *sizes,
        )  # fmt: skip
        # the integrals in DOLFINx's order (cells, then exterior facets): their data kept here
        self._entities: list[tuple[npt.NDArray[np.int32], int]] = []
        self._kept: list[Any] = []
        ordered = sorted(kernels, key=lambda k: k[0].value)
        self._integrals = (_Integral * len(ordered))()
        for g, (kind, index, pointer, active) in zip(self._integrals, ordered, strict=True):
            entities = np.ascontiguousarray(a.domains(kind, index), dtype=np.int32).reshape(-1)
            stride = _STRIDES[kind]
            self._entities.append((entities, stride))
            self._kept += [entities, active]
            g.kernel, g.active, g.n = pointer, _address(active), len(entities) // stride
            g.entities, g.stride = _address(entities), stride
            g.threads = max(1, min(threads, g.n // THREAD_CELLS[a.rank]))
            if g.threads > 1:
                self._share(g, entities[::stride])
        self._size = V.dofmap.index_map.size_local * self.bs  # (one process: no ghosts)
        self._pattern: tuple[Any, ...] | None = None
        self._conditions: tuple[int, ...] | None = None
        self._pointer = ctypes.c_void_p()

    def _share(self, g: _Integral, cells: npt.NDArray[np.int32]) -> None:
        """Which of ``g``'s blocks its threads share, and the entities that touch them."""
        dofs = self._arguments[cells].astype(np.int64)
        n = int(self._arguments.max()) + 1
        vector = _shared(dofs, g.threads)
        matrix = _shared(dofs[:, :, None] * n + dofs[:, None, :], g.threads)
        boundary = np.flatnonzero(vector.reshape(len(cells), -1).any(axis=1)).astype(np.int64)
        self._kept += [vector, matrix, boundary]
        g.vector_shared, g.matrix_shared = _address(vector), _address(matrix)
        g.num_boundary, g.boundary = len(boundary), _address(boundary)

    @classmethod
    def of(
        cls,
        form: Any,
        folder: Path | None = None,
        min_cells: int = MIN_CELLS,
        threads: int | None = None,
    ) -> CellAssembly | None:
        """The assembly of ``form``, or ``None`` where it does not apply (see the module).

        ``folder``: where the compiled ``cells.c`` is kept (default: the JIT cache,
        :func:`fenicsbeam.solver.cache_dir`); ``min_cells``: ``None`` for a mesh of fewer
        cells; ``threads``: the most threads an integral is shared between (default:
        :func:`fenicsbeam.clib.thread_count`), each with :data:`THREAD_CELLS` of its
        entities at least.
        """
        if not isinstance(form, dolfinx.fem.Form):
            return None
        a = form._cpp_object
        if a.mesh.comm.size > 1 or a.rank not in (1, 2) or not a.integral_types:
            return None
        if a.mesh.topology.index_map(a.mesh.topology.dim).size_local < min_cells:
            return None
        if not a.integral_types <= set(_STRIDES) or len(a.mesh.geometry.dofmaps) != 1:
            return None
        spaces = [*a.function_spaces, *(c.function_space for c in a.coefficients)]
        if any(V.mesh is not a.mesh or V.element.needs_dof_transformations for V in spaces):
            return None
        if a.rank == 2 and a.function_spaces[0] is not a.function_spaces[1]:
            return None
        kernels = _kernels(form)
        if kernels is None:
            return None
        if folder is None:
            from fenicsbeam.solver import cache_dir  # (here: the solver imports this module)

            folder = cache_dir()
        count = clib.thread_count() if threads is None else threads
        return cls(form, kernels, folder, min(count, MAX_THREADS))

    def _update_constants(self) -> None:
        """The constants' values now (a load factor changes between calls)."""
        self._constants = _cpp.fem.pack_constants(self._a)
        self._form.constants = _address(self._constants)

    def vector(self, b: PETSc.Vec) -> None:
        """``b`` = the form's vector (``b``: a vector of the arguments' space, one process)."""
        self._update_constants()
        petsc, vec, values = clib.petsc(), ctypes.c_void_p(b.handle), self._pointer
        clib.check(petsc.VecGetArray(vec, ctypes.byref(values)), "VecGetArray")
        try:
            self._lib.fb_vector(
                ctypes.byref(self._form), len(self._integrals), self._integrals, self._size,
                values,
            )  # fmt: skip
        finally:
            clib.check(petsc.VecRestoreArray(vec, ctypes.byref(values)), "VecRestoreArray")

    def matrix(self, A: PETSc.Mat, bcs: list[dolfinx.fem.DirichletBC]) -> bool:
        """``A`` = the form's matrix, with unit rows and columns on the conditions ``bcs``.

        ``A`` must be a serial BAIJ matrix of the arguments' block size whose pattern holds
        every block the form's integrals touch (blocks that they do not touch are zeros). If
        it is not, or does not (as before the matrix's first assembly), nothing is done and
        ``False`` returned.
        """
        info = A.getInfo()
        key = (A.handle, *A.getSize(), info["nz_allocated"], info["nz_used"])
        if key != self._pattern:
            if A.getType() != PETSc.Mat.Type.SEQBAIJ or A.getBlockSize() != self.bs:
                return False
            if not self._read_pattern(A):
                return False
            self._pattern = key
            self._conditions = None
        conditions = tuple(map(id, bcs))
        if conditions != self._conditions:
            self._mark(bcs)
            self._conditions = conditions
        self._update_constants()
        petsc, mat, values = clib.petsc(), ctypes.c_void_p(A.handle), self._pointer
        clib.check(petsc.MatSeqBAIJGetArray(mat, ctypes.byref(values)), "MatSeqBAIJGetArray")
        try:
            zero, diagonal = self._untouched, self._diagonal
            self._lib.fb_matrix(
                ctypes.byref(self._form), len(self._integrals), self._integrals,
                self._bc_address, len(zero), _address(zero), len(diagonal), _address(diagonal),
                values,
            )  # fmt: skip
        finally:
            restore = petsc.MatSeqBAIJRestoreArray(mat, ctypes.byref(values))
            clib.check(restore, "MatSeqBAIJRestoreArray")
        A.assemble()
        return True

    def _read_pattern(self, A: PETSc.Mat) -> bool:
        """Where each integral's element blocks lie in ``A``'s values, which come first.

        ``False``: ``A``'s pattern misses some.
        """
        ia, ja = A.getRowIJ(symmetric=False, compressed=True)
        n = len(ia) - 1
        rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(ia))
        self._keys = rows * n + ja  # (sorted: CSR rows, sorted columns)
        if not len(self._keys):  # (not assembled yet)
            return False
        positions = []
        for entities, stride in self._entities:
            dofs = self._arguments[entities[::stride]].astype(np.int64)
            wanted = (dofs[:, :, None] * n + dofs[:, None, :]).ravel()
            found = np.minimum(np.searchsorted(self._keys, wanted), len(self._keys) - 1)
            if not np.array_equal(self._keys[found], wanted):
                return False
            positions.append(found)
        every = np.concatenate([np.empty(0, np.int64), *positions])
        _, firsts = np.unique(every, return_index=True)
        is_first = np.zeros(len(every), np.uint8)
        is_first[firsts] = 1
        bs2 = self.bs**2
        self._targets = []  # (kept alive: read by address)
        start = 0
        for g, found in zip(self._integrals, positions, strict=True):
            at, first = found * bs2, is_first[start : start + len(found)].copy()
            self._targets += [at, first]
            g.at, g.first = _address(at), _address(first)
            start += len(found)
        touched = np.zeros(len(self._keys), bool)
        touched[every] = True
        self._untouched = np.flatnonzero(~touched).astype(np.int64) * bs2
        self._n = n
        return True

    def _mark(self, bcs: list[dolfinx.fem.DirichletBC]) -> None:
        """The conditions' dofs: marked for the C loop, and their diagonal entries in ``A``."""
        bs, n = self.bs, self._n
        dofs = [np.empty(0, np.int32)]
        for bc in bcs:
            indices, first_ghost = bc.dof_indices()
            dofs.append(indices[:first_ghost])
        constrained = np.unique(np.concatenate(dofs)).astype(np.int64)
        self._bc = np.zeros(n * bs, np.int8)
        self._bc[constrained] = 1
        self._bc_address = _address(self._bc) if len(constrained) else None
        node, r = constrained // bs, constrained % bs
        block = np.searchsorted(self._keys, node * n + node)
        self._diagonal = (block * bs**2 + r * bs + r).astype(np.int64)
