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
          = -\tfrac14 (c_i, s_i)\cdot (R_{c,i}, R_{s,i}).

:mod:`fenicsbeam.nodal` applies :math:`T` element by element inside the kernels, so DOLFINx
assembles :math:`R_x` and :math:`T^T J_y T` on x's spaces; :class:`HalfAngleNewton` keeps
:math:`y` in step with :math:`x` in the SNES callbacks and adds :math:`D` (a vector
assembled in y). :class:`HalfAnglePredictor` is the ``"mip"`` tangent's predictor in x.
"""

from __future__ import annotations

import weakref
from typing import Any

from petsc4py import PETSc

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import numpy.typing as npt

from fenicsbeam.assembly import VectorAssembly
from fenicsbeam.problem import StressPredictor

__all__ = ["HalfAngleNewton", "HalfAnglePredictor", "half_angle_nodes"]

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
        self._track(nodal)  # the iterates are held in x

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


class HalfAngleNewton:
    r"""The callbacks of a SNES on x whose forms are the element-level chain rule.

    :mod:`fenicsbeam.nodal` gives :math:`R_x` and :math:`T^T J_y T`; the SNES callbacks
    (:class:`fenicsbeam.assembly.Callbacks`) set :math:`y = \phi(x)` (``sync``) after each
    assignment of x and move the ``"mip"`` predictor before each Newton matrix; this adds
    after each Newton matrix the diagonal
    :math:`D_{\theta_i\theta_i} = -\tfrac14 (c_i, s_i)\cdot(R_c, R_s)_i` from the vector
    ``F_D`` in y (the residual, or with ``"mip"`` the residual of the predicted stresses).

    Args:
        snes: the SNES of a ``NonlinearProblem`` on ``x``, its callbacks installed.
        x, y: Newton's and the forms' functions, per block.
        F_D: compiled forms in y giving D (one per block, or one form).
        bcs: the Dirichlet conditions on x (a list that may change in place).
        kind: ``"mpi"`` for blocks, ``None`` for one block.
    """

    def __init__(
        self,
        snes: PETSc.SNES,
        x: list[dolfinx.fem.Function],
        y: list[dolfinx.fem.Function],
        F_D: Any,
        *,
        bcs: list[dolfinx.fem.DirichletBC],
        kind: str | None,
    ):
        """Wrap the SNES's Newton-matrix callback (collective)."""
        self._x, self._bcs = x, bcs
        spaces = [f.function_space for f in y]
        self._by = dolfinx.fem.petsc.create_vector(spaces if kind else spaces[0], kind=kind)
        self._assemble_D = VectorAssembly(F_D, self._by.getAttr("_blocks") if kind else None)
        self._mapped = [a is not b for a, b in zip(x, y, strict=True)]
        owned = [
            f.function_space.dofmap.index_map.size_local * f.function_space.dofmap.index_map_bs
            for f in x
        ]
        owned_y = [
            f.function_space.dofmap.index_map.size_local * f.function_space.dofmap.index_map_bs
            for f in y
        ]
        self._offsets = np.cumsum([0, *owned])
        self._offsets_y = np.cumsum([0, *owned_y])
        self._bc_key: tuple[int, ...] | None = None
        me = weakref.ref(self)
        matrices: Any = snes.getJacobian()
        A, P, (jacobian, j_args, j_kwargs) = matrices

        # a closure on a weak reference: the SNES must not keep this alive
        def matrix(snes: PETSc.SNES, state: PETSc.Vec, J: PETSc.Mat, Pm: PETSc.Mat) -> None:
            jacobian(snes, state, J, Pm, *j_args, **j_kwargs)
            newton = me()
            assert newton is not None
            newton._add_diagonal(J)

        snes.setJacobian(matrix, A, P)

    def _constrained(self) -> npt.NDArray[np.bool_]:
        """Owned x entries under a Dirichlet condition (recomputed when the list changes)."""
        key = tuple(id(bc) for bc in self._bcs)
        if key != self._bc_key:
            self._bc_key = key
            mask = np.zeros(self._offsets[-1], dtype=bool)
            for k, u in enumerate(self._x):
                V = u.function_space._cpp_object
                for bc in self._bcs:
                    if V.contains(bc.function_space):
                        dofs, first_ghost = bc.dof_indices()
                        mask[self._offsets[k] + dofs[:first_ghost]] = True
            self._mask = mask
        return self._mask

    def _add_diagonal(self, J: PETSc.Mat) -> None:
        """J += D at the current state (after the chain-rule matrix is assembled)."""
        by = self._by
        self._assemble_D(by)
        by.ghostUpdate(addv=_ADD, mode=_REVERSE)
        r = by.array_r
        if getattr(self, "_d", None) is None:
            self._d = J.createVecLeft()
            self._values = np.zeros(self._offsets[-1])
            # per mapped block: its angles (owned), its rows of D, its (c, s) rows of r
            self._angles = [
                (u.x.array[2 : self._offsets[k + 1] - self._offsets[k] : 3],
                 slice(self._offsets[k] + 2, self._offsets[k + 1], 3),
                 slice(self._offsets_y[k] + 2, self._offsets_y[k + 1], 4),
                 slice(self._offsets_y[k] + 3, self._offsets_y[k + 1], 4))
                for k, (mapped, u) in enumerate(zip(self._mapped, self._x, strict=True))
                if mapped
            ]  # fmt: skip
        values = self._values
        values[:] = 0.0
        for theta, rows, c, s in self._angles:
            half = 0.5 * theta
            values[rows] = -0.25 * (np.cos(half) * r[c] + np.sin(half) * r[s])
        values[self._constrained()] = 0.0  # (rows of 1 there)
        self._d.array_w[:] = values
        J.setDiagonal(self._d, addv=_ADD)

    def __del__(self) -> None:
        """Destroy the PETSc vectors made here."""
        for name in ("_by", "_d"):
            v = getattr(self, name, None)
            if v is not None:
                v.destroy()
