r"""Crisfield's cylindrical arc-length continuation: limit points, snap-through, snap-back.

The residual is affine in the load factor, :math:`F(x, \lambda) = F(x, 0) - \lambda P(x)`
(every load is scaled by :math:`\lambda`; moments, whose work turns with the rotation, make
:math:`P` depend on :math:`x`; with forces alone it is assembled once).
With :math:`\lambda` an unknown, each step adds the constraint

.. math::

    \|\Delta x\|_W^2 = \Delta s^2,

on the increment :math:`\Delta x` since the last converged state, in a scaled norm:
displacements divided by the longest beam length, quaternion components as they are (both
are about the rotation angle), multipliers left out (Crisfield 1981, "A fast
incremental/iterative solution procedure that handles snap-through"). Each Newton
correction solves :math:`J a = -F` and :math:`J b = P` with one factorisation and takes
:math:`\delta x = a + \delta\lambda\, b` with :math:`\delta\lambda` the root of the
constraint's quadratic that turns the increment least. A negative discriminant falls back to
Ramm's normal-plane correction; a step that fails is halved. The predictor follows the
tangent :math:`J^{-1} P`, its sign set by the previous increment, so it turns at limit
points. When the path passes :math:`\lambda = 1`, a load-controlled Newton solve from the
interpolated state lands on the full load exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from petsc4py import PETSc

import dolfinx.fem.petsc

if TYPE_CHECKING:
    from fenicsbeam.solver import LoadStep, Solver, SolveReport

__all__ = ["ArcLength"]


class ArcLength:
    """Arc-length continuation on a :class:`~fenicsbeam.solver.Solver`'s problem.

    Args:
        solver: provides the compiled forms, matrix, vectors, KSP and tolerances.
    """

    def __init__(self, solver: Solver):
        """Work vectors and the norm's weights (collective)."""
        self.solver = solver
        nlp = solver._nlp
        self.x: PETSc.Vec = nlp.x
        self.F: PETSc.Vec = nlp.b
        self.A: PETSc.Mat = nlp.A
        self.P = self.x.duplicate()
        self.a = self.x.duplicate()
        self.t = self.x.duplicate()
        self.dx = self.x.duplicate()  # increment of the step
        self._tmp = self.x.duplicate()
        self.weights = self._weights()
        # Forces alone (no moment, whose work turns with the rotation in 3D) on the model's
        # own forms: the loads' work is linear in the displacements, so P does not depend on
        # x and is assembled once, at the start (one residual per iteration, not two)
        loads = solver.problem.scene.loads
        self._fixed_load = solver._model_forms and not any(any(ld.moment) for ld in loads)
        self._has_load = False

    def _weights(self) -> PETSc.Vec:
        """1 / L on displacements, 1 on rotation components, 0 on multipliers."""
        problem = self.solver.problem
        length = max(c.length for c in problem.beam_mesh.curves)
        w = self.x.duplicate()
        values = w.getArray()
        values[:] = 0.0
        size, displacement, rotation = problem.node_layout
        offset = 0
        for f in problem.unknowns[: len(problem.groups)]:
            V = f.function_space
            n = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
            block = values[offset : offset + n].reshape(-1, size)
            block[:, displacement] = 1.0 / length
            block[:, rotation] = 1.0
            offset += n
        w.setArray(values)  # type: ignore[arg-type]
        return w

    def dot(self, u: PETSc.Vec, v: PETSc.Vec) -> float:
        """The weighted inner product (collective)."""
        self._tmp.pointwiseMult(u, self.weights)
        self._tmp.pointwiseMult(self._tmp, self.weights)
        value: Any = self._tmp.dot(v)
        return float(value)

    # -- assembly at (x, load factor) ------------------------------------------------------
    def _residual(self, load_factor: float) -> float:
        """F(x, lambda) into ``self.F`` and P(x) into ``self.P``; returns |F|.

        (P once, at the first call, when it does not depend on x.)
        """
        problem, snes = self.solver.problem, self.solver.snes
        if not self._has_load:
            problem.set_load_factor(load_factor + 1.0)
            snes.computeFunction(self.x, self.P)
        problem.set_load_factor(load_factor)
        snes.computeFunction(self.x, self.F)
        if not self._has_load:
            self.P.aypx(-1.0, self.F)  # P = F(x, lambda) - F(x, lambda + 1)
            self._has_load = self._fixed_load
        return _norm(self.F)

    def _factor(self) -> PETSc.KSP:
        """Assemble J(x, lambda) (lambda as last set) and return the KSP to solve with it."""
        snes = self.solver.snes
        snes.computeJacobian(self.x, self.A, self.A)
        ksp = snes.getKSP()
        ksp.setOperators(self.A, self.A)
        return ksp

    @staticmethod
    def _solved(ksp: PETSc.KSP, rhs: PETSc.Vec, out: PETSc.Vec) -> bool:
        ksp.solve(rhs, out)
        return int(ksp.getConvergedReason()) > 0  # type: ignore[call-overload]

    # -- one step ----------------------------------------------------------------------------
    def _tangent(self, load_factor: float) -> bool:
        """The tangent t = J^-1 P at the current state into ``self.t``."""
        self._residual(load_factor)
        return self._solved(self._factor(), self.P, self.t)

    def _step(
        self, load_factor: float, ds: float, previous: PETSc.Vec | None
    ) -> tuple[bool, int, float, float, str]:
        """One arc of length ``ds`` from the state in ``self.x``.

        The predictor follows the tangent, in the direction of the ``previous`` increment
        (positive load increment on the first step).

        Returns:
            converged, Newton iterations, new load factor, residual norm, reason.
        """
        solver = self.solver
        opts = solver.problem.scene.solver
        if not self._tangent(load_factor):
            return False, 0, load_factor, math.nan, "linear solve of the tangent failed"
        sign = 1.0 if previous is None else math.copysign(1.0, self.dot(self.t, previous))
        dlam = sign * ds / math.sqrt(max(self.dot(self.t, self.t), 1e-300))
        self.dx.set(0.0)
        self.dx.axpy(dlam, self.t)
        self.x.axpy(1.0, self.dx)
        lam = load_factor + dlam
        test = solver.convergence_test()
        fnorm, step = math.nan, 0.0
        for it in range(opts.max_iterations + 1):
            fnorm = self._residual(lam)
            reason = test(solver.snes, it, (_norm(self.x), step, fnorm))
            if reason > 0:
                return True, it, lam, fnorm, "converged"
            if reason < 0:
                return False, it, lam, fnorm, _reason(reason)
            ksp = self._factor()
            self.F.scale(-1.0)
            if not (self._solved(ksp, self.F, self.a) and self._solved(ksp, self.P, self.t)):
                return False, it, lam, fnorm, "linear solve failed"
            dl = self._correction(ds)
            if not math.isfinite(dl):
                return False, it, lam, fnorm, "no load correction (tangent normal to the arc)"
            self.a.axpy(dl, self.t)  # the correction a + dl b
            step = _norm(self.a)
            self.x.axpy(1.0, self.a)
            self.dx.axpy(1.0, self.a)
            lam += dl
        return False, opts.max_iterations, lam, fnorm, "DIVERGED_MAX_IT"

    def _correction(self, ds: float) -> float:
        """The load-factor correction that keeps ||dx + a + dl b||_W = ds (b in ``self.t``)."""
        a, b, dx = self.a, self.t, self.dx
        self._tmp.waxpy(1.0, dx, a)  # u = dx + a
        u = self._tmp.copy()
        c1 = self.dot(b, b)
        c2 = 2.0 * self.dot(b, u)
        c3 = self.dot(u, u) - ds * ds
        disc = c2 * c2 - 4.0 * c1 * c3
        if c1 <= 0.0 or disc < 0.0:  # Ramm's normal plane through the current increment
            u.destroy()
            normal = self.dot(dx, b)
            # (no correction along a tangent normal to the increment: the step then fails)
            return -self.dot(dx, a) / normal if normal != 0.0 else math.nan
        root = math.sqrt(disc)
        roots = ((-c2 + root) / (2 * c1), (-c2 - root) / (2 * c1))
        # the root whose increment turns least from the current one
        turn = [self.dot(u, dx) + r * self.dot(b, dx) for r in roots]
        u.destroy()
        return roots[0] if turn[0] >= turn[1] else roots[1]

    # -- the path ----------------------------------------------------------------------------
    def solve(
        self, report: SolveReport, on_step: Callable[[LoadStep], None] | None = None
    ) -> None:
        """Trace the path from the current state until the load factor reaches 1.

        Fills ``report`` like the load-controlled path; on failure the unknowns hold the last
        converged state and ``report.message`` says where and why.
        """
        from fenicsbeam.solver import LoadStep

        opts = self.solver.problem.scene.solver
        dolfinx.fem.petsc.assign(self.solver._nlp.u, self.x)
        if not self._tangent(0.0):
            report.message = "arc length: the tangent at the start could not be solved"
            return
        # the first arc: the tangent displacement of one load increment, 1 / steps
        ds0 = math.sqrt(self.dot(self.t, self.t)) / opts.steps
        if not ds0 > 0.0:
            report.message = "arc length: the loads do not move the structure (zero tangent)"
            return
        ds, lam = ds0, 0.0
        last = self.x.copy()
        previous: PETSc.Vec | None = None
        cuts, why, fnorm = 0, "", math.nan
        while len(report.steps) < opts.max_steps:
            last.copy(self.x)
            ok, its, new_lam, fnorm, why = self._step(lam, ds, previous)
            if ok and lam < 1.0 <= new_lam:  # passed the full load: land on it
                ok = self._land(last, lam, new_lam, report, its, on_step)
                if ok:
                    break
                why = "the load-controlled solve at the full load failed"
            if not ok:
                report.failed_iterations += its
                cuts += 1
                if cuts > opts.max_cuts:
                    break
                ds /= 2.0
                continue
            previous = self.dx.copy() if previous is None else previous
            self.dx.copy(previous)
            lam = new_lam
            self.x.copy(last)
            self._finish_step(LoadStep(lam, its, fnorm), report, on_step)
            cuts = 0
            # aim at 6 iterations per step (tight tolerances); at most 25 first arcs
            ds = min(25.0 * ds0, ds * min(2.0, max(0.5, math.sqrt(6.0 / max(its, 1)))))
        else:
            why = f"{opts.max_steps} arc-length steps without reaching the full load"
        if report.load_factor != 1.0:
            last.copy(self.x)
            self._restore()
            self.solver.problem.set_load_factor(lam)
            report.message = (
                f"arc length stopped at load factor {lam:.6g} after {len(report.steps)} "
                f"steps: {why}, residual {fnorm:.3e}"
            )
        last.destroy()
        if previous is not None:
            previous.destroy()

    def _restore(self) -> None:
        """Copy ``self.x`` into the unknowns."""
        insert: Any = PETSc.InsertMode.INSERT
        forward: Any = PETSc.ScatterMode.FORWARD
        self.x.ghostUpdate(addv=insert, mode=forward)
        unknowns: Any = self.solver._nlp.u
        dolfinx.fem.petsc.assign(self.x, unknowns)  # type: ignore[arg-type]
        self.solver.problem.sync()

    def _finish_step(
        self,
        step: LoadStep,
        report: SolveReport,
        on_step: Callable[[LoadStep], None] | None,
    ) -> None:
        self._restore()
        self.solver.problem.set_load_factor(step.load_factor)
        step = self.solver.after_step(step, report)
        if on_step is not None:
            on_step(step)

    def _land(
        self,
        last: PETSc.Vec,
        lam: float,
        new_lam: float,
        report: SolveReport,
        its: int,
        on_step: Callable[[LoadStep], None] | None,
    ) -> bool:
        """Load-controlled solve at the full load from the interpolated state."""
        from fenicsbeam.solver import LoadStep

        ratio = (1.0 - lam) / (new_lam - lam)
        self.x.axpby(1.0 - ratio, ratio, last)  # x = last + ratio (x - last)
        self._restore()
        ok, more, residual, _ = self.solver._try(1.0)
        if not ok:
            report.failed_iterations += more
            return False
        dolfinx.fem.petsc.assign(self.solver._nlp.u, self.x)
        self._finish_step(LoadStep(1.0, its + more, residual), report, on_step)
        return True


def _norm(v: PETSc.Vec) -> float:
    value: Any = v.norm()
    return float(value)


def _reason(code: int) -> str:
    from fenicsbeam.solver import _REASONS

    return _REASONS.get(code, str(code))
