r"""The residual and Newton-matrix callbacks of the SNES (PETSc only).

They assemble what DOLFINx's ``assemble_residual`` and ``assemble_jacobian``
(``dolfinx.fem.petsc``) assemble, for one form or a block of forms (``kind="mpi"``), with two
differences that matter on the small and medium problems, where those callbacks' Python is
most of a Newton iteration:

* what does not change between calls is made once: the blocks' index sets and the list of
  blocks with a diagonal, and the Dirichlet conditions by block (made again when the list
  of conditions changes, as the end stops change it);
* the residual is lifted, :math:`b \mathrel{-}= J\,(g - x)` on the constrained columns, only
  when the iterate violates a condition, :math:`x_i \ne g_i` for a constrained :math:`i`
  (checked every call): after the first Newton step of a solve it satisfies them all, and
  the lifting, an assembly of every block of the matrix, is zero.

The vectors and matrices are those of DOLFINx to the last bit (``tests/unit/test_assembly.py``).
On the report's two-beam chain (54 unknowns, 9 blocks) a residual takes 0.11 ms instead of
0.30 ms and a Newton matrix 0.27 ms instead of 0.45 ms.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from petsc4py import PETSc

import dolfinx.fem
import dolfinx.fem.petsc
from dolfinx import cpp as _cpp

__all__ = ["Callbacks"]

_INSERT: Any = PETSc.InsertMode.INSERT
_ADD: Any = PETSc.InsertMode.ADD
_FORWARD: Any = PETSc.ScatterMode.FORWARD
_REVERSE: Any = PETSc.ScatterMode.REVERSE
_FLUSH: Any = PETSc.Mat.AssemblyType.FLUSH
_INF: Any = PETSc.NormType.NORM_INFINITY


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
        self._scratch: PETSc.Vec | None = None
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

    def install(self, snes: PETSc.SNES) -> None:
        """Make these the residual and Newton-matrix callbacks of ``snes`` (same vectors)."""
        function: Any = snes.getFunction()
        matrices: Any = snes.getJacobian()
        b, (A, P) = function[0], matrices[:2]
        snes.setFunction(self.residual, b)
        snes.setJacobian(self.jacobian, A, P)

    # -- the conditions ----------------------------------------------------------------------
    def _conditions(self) -> None:
        """The conditions by block and in C++, again when the list changed."""
        key = tuple(id(bc) for bc in self.bcs)
        if key == self._key:
            return
        self._key = key
        self._cpp_bcs = [bc._cpp_object for bc in self.bcs]
        if self._blocked:
            by_block = dolfinx.fem.petsc._bcs_by_block
            self._bcs0 = by_block(self._rows, self.bcs)
            self._bcs1 = by_block(self._cols, self.bcs)

    def _violated(self, x: PETSc.Vec, b: PETSc.Vec) -> bool:
        """Whether ``x`` misses a condition's value (collective)."""
        if not self.bcs:
            return False
        if self._scratch is None:
            self._scratch = b.duplicate()
        scratch = self._scratch
        if self._blocks is not None:
            scratch.setAttr("_blocks", self._blocks)
        with scratch.localForm() as local:
            local.set(0.0)
        if self._blocked:
            dolfinx.fem.petsc.set_bc(scratch, self._bcs0, x0=x, alpha=-1.0)
        else:
            dolfinx.fem.petsc.set_bc(scratch, self.bcs, x0=x, alpha=-1.0)
        norm: Any = scratch.norm(_INF)
        return bool(norm > 0.0)

    def _assign(self, x: PETSc.Vec) -> None:
        x.ghostUpdate(addv=_INSERT, mode=_FORWARD)
        dolfinx.fem.petsc.assign(x, self.u)  # type: ignore[arg-type]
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
        with b.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, self.F)  # type: ignore[arg-type]
        lift = self._violated(x, b)
        if self._blocked:
            if lift:
                lift_blocks: Any = dolfinx.fem.petsc.apply_lifting
                lift_blocks(b, self.J, bcs=self._bcs1, x0=x, alpha=-1.0)
            b.ghostUpdate(addv=_ADD, mode=_REVERSE)
            dolfinx.fem.petsc.set_bc(b, self._bcs0, x0=x, alpha=-1.0)
        else:
            if lift:
                dolfinx.fem.petsc.apply_lifting(b, [self.J], bcs=[self.bcs], x0=[x], alpha=-1.0)
            b.ghostUpdate(addv=_ADD, mode=_REVERSE)
            dolfinx.fem.petsc.set_bc(b, self.bcs, x0=x, alpha=-1.0)
        b.ghostUpdate(addv=_INSERT, mode=_FORWARD)

    def jacobian(self, snes: PETSc.SNES, x: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
        """``A`` = the Newton matrix at ``x``, with unit rows and columns on the conditions.

        ``P`` is ``A``: the solver has no separate preconditioning matrix.
        """
        self._assign(x)
        if self._before_matrix is not None:
            self._before_matrix()
        self._conditions()
        bcs = self._cpp_bcs
        A.zeroEntries()
        if not self._blocked:
            a = self.J._cpp_object
            pack = _cpp.fem.pack_constants(a), _cpp.fem.pack_coefficients(a)
            _cpp.fem.petsc.assemble_matrix(A, a, *pack, bcs)
            if self.J.function_spaces[0] is self.J.function_spaces[1]:
                A.assemble(_FLUSH)
                _cpp.fem.petsc.insert_diagonal(A, self.J.function_spaces[0], bcs, 1.0)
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

    def __del__(self) -> None:
        """Destroy the PETSc vector made here."""
        if getattr(self, "_scratch", None) is not None:
            self._scratch.destroy()  # type: ignore[union-attr]
