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

:mod:`fenicsbeam.nodal` applies :math:`T` element by element inside the kernels, and adds
:math:`D` there too (linear in :math:`R_y`: a sum of element terms), so DOLFINx assembles
:math:`R_x` and :math:`J_x` on x's spaces. The SNES callbacks
(:class:`fenicsbeam.assembly.Callbacks`) keep :math:`y` in step with :math:`x` (a
:class:`NodalMap` after each assignment); :class:`HalfAnglePredictor` is the ``"mip"``
tangent's predictor in x (with it, :math:`D` is read from the residual of the predicted
stresses).
"""

from __future__ import annotations

from typing import Any

import dolfinx.fem
import numpy as np
import numpy.typing as npt

from fenicsbeam.problem import StressPredictor

__all__ = ["HalfAnglePredictor", "NodalMap"]


class NodalMap:
    """The nodal map y = phi(x) between two arrays, on their column views made once.

    ``x`` holds (u1, u2, theta) rows, ``y`` (u1, u2, c, s) rows, as many (``y`` may have
    more: those rows are left alone); a call sets y's rows from x's, c and s the cosine
    and sine of theta / 2. It runs at every assignment of Newton's iterate, where making
    the views and the scratch array at each call was most of its time.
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
