r"""Block LU of a single group's banded Newton matrix (serial BAIJ), a PETSc Python ``PC``.

A single group's Newton matrix (one beam, or beams that share no vertex, on one rank) is
block banded in DOLFINx's numbering of the nodes: a P1 beam's is block tridiagonal, of
8 x 8 node blocks in 3D. PETSc's block LU (``MatLUFactorNumeric_SeqBAIJ_N``) factorises it
with generic kernels for that block size: explicit LINPACK inverses of the diagonal blocks
and a BLAS call per 8 x 8 product, 15 ms of a 46 ms Newton iteration on 10 000 elements
(``benchmarks/bench_newton.py``). :class:`BandLU` computes the same factorisation, block
Gaussian elimination with partial pivoting inside each diagonal block and none across
blocks, row by row in the band:

.. math::

    A = (L + D)(I + W), \quad
    L_{kj} = A_{kj} - \sum_{i<j} L_{ki} W_{ij} \ (j < k), \quad
    D_k = A_{kk} - \sum_{i<k} L_{ki} W_{ik}, \quad
    W_{kj} = D_k^{-1} \Big(A_{kj} - \sum_{i<k} L_{ki} W_{ij}\Big) \ (j > k),

in C code whose block size is a constant (``band.c``, compiled once per block size into the
JIT cache and loaded with :mod:`ctypes`): each diagonal block is factorised, not inverted,
and the loops over a block unroll (GCC vectorises its copies and elimination steps, not the
block products or the triangular solves). The matrix is read in place from
PETSc's BAIJ arrays, and each block of the factor is written once. On 10 000 P1 elements
it takes 8 ms.

With two threads (:func:`fenicsbeam.clib.thread_count`) and at least :data:`THREAD_ROWS`
block rows, both ends are eliminated at once: the top half of the rows downwards and the
bottom half upwards, on a thread each, and the band's w rows between them last (``band.c``):
the block LU of the rows reordered, a different factor of the same matrix, whose
elimination also pivots only inside the diagonal blocks. The triangular solves split the
same way. On 10 000 P1 elements the LU then takes 6 ms instead of 8
(``benchmarks/bench_newton.py``, ``benchmarks/bench_threads.py``).

A P2 or P3 beam's nodes, in a band of 3 or 5 blocks in DOLFINx's numbering, are put in
PETSc's reverse Cuthill-McKee order, a band of 2 or 3 (:meth:`BandLU._reorder`). Many of
that band's blocks are zero and stay zero in the factor (an element's interior node couples
only with its own element's nodes): ``band.c`` flags the blocks that may be nonzero and
skips the products and solves of the others, a quarter of a P3 beam's factorisation.

It is the ``PC`` inside the FGMRES of the ``"band"`` linear solver (the ``"auto"`` choice
for single groups of at least :data:`BAND_NODES` nodes of P1 beams, and of
:data:`WIDE_BAND_NODES` nodes of 3D P2 and P3 ones with two threads), which recovers what
the LU without pivoting across blocks loses (EA/EI of 1e11). A zero or non-finite pivot, or
an entry that is not finite, fails the factorisation as PETSc's does (``PC`` failed reason
``FACTOR_NUMERIC_ZEROPIVOT``, the solve's output infinite), and the solver falls back on
MUMPS. A matrix whose band is wider than :data:`MAX_WIDTH` blocks (not a single group's),
even in reverse Cuthill-McKee order, is handed to PETSc's block LU.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path
from typing import Any

from petsc4py import PETSc

import numpy as np
import numpy.typing as npt

from fenicsbeam import clib

__all__ = [
    "BAND_NODES",
    "MAX_BLOCK",
    "MAX_WIDTH",
    "THREAD_ROWS",
    "WIDE_BAND_NODES",
    "BandLU",
    "bandwidth",
    "library",
]

#: The widest band (blocks on either side of the diagonal) factorised in the band; a
#: single beam of degree p has about p.
MAX_WIDTH = 8

#: The largest node block (3D: 8 unknowns per node).
MAX_BLOCK = 8

#: The fewest nodes of a single group of P1 beams on which the ``"auto"`` linear solver takes
#: the band's LU: a block tridiagonal matrix, whose band LU is as fast as PETSc's at 100
#: elements and faster from 300 on (0.24 against 0.34 ms at 300, 7.9 against 14.7 ms at
#: 10 000, one thread: ``benchmarks/bench_newton.py``).
BAND_NODES = 300

#: The same for a single 3D group of P2 or P3 beams (node blocks of 8), only with two
#: threads: in the nodes' reverse Cuthill-McKee order a band of 2 and 3 blocks (3 and 5 in
#: DOLFINx's), whose two-ended LU and solves, skipping the band's zero blocks, took 3.2
#: against PETSc's 4.6 ms at 1000 P2 elements (2001 nodes), 16.2 against 24.8 at 5000; 7.0
#: against 10.1 and 42.9 against 62.0 ms with P3 (``bench_newton.py --degree 2``, ``--degree
#: 3``). At 513 nodes (the P2 bend and helix of 256 elements, ``bench_work_precision.py``)
#: a Newton iteration took as long either way (2.80 and 2.96 against 2.77 and 2.93 ms).
#: Planar groups (blocks of 3 to 5) take PETSc's sparse block LU, the faster there, and so
#: does one thread (as fast: 45.3 against 45.5 ms per Newton iteration at 5000 P2 elements,
#: 107.4 against 104.6 at P3).
WIDE_BAND_NODES = 1000

#: The fewest block rows whose LU is split between two threads, and whose triangular solves
#: are: a thread is made and joined at each call (about 0.07 ms). On a 3D P1 beam's Newton
#: matrix (blocks of 8, ``benchmarks/bench_threads.py``), the factorisation took 0.183
#: instead of 0.245 ms at 301 rows, 5.75 instead of 8.10 ms at 10 001; the solves 0.621
#: instead of 0.552 ms at 3001 rows, 1.025 instead of 1.183 at 5001, 2.17 instead of 2.54
#: at 10 001 (threaded solves vary from run to run: "Threads in the cells' loop; both ends
#: of the band at once" in ``benchmarks/README.md``).
THREAD_ROWS = {"factor": 300, "solve": 4000}

_SOURCE = Path(__file__).with_name("band.c")
_INT64, _PTR = ctypes.c_int64, ctypes.c_void_p
_ZERO_PIVOT: Any = PETSc.PC.FailedReason.FACTOR_NUMERIC_ZEROPIVOT
_RCM: Any = PETSc.Mat.OrderingType.RCM


@functools.cache
def library(folder: Path, bs: int) -> ctypes.CDLL:
    """The compiled ``band.c`` of block size ``bs`` in ``folder`` (compiled there first if not).

    One library per block size (:func:`fenicsbeam.clib.build`), in about 0.6 s.
    """
    if not 1 <= bs <= MAX_BLOCK:
        raise ValueError(f"the band's LU takes blocks of 1 to {MAX_BLOCK} rows, not {bs}")
    target = clib.build(_SOURCE, folder, f"fenicsbeam_band{bs}", [f"BLOCK_SIZE={bs}"])
    lib = ctypes.CDLL(str(target))
    lib.band_factor.restype = _INT64
    lib.band_factor.argtypes = [_INT64] * 4 + [_PTR] * 8
    lib.band_solve.restype = None
    lib.band_solve.argtypes = [_INT64] * 4 + [_PTR] * 7
    return lib


def bandwidth(ia: npt.NDArray[np.integer], ja: npt.NDArray[np.integer]) -> int:
    """The largest distance of a nonzero block from the diagonal, in blocks (CSR ``ia, ja``)."""
    rows = np.repeat(np.arange(len(ia) - 1, dtype=np.int32), np.diff(ia))
    return int(np.abs(ja - rows).max(initial=0))


class BandLU:
    """PETSc Python ``PC`` context: the block LU of a serial BAIJ matrix in its band.

    The ``"band"`` linear solver makes it through PETSc's options (``pc_type = python``,
    ``pc_python_type = fenicsbeam.band.BandLU``).

    Args:
        folder: where the compiled ``band.c`` is kept (default: the JIT cache,
            :func:`fenicsbeam.solver.cache_dir`).
        threads: 1 for one end, more for both (default: :func:`fenicsbeam.clib.thread_count`).
    """

    def __init__(self, folder: Path | None = None, threads: int | None = None):
        """Nothing is compiled or allocated until the first set-up."""
        self.folder = folder
        self.threads = threads
        self._lib: ctypes.CDLL | None = None
        self._pattern: tuple[float, ...] | None = None
        self._fallback: PETSc.PC | None = None
        self._failed = False

    def setUp(self, pc: PETSc.PC) -> None:  # noqa: N802  (petsc4py's name)
        """Factorise the operator (its pattern is read at the first call, and when it changes)."""
        A, _ = pc.getOperators()
        key = (A.handle, *A.getSize(), A.getBlockSize(), A.getInfo()["nz_allocated"])
        if key != self._pattern:
            self._read_pattern(pc, A)
            self._pattern = key
        if self._fallback is not None:
            self._fallback.setOperators(A)
            self._fallback.setUp()
            return
        assert self._lib is not None
        petsc, mat, values = clib.petsc(), ctypes.c_void_p(A.handle), ctypes.byref(self._values)
        clib.check(petsc.MatSeqBAIJGetArray(mat, values), "MatSeqBAIJGetArray")
        try:
            zero = self._lib.band_factor(
                *self._shape, *self._pattern_arrays, self._values, *self._factor_arrays
            )
        finally:
            clib.check(petsc.MatSeqBAIJRestoreArray(mat, values), "MatSeqBAIJRestoreArray")
        self._failed = zero != 0
        if self._failed:
            pc.setFailedReason(_ZERO_PIVOT)

    def _read_pattern(self, pc: PETSc.PC, A: PETSc.Mat) -> None:
        ia, ja = A.getRowIJ(symmetric=False, compressed=True)
        self.bs = A.getBlockSize()
        self.n = len(ia) - 1
        self.width = bandwidth(ia, ja)
        # the band's row k is the matrix's block row perm[k] (None: the matrix's order)
        self.perm: npt.NDArray[np.int32] | None = None
        self.inv: npt.NDArray[np.int32] | None = None
        if self.width > 1 and A.getType() == PETSc.Mat.Type.SEQBAIJ:
            self._reorder(A, ia, ja)
        if A.getType() != PETSc.Mat.Type.SEQBAIJ or self.width > MAX_WIDTH or self.bs > MAX_BLOCK:
            self._fallback = PETSc.PC().create(pc.getComm())
            self._fallback.setType("lu")
            self._fallback.setFactorSolverType("petsc")
            self._fallback.setFactorOrdering("rcm")
            return
        self._fallback = None
        if self.folder is None:
            from fenicsbeam.solver import cache_dir  # (here: the solver imports this module)

            self.folder = cache_dir()
        self._lib = library(self.folder, self.bs)
        threads = clib.thread_count() if self.threads is None else self.threads
        # (n, w, the split, threads): the top rows to the split, the bottom from w rows on
        ends = threads > 1 and self.n >= THREAD_ROWS["factor"]
        split = (self.n - self.width) // 2 if ends else self.n
        self._shape = (self.n, self.width, split, threads)
        solves = threads if self.n >= THREAD_ROWS["solve"] else 1
        self._solve_shape = (self.n, self.width, split, solves)
        # kept alive here, passed by address
        self.ia = np.ascontiguousarray(ia, dtype=np.int32)
        self.ja = np.ascontiguousarray(ja, dtype=np.int32)
        self.F = np.empty(self.n * (2 * self.width + 1) * self.bs**2)
        self.pivots = np.empty(self.n * self.bs, dtype=np.int32)
        # which blocks of F may be nonzero (band.c: a band of one block has no zero blocks)
        self.nonzero = np.ones(self.n * (2 * self.width + 1) if self.width > 1 else 0, np.uint8)
        self.work = np.empty(self.n * self.bs if self.perm is not None else 0)
        perm = None if self.perm is None else self.perm.ctypes.data
        inv = None if self.inv is None else self.inv.ctypes.data
        self._pattern_arrays = (perm, inv, self.ia.ctypes.data, self.ja.ctypes.data)
        self._factor_arrays = (
            self.F.ctypes.data,
            self.pivots.ctypes.data,
            self.nonzero.ctypes.data,
        )
        self._solve_arrays = (perm, *self._factor_arrays)
        self._work = None if perm is None else self.work.ctypes.data
        self._values, self._b, self._x = ctypes.c_void_p(), ctypes.c_void_p(), ctypes.c_void_p()

    def _reorder(self, A: PETSc.Mat, ia: npt.NDArray[Any], ja: npt.NDArray[Any]) -> None:
        """The nodes in PETSc's reverse Cuthill-McKee order, if that narrows the band.

        DOLFINx numbers a P2 or P3 beam's nodes in a band of 3 or 5 blocks; along the beam
        they lie in a band of 2 or 3 (``MatGetOrdering`` of the block graph).
        """
        rows, _ = A.getOrdering(_RCM)
        perm = np.ascontiguousarray(rows.getIndices(), dtype=np.int32)
        rows.destroy()
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm), dtype=np.int32)
        each = np.repeat(np.arange(self.n), np.diff(ia))
        width = int(np.abs(inv[each] - inv[ja]).max(initial=0))
        if width < self.width:
            self.perm, self.inv, self.width = perm, inv, width

    def apply(self, pc: PETSc.PC, x: PETSc.Vec, y: PETSc.Vec) -> None:
        """``y = A^-1 x`` from the factorisation."""
        if self._fallback is not None:
            self._fallback.apply(x, y)
            return
        assert self._lib is not None
        if self._failed:  # (PETSc's PCApply of a failed factorisation)
            y.set(np.inf)
            return
        petsc, b, out = clib.petsc(), self._b, self._x
        vx, vy = ctypes.c_void_p(x.handle), ctypes.c_void_p(y.handle)
        clib.check(petsc.VecGetArrayRead(vx, ctypes.byref(b)), "VecGetArrayRead")
        clib.check(petsc.VecGetArrayWrite(vy, ctypes.byref(out)), "VecGetArrayWrite")
        self._lib.band_solve(*self._solve_shape, *self._solve_arrays, b, out, self._work)
        clib.check(petsc.VecRestoreArrayWrite(vy, ctypes.byref(out)), "VecRestoreArrayWrite")
        clib.check(petsc.VecRestoreArrayRead(vx, ctypes.byref(b)), "VecRestoreArrayRead")

    def view(self, pc: PETSc.PC, viewer: PETSc.Viewer) -> None:
        """What ``-ksp_view`` prints of it."""
        if self._pattern is None:
            viewer.printfASCII("  the band's block LU (not set up)\n")
        elif self._fallback is not None:
            viewer.printfASCII(f"  the band's block LU: {self.width} blocks wide, PETSc's LU\n")
        else:
            n, _, split, _ = self._shape
            ends = f", both ends at once (split at row {split})" if split < n else ""
            ends += ", the nodes in reverse Cuthill-McKee order" if self.perm is not None else ""
            viewer.printfASCII(
                f"  the band's block LU: {self.n} block rows of {self.bs}, a band of "
                f"{self.width} blocks on either side{ends}\n"
            )

    def reset(self, pc: PETSc.PC) -> None:
        """Forget the pattern and the factor."""
        self._pattern = None
        if self._fallback is not None:
            self._fallback.destroy()
            self._fallback = None
