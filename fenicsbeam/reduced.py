r"""Newton on nodal angles for forms written on nodal unit quaternions (PETSc SNES).

The planar ``"half-angle"`` problem (:mod:`fenicsbeam.planar`) has three unknowns per node,
:math:`x = (u_1, u_2, \theta)`, but its forms are the 3D discretisation restricted to the
plane: they are written on :math:`y = (u_1, u_2, c, s)`, the interpolated quaternion
:math:`(c, s\,n)`, whose nodal values are the unit pair :math:`y_i = \phi(x_i) =
(u_{1i}, u_{2i}, \cos\tfrac{\theta_i}{2}, \sin\tfrac{\theta_i}{2})`. The 3D problem holds
:math:`|q_i| = 1` by a multiplier; here the map :math:`\phi` holds it exactly, so the discrete
equilibria are the same and there is no gauge.

With :math:`R_y` and :math:`J_y` the residual and Newton matrix of the forms in :math:`y`,
node by node :math:`T_i = \partial\phi/\partial x_i` (identity on u, :math:`\tfrac12(-s, c)`
from :math:`\theta` to :math:`(c, s)`), the chain rule gives

.. math:: R_x = T^T R_y, \qquad J_x = T^T J_y T + D, \qquad
          D_{\theta_i\theta_i} = \frac{\partial^2\phi}{\partial\theta_i^2}\cdot R_{y,i}
          = -\tfrac14 (c_i, s_i)\cdot (R_{c,i}, R_{s,i}),

assembled as PETSc's :math:`P^T A P` (``MatPtAP``, symbolic product once) with :math:`P` the
sparse matrix of the :math:`T_i` (one entry per row of :math:`y`). Joint multipliers are
unknowns of both (identity rows). A Dirichlet condition on :math:`x` zeroes its column of
:math:`P` and puts 1 on the diagonal of :math:`D`, so the matrix needs no row elimination.
:class:`ReducedNonlinearProblem` has the attributes of
:class:`dolfinx.fem.petsc.NonlinearProblem` that :class:`~fenicsbeam.solver.Solver` uses.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from typing import Any

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import numpy.typing as npt

from fenicsbeam.problem import StressPredictor

__all__ = ["HalfAnglePredictor", "ReducedNonlinearProblem", "half_angle_nodes"]

_INSERT: Any = PETSc.InsertMode.INSERT
_ADD: Any = PETSc.InsertMode.ADD
_FORWARD: Any = PETSc.ScatterMode.FORWARD
_REVERSE: Any = PETSc.ScatterMode.REVERSE


def half_angle_nodes(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> None:
    """Nodal map y = phi(x): (u1, u2, theta) rows into (u1, u2, cos theta/2, sin theta/2) rows."""
    xs, ys = x.reshape(-1, 3), y.reshape(-1, 4)
    ys[:, :2] = xs[:, :2]
    half = 0.5 * xs[:, 2]
    np.cos(half, out=ys[:, 2])
    np.sin(half, out=ys[:, 3])


class HalfAnglePredictor(StressPredictor):
    r"""The ``"mip"`` tangent's last iterate and step, for forms on nodal quaternions.

    As :class:`~fenicsbeam.problem.StressPredictor`, with the iterates held in the nodal
    angles ``x``: ``previous`` is :math:`\phi(x_k)` and ``step`` the linearised increment
    :math:`T(x_k)(x - x_k)`, the increment of the mixed (Hellinger-Reissner) Newton in
    :math:`x`. (The secant :math:`\phi(x) - \phi(x_k)` differs from it by a radial
    :math:`O(\Delta\theta^2)` that the stiff axial and shear strains amplify: Newton then
    diverges on the elastica.)

    Args:
        nodal: the (3,) functions of the nodal angles, one per group.
        unknowns: the (4,) functions the forms are written on.
    """

    def __init__(self, nodal: list[dolfinx.fem.Function], unknowns: list[dolfinx.fem.Function]):
        super().__init__(unknowns)
        self.nodal = nodal
        self._anchor = [f.x.array.copy() for f in nodal]
        self._last = [a.copy() for a in self._anchor]

    def anchor(self) -> None:
        """The current state is the one to linearise about (a converged one)."""
        for a, last, f in zip(self._anchor, self._last, self.nodal, strict=True):
            a[:] = f.x.array
            last[:] = f.x.array

    def advance(self) -> None:
        """Before a Newton matrix at the current state: move the last iterate on."""
        for x, previous, step, last in zip(
            self.nodal, self.previous, self.step, self._last, strict=True
        ):
            half_angle_nodes(last, previous.x.array)  # type: ignore[arg-type]
            d = (x.x.array - last).reshape(-1, 3)
            s = step.x.array.reshape(-1, 4)
            half = 0.5 * last.reshape(-1, 3)[:, 2]
            s[:, :2] = d[:, :2]
            s[:, 2] = -0.5 * np.sin(half) * d[:, 2]
            s[:, 3] = 0.5 * np.cos(half) * d[:, 2]
            last[:] = x.x.array


def _global_indices(functions: Sequence[dolfinx.fem.Function], kind: str | None) -> list[Any]:
    """Global row of every owned entry of each function in the PETSc vector of ``kind``."""
    spaces = [f.function_space for f in functions]
    v = dolfinx.fem.petsc.create_vector(spaces if kind else spaces[0], kind=kind)
    lo, hi = v.getOwnershipRange()
    v.array_w[:] = np.arange(lo, hi, dtype=np.float64)
    copies = [dolfinx.fem.Function(V) for V in spaces]
    dolfinx.fem.petsc.assign(v, copies if kind else copies[0])  # type: ignore[arg-type]
    v.destroy()
    out = []
    for f in copies:
        owned = f.function_space.dofmap.index_map.size_local * f.function_space.dofmap.index_map_bs
        out.append(np.rint(f.x.array[:owned]).astype(PETSc.IntType))
    return out


class ReducedNonlinearProblem:
    """SNES on the nodal angles ``x`` of forms written on the nodal quaternions ``y``.

    Args:
        F: compiled residual forms in ``y`` (one per block, or one form).
        J: compiled Newton matrix blocks in ``y`` (or one form).
        x: the unknowns Newton solves for, per block.
        y: the functions the forms are written on, per block: a (4,) function for a (3,)
            ``x`` (the half-angle map), the same function otherwise (multipliers).
        bcs: Dirichlet conditions on ``x``'s spaces (homogeneous); the list may be changed
            in place between solves.
        sync: sets every ``y`` from ``x`` (after ``x`` changed).
        before_jacobian: called at the state of each Newton matrix, after ``sync``.
        F_tangent: compiled forms (as ``F``) whose nodal values give the map's term D of
            the Newton matrix; ``None``: ``F`` itself (the exact Jacobian). The ``"mip"``
            tangent passes the residual with its predicted stresses.
        kind: ``"mpi"`` for blocks, ``None`` for one form.
        petsc_options_prefix, petsc_options: as for ``NonlinearProblem``.
    """

    def __init__(
        self,
        F: Any,
        J: Any,
        x: list[dolfinx.fem.Function],
        y: list[dolfinx.fem.Function],
        *,
        bcs: list[dolfinx.fem.DirichletBC],
        sync: Callable[[], None],
        before_jacobian: Callable[[], None],
        kind: str | None,
        F_tangent: Any = None,
        petsc_options_prefix: str,
        petsc_options: dict[str, Any],
    ):
        """Vectors, matrices, the map's sparsity and the SNES (collective)."""
        self._F, self._J, self._kind, self._F_tangent = F, J, kind, F_tangent
        self._u, self._y, self._bcs = x, y, bcs
        self._sync, self._before_jacobian = sync, before_jacobian
        self._mapped = [a is not b for a, b in zip(x, y, strict=True)]
        for a, b in zip(x, y, strict=True):
            if a is not b and a.function_space.dofmap.index_map.size_local != (
                b.function_space.dofmap.index_map.size_local
            ):
                raise ValueError("the angle and quaternion spaces must share their nodes")
        spaces_x = [f.function_space for f in x]
        spaces_y = [f.function_space for f in y]
        single = kind is None
        self._x = dolfinx.fem.petsc.create_vector(spaces_x[0] if single else spaces_x, kind=kind)
        self._b = dolfinx.fem.petsc.create_vector(spaces_x[0] if single else spaces_x, kind=kind)
        self._by = dolfinx.fem.petsc.create_vector(spaces_y[0] if single else spaces_y, kind=kind)
        self._blocks = self._x.getAttr("_blocks")
        self._blocks_y = self._by.getAttr("_blocks")
        self._Ay = dolfinx.fem.petsc.create_matrix(J, kind=kind)
        dolfinx.fem.petsc.assemble_matrix(self._Ay, J)  # type: ignore[arg-type]
        self._Ay.assemble()  # (every entry of the pattern set, for the symbolic product)
        self._rows_x = _global_indices(x, kind)
        self._rows_y = _global_indices(y, kind)
        self._define_map()
        self._A = self._Ay.ptap(self._P)
        self._diagonal = self._x.duplicate()
        self._cache: tuple[Any, float] | None = None
        self.load_factor: Callable[[], float] = lambda: 0.0

        self._snes = PETSc.SNES().create(self._A.getComm())
        # closures on a weak reference, not bound methods: the SNES must not keep this alive
        me = weakref.ref(self)

        def residual(snes: PETSc.SNES, x: PETSc.Vec, b: PETSc.Vec) -> None:
            problem = me()
            assert problem is not None
            problem._residual(snes, x, b)

        def jacobian(snes: PETSc.SNES, x: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
            problem = me()
            assert problem is not None
            problem._jacobian(snes, x, A, P)

        self._snes.setFunction(residual, self._b)
        self._snes.setJacobian(jacobian, self._A, self._A)
        self._snes.setOptionsPrefix(petsc_options_prefix)
        opts: Any = PETSc.Options()
        opts.prefixPush(petsc_options_prefix)
        for k, v in petsc_options.items():
            opts[k] = v
        self._snes.setFromOptions()
        for k in petsc_options:
            del opts[k]
        opts.prefixPop()

    # -- the map ---------------------------------------------------------------------------
    def _define_map(self) -> None:
        """P: one entry per owned row of y, in the column of the x entry it depends on."""
        rows, cols = [], []
        for mapped, ry, rx in zip(self._mapped, self._rows_y, self._rows_x, strict=True):
            if mapped:  # (u1, u2, c, s) <- (u1, u2, theta, theta)
                nodes = len(rx) // 3
                rx3 = rx.reshape(nodes, 3)
                rows.append(ry)
                cols.append(rx3[:, [0, 1, 2, 2]].ravel())
            else:
                rows.append(ry)
                cols.append(rx)
        self._coo_rows = np.concatenate(rows).astype(PETSc.IntType)
        self._coo_cols = np.concatenate(cols).astype(PETSc.IntType)
        comm = self._x.getComm()
        P: Any = PETSc.Mat().create(comm)
        P.setSizes(((self._by.getLocalSize(), None), (self._x.getLocalSize(), None)))
        P.setType(PETSc.Mat.Type.AIJ)
        P.setPreallocationCOO(self._coo_rows, self._coo_cols)
        self._P = P
        P.setValuesCOO(np.ones(len(self._coo_rows)))  # the symbolic product sees every entry
        # where the angle-dependent entries of P are, per mapped block: (c rows, s rows)
        offsets = np.cumsum([0, *(len(ry) for ry in self._rows_y)])
        self._c_entries = [
            np.arange(o + 2, e, 4) for o, e in zip(offsets, offsets[1:], strict=False)
        ]
        self._lo = self._x.getOwnershipRange()[0]
        self._bc_key: tuple[int, ...] | None = None
        self._half: list[npt.NDArray[np.float64]] = []

    def _constraints(self) -> None:
        """The constrained entries of x (again only when the list of conditions changed)."""
        key = tuple(id(bc) for bc in self._bcs)
        if key == self._bc_key:
            return
        self._bc_key = key
        mask = np.zeros(self._x.getLocalSize(), dtype=bool)
        for u, rx in zip(self._u, self._rows_x, strict=True):
            V = u.function_space._cpp_object
            for bc in self._bcs:
                if V.contains(bc.function_space):
                    dofs, owned = bc.dof_indices()
                    mask[rx[dofs[:owned]] - self._lo] = True
        self._bc_mask_x = mask
        self._P_zero = mask[self._coo_cols - self._lo]
        spaces = [u.function_space._cpp_object for u in self._u]
        self._bcs_blocks: Any = (
            dolfinx.fem.bcs_by_block(spaces, self._bcs) if self._kind else list(self._bcs)
        )

    def _update_map(self) -> None:
        """Values of P at the current angles; columns of constrained x entries are zero."""
        self._constraints()
        values = np.ones(len(self._coo_rows))
        self._half = []
        for mapped, u, ry, c in zip(
            self._mapped, self._u, self._rows_y, self._c_entries, strict=True
        ):
            if mapped:
                half = 0.5 * u.x.array[2 : len(ry) // 4 * 3 : 3]
                values[c] = -0.5 * np.sin(half)
                values[c + 1] = 0.5 * np.cos(half)
                self._half.append(half)
        values[self._P_zero] = 0.0
        self._P.setValuesCOO(values)  # type: ignore[arg-type]

    # -- SNES callbacks --------------------------------------------------------------------
    def _state(self, x: PETSc.Vec) -> None:
        """Unknowns, forms' functions and the map P at ``x``."""
        x.ghostUpdate(addv=_INSERT, mode=_FORWARD)
        dolfinx.fem.petsc.assign(x, self._u if self._kind else self._u[0])  # type: ignore[arg-type]
        self._sync()
        self._update_map()

    def _assemble_y(self, forms: Any = None) -> None:
        """R_y (or ``forms``) at the current state into ``self._by`` (owned entries summed)."""
        by = self._by
        with by.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(by, self._F if forms is None else forms)  # type: ignore[arg-type]
        by.ghostUpdate(addv=_ADD, mode=_REVERSE)

    def _residual(self, snes: PETSc.SNES, x: PETSc.Vec, b: PETSc.Vec) -> None:
        """R_x = P^T R_y; x - g on the constrained entries."""
        self._state(x)
        self._assemble_y()
        self._P.multTranspose(self._by, b)
        self._cache = (x.array_r.copy(), self.load_factor())
        if self._kind:
            b.setAttr("_blocks", self._blocks)
        dolfinx.fem.petsc.set_bc(b, self._bcs_blocks, x0=x, alpha=-1.0)  # x - g

    def _jacobian(self, snes: PETSc.SNES, x: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
        """J_x = P^T J_y P + D."""
        self._state(x)
        self._before_jacobian()
        if self._F_tangent is not None:
            self._assemble_y(self._F_tangent)
            self._cache = None
        else:  # R_y: the last residual's when it was assembled at this state
            cached = self._cache
            same = (
                cached is not None
                and cached[1] == self.load_factor()
                and np.array_equal(cached[0], x.array_r)
            )
            comm = x.getComm().tompi4py()
            if not comm.allreduce(same, op=MPI.LAND):
                self._assemble_y()
        Ay = self._Ay
        Ay.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(Ay, self._J)  # type: ignore[arg-type]
        Ay.assemble()
        Ay.ptap(self._P, result=A)
        d = np.zeros(self._diagonal.getLocalSize())
        r_y = self._by.array_r
        half = iter(self._half)
        for mapped, rx, c in zip(self._mapped, self._rows_x, self._c_entries, strict=True):
            if mapped:
                h = next(half)  # c and s rows of y are the c entries of P and the next ones
                d[rx[2::3] - self._lo] = -0.25 * (np.cos(h) * r_y[c] + np.sin(h) * r_y[c + 1])
        d[self._bc_mask_x] = 1.0
        self._diagonal.array_w[:] = d
        A.setDiagonal(self._diagonal, addv=_ADD)
        A.assemble()

    # -- the NonlinearProblem interface ------------------------------------------------------
    def solve(self) -> list[dolfinx.fem.Function]:
        """Newton from the current unknowns; they hold its last iterate."""
        dolfinx.fem.petsc.assign(self._u if self._kind else self._u[0], self._x)  # type: ignore[arg-type]
        self._snes.solve(None, self._x)
        self._state(self._x)
        return self._u

    @property
    def solver(self) -> PETSc.SNES:
        """The SNES."""
        return self._snes

    @property
    def A(self) -> PETSc.Mat:
        """Newton matrix in x."""
        return self._A

    @property
    def b(self) -> PETSc.Vec:
        """Residual in x."""
        return self._b

    @property
    def x(self) -> PETSc.Vec:
        """Solution vector."""
        return self._x

    @property
    def u(self) -> Any:
        """The unknown functions (one function for a single block)."""
        return self._u if self._kind else self._u[0]

    def __del__(self) -> None:
        """Destroy the PETSc objects made here."""
        for obj in ("_snes", "_A", "_Ay", "_P", "_b", "_by", "_x", "_diagonal"):
            if hasattr(self, obj):
                getattr(self, obj).destroy()
