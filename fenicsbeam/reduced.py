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

__all__ = ["HalfAngleNewton", "HalfAnglePredictor", "NodalMap"]

_INSERT: Any = PETSc.InsertMode.INSERT
_ADD: Any = PETSc.InsertMode.ADD
_FORWARD: Any = PETSc.ScatterMode.FORWARD
_REVERSE: Any = PETSc.ScatterMode.REVERSE


class NodalMap:
    """The nodal map y = phi(x) between two arrays, on their column views made once.

    ``x`` holds (u1, u2, theta) rows, ``y`` (u1, u2, c, s) rows, as many (``y`` may have
    more: those rows are left alone); a call sets y's rows from x's, c and s the cosine
    and sine of theta / 2. Called at every
    assignment of Newton's iterate, where the views and the scratch array, made at each
    call, were most of its time.
    """

    def __init__(self, x: npt.NDArray[Any], y: npt.NDArray[Any]):
        xs, ys = x.reshape(-1, 3), y.reshape(-1, 4)[: x.size // 3]
        self.u, self.theta = xs[:, :2], xs[:, 2]
        self.yu, self.c, self.s = ys[:, :2], ys[:, 2], ys[:, 3]
        self.half = np.empty(len(xs))

    def __call__(self) -> None:
        """Set y to phi(x)."""
        self.yu[...] = self.u
        np.multiply(self.theta, 0.5, out=self.half)
        np.cos(self.half, out=self.c)
        np.sin(self.half, out=self.s)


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
        # per group: x, the last iterate, previous = phi(last), and the step's columns
        self._views = []
        for x, previous, step, last in zip(
            self.nodal, self.previous, self.step, self._last, strict=True
        ):
            s = step.x.array.reshape(-1, 4)
            phi = NodalMap(last, previous.x.array)
            self._views.append((x.x.array, last, phi, s[:, :2], s[:, 2], s[:, 3]))

    def advance(self) -> None:
        """Before a Newton matrix at the current state: move the last iterate on."""
        for x, last, phi, su, sc, ss in self._views:
            phi()  # previous = phi(last): its (c, s) are cos and sin of last's half-angles
            xs, ls = x.reshape(-1, 3), last.reshape(-1, 3)
            np.subtract(xs[:, :2], ls[:, :2], out=su)
            np.subtract(xs[:, 2], ls[:, 2], out=sc)  # the angle's step d theta, then
            np.multiply(phi.c, sc, out=ss)  # T's (-s/2, c/2) d theta
            ss *= 0.5
            np.multiply(phi.s, sc, out=sc)
            sc *= -0.5
            last[:] = x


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
        self._x, self._y, self._bcs = x, y, bcs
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
        r = by.getArray(readonly=True)
        if getattr(self, "_d", None) is None:
            self._d = J.createVecLeft()
            self._values = np.zeros(self._offsets[-1])
            self._scratch = np.zeros(self._offsets[-1])
            # per mapped block: its rows of D (views of the values), the (c, s) of its owned
            # nodes (y = phi(x): the current state's, set at every assignment of x) and
            # their rows in r
            self._angles = []
            for k, (mapped, w) in enumerate(zip(self._mapped, self._y, strict=True)):
                if mapped:
                    begin, end = self._offsets[k] + 2, self._offsets[k + 1]
                    first, last = self._offsets_y[k], self._offsets_y[k + 1]
                    ys = w.x.array.reshape(-1, 4)[: (last - first) // 4]
                    self._angles.append((
                        self._values[begin:end:3], self._scratch[begin:end:3], ys[:, 2],
                        ys[:, 3], slice(first + 2, last, 4), slice(first + 3, last, 4),
                    ))  # fmt: skip
        for rows, scratch, c, s, rc, rs in self._angles:
            np.multiply(c, r[rc], out=rows)
            np.multiply(s, r[rs], out=scratch)
            rows += scratch
            rows *= -0.25
        self._values[self._constrained()] = 0.0  # (rows of 1 there)
        self._d.array_w[:] = self._values
        J.setDiagonal(self._d, addv=_ADD)

    def __del__(self) -> None:
        """Destroy the PETSc vectors made here."""
        for name in ("_by", "_d"):
            v = getattr(self, name, None)
            if v is not None:
                v.destroy()
