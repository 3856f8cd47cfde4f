r"""Stability of an equilibrium: the inertia of the constrained tangent stiffness.

The Newton matrix of a :class:`~fenicsbeam.problem.BeamProblem` is a saddle-point (KKT)
matrix

.. math::

    J = \begin{pmatrix} H & C^T \\ C & 0 \end{pmatrix},

with :math:`H` the second variation of the potential and :math:`C` the gradients of the
``m`` active constraints (the gauge :math:`|q| = 1` at every free node, the joints'
kinematic conditions). When :math:`C` has full rank, Sylvester's law of inertia gives
:math:`n_-(J) = n_-(Z^T H Z) + m`, with :math:`Z` a basis of the constraints' null space
(Gould, 1985): the number of unstable modes of the equilibrium is the number of negative
pivots of an :math:`LDL^T` factorisation of :math:`J`, minus ``m``. Dirichlet rows are
identity rows (one positive eigenvalue each) and do not count.

The count is exact for conservative loads (symmetric :math:`J`: forces, distributed forces,
springs, planar moments). For 3D dead or follower moments the tangent is not symmetric and
the count refers to its upper triangle: treat it as an indicator there.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem.petsc
import numpy as np
import numpy.typing as npt

from fenicsbeam.problem import BeamProblem

if TYPE_CHECKING:
    from fenicsbeam.solver import LoadStep, Solver

__all__ = [
    "CriticalPoint",
    "Inertia",
    "active_constraints",
    "critical_load",
    "free_motions",
    "stability_events",
]


def active_constraints(problem: BeamProblem) -> int:
    """Number of active equality constraints of ``problem`` (collective).

    See :meth:`~fenicsbeam.problem.BeamProblem.active_constraints`; a planar problem
    counts its own.
    """
    return problem.active_constraints()


class Inertia:
    """Counts negative eigenvalues of Newton matrices with MUMPS' :math:`LDL^T`.

    Args:
        comm: communicator of the matrices.
    """

    def __init__(self, comm: MPI.Comm):
        """Create the factorisation's KSP (collective)."""
        self.ksp = PETSc.KSP().create(comm)  # type: ignore[arg-type]
        self.ksp.setType("preonly")
        pc = self.ksp.getPC()
        pc.setType("cholesky")
        pc.setFactorSolverType("mumps")
        self._matrix: PETSc.Mat | None = None
        self._configured = False
        #: null pivots of the last factorisation (MUMPS ICNTL(24))
        self.null_pivots = 0

    def negative_eigenvalues(self, A: PETSc.Mat) -> int:
        """Number of negative eigenvalues of the assembled matrix ``A`` (collective).

        ``A`` is copied (into AIJ, which MUMPS' symmetric factorisation reads), so the
        Newton solver's matrix and its factorisation are left as they are.
        """
        if self._matrix is None:  # (convert without a target would convert A in place)
            self._matrix = PETSc.Mat()
            A.convert(PETSc.Mat.Type.AIJ, self._matrix)
            symmetric: Any = PETSc.Mat.Option.SYMMETRIC
            self._matrix.setOption(symmetric, True)
        elif A.getType() in (PETSc.Mat.Type.SEQAIJ, PETSc.Mat.Type.MPIAIJ):
            same: Any = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
            A.copy(self._matrix, same)
        else:
            A.convert(PETSc.Mat.Type.AIJ, self._matrix)
        self.ksp.setOperators(self._matrix)
        pc = self.ksp.getPC()
        if not self._configured:  # ICNTL(13) = 1: no ScaLAPACK root: exact inertia in parallel
            pc.setFactorSetUpSolverType()
            factor = pc.getFactorMatrix()
            factor.setMumpsIcntl(13, 1)
            factor.setMumpsIcntl(24, 1)  # null pivots counted, not failed on
            self._configured = True
        pc.setUp()
        negative, zero, _ = pc.getFactorMatrix().getInertia()
        self.null_pivots = int(zero)
        return int(negative)

    def destroy(self) -> None:
        """Free the PETSc objects."""
        self.ksp.destroy()
        if self._matrix is not None:
            self._matrix.destroy()


@dataclass(frozen=True)
class CriticalPoint:
    """The first loss of stability on a load path.

    Attributes:
        load_factor: where the number of unstable modes first rises (bisected).
        bracket: the load factors (stable, unstable) that bound it.
        modes: unstable modes (negative eigenvalues) before and after.
        kind: ``"bifurcation"`` (an equilibrium with more unstable modes was found above
            the bracket: the path goes on through the singular tangent) or
            ``"limit point"`` (none was: Newton fails at every load above the bracket).
    """

    load_factor: float
    bracket: tuple[float, float]
    modes: tuple[int, int]
    kind: str


def critical_load(solver: Solver, *, rtol: float = 1e-8) -> CriticalPoint | None:
    """First critical point on the load-controlled path, by bisection on the inertia.

    Follows the scene's load steps, counting unstable modes at each converged step; between
    the last stable step and the first step with more unstable modes (or the first load
    that cannot be reached: a limit point) the critical load factor is bisected until the
    bracket is below ``rtol`` relative, each midpoint solved from the stable side. Works
    for nonlinear pre-buckling paths. Collective.

    Args:
        solver: a solver whose scene asks for ``stability`` and uses the load path.
        rtol: relative width of the final bracket.

    Returns:
        The critical point, or ``None`` when the full load is reached with no change.
    """
    from fenicsbeam.solver import _State

    opts = solver.problem.scene.solver
    if solver.inertia is None or opts.path != "load":
        raise ValueError("solver: critical_load needs stability = true and path = 'load'")
    problem = solver.problem
    state = _State(problem)
    saved: list[tuple[float, int, npt.NDArray[np.float64]]] = [
        (0.0, solver.stability(), state.get())
    ]

    def keep(step: LoadStep) -> None:
        assert step.negative_eigenvalues is not None
        saved.append((step.load_factor, step.negative_eigenvalues, state.get()))

    # Each solve starts next to its answer, if it has one: one that needs more than 12
    # Newton iterations is taken as a load beyond a limit point.
    test: Any = solver.convergence_test(max_iterations=min(12, opts.max_iterations))
    solver.snes.setConvergenceTest(test)
    try:
        report = solver.solve(keep)
        for first, second in itertools.pairwise(saved):
            if second[1] > first[1]:
                (lo, before, x_lo), (hi, after, _) = first, second
                kind = "bifurcation"
                break
        else:
            if report.converged:
                return None
            # the full load cannot be reached: a limit point lies between the last step and 1
            (lo, before, x_lo), hi = saved[-1], 1.0
            after, kind = before + 1, "limit point"
        while hi - lo > rtol * abs(hi):
            mid = 0.5 * (lo + hi)
            state.set(x_lo)
            problem.predictor.anchor()
            ok, *_ = solver._try(mid)
            count = solver.stability() if ok else None
            if count == before:
                lo, x_lo = mid, state.get()
            elif count is None:
                # no equilibrium found: past a limit point, or Newton stalled next to the
                # singular tangent of a bifurcation already seen above (the kind stays)
                hi = mid
            else:  # an equilibrium with more unstable modes: past a bifurcation
                hi, after, kind = mid, count, "bifurcation"
    finally:
        test = solver.convergence_test()
        solver.snes.setConvergenceTest(test)
    state.set(x_lo)
    problem.set_load_factor(lo)
    return CriticalPoint(0.5 * (lo + hi), (lo, hi), (before, after), kind)


def stability_events(initial: int, steps: Sequence[LoadStep]) -> list[str]:
    """Where the number of unstable modes changes along a path, and what kind of point.

    A change between two converged steps is a limit point when the load factor turns back
    next to it (the load factors of the two steps before and the one after are not
    monotonic), otherwise a bifurcation point (the path goes on through it).

    Args:
        initial: unstable modes in the unloaded state.
        steps: the converged steps, each with ``negative_eigenvalues``.
    """
    factors = [0.0] + [s.load_factor for s in steps]
    counts = [initial] + [s.negative_eigenvalues for s in steps]
    events = []
    for n in range(1, len(factors)):
        if counts[n] == counts[n - 1] or counts[n] is None or counts[n - 1] is None:
            continue
        window = factors[max(0, n - 2) : n + 2]
        rises = [b > a for a, b in itertools.pairwise(window)]
        change = f"{counts[n - 1]} -> {counts[n]} unstable modes"
        if len(set(rises)) > 1:
            extreme = max(window) if rises[0] else min(window)
            events.append(f"limit point near load factor {extreme:.6g}: {change}")
        else:
            events.append(
                f"bifurcation between load factors {factors[n - 1]:.6g} and "
                f"{factors[n]:.6g}: {change}"
            )
    return events


def free_motions(solver: Solver) -> list[str]:
    """The spring-less pivots and joints that move freely: a mechanism's free dofs.

    A pivot or joint motion without a spring costs no energy in the unloaded reference
    configuration, so the structure's softest motion there (the null vector of the tangent
    at zero load, found by inverse iteration on a slightly shifted matrix) moves exactly
    the free ones. Read as a small motion, it names the pivots and joints that turn or
    slide along it (empty when none does: no mechanism). Used to explain a solve that found
    no equilibrium. Collective; the unknowns and the load factor are restored.
    """
    from fenicsbeam.solver import _State

    problem = solver.problem
    state = _State(problem)
    saved, saved_factor = state.get(), problem.current_load_factor
    nlp = solver._nlp
    x, A = nlp.x, nlp.A
    ksp: PETSc.KSP | None = None
    try:
        state.set(np.concatenate(problem.reference_unknowns()))
        problem.set_load_factor(0.0)
        dolfinx.fem.petsc.assign(nlp.u, x)
        problem.predictor.anchor()  # the exact tangent
        solver.snes.computeJacobian(x, A, A)
        before = _mechanism_readings(problem)
        if not before:
            return []
        # inverse iteration on A + sigma I: the answer is dominated by the null vector
        M = A.convert(PETSc.Mat.Type.AIJ, PETSc.Mat())
        diagonal = M.getDiagonal()
        infinity: Any = PETSc.NormType.INFINITY
        sigma = 1e-9 * float(diagonal.norm(infinity))  # type: ignore[arg-type]
        M.shift(sigma)
        ksp = PETSc.KSP().create(M.getComm())
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
        ksp.setOperators(M)
        v, b = M.createVecRight(), M.createVecRight()
        b.setRandom()
        for _ in range(2):
            ksp.solve(b, v)
            v.normalize()
            v.copy(b)
        # a small motion along v: the largest rotation-quaternion change about 1e-6
        weights = _quaternion_mask(problem, v)
        weights.pointwiseMult(weights, v)
        largest = float(weights.norm(infinity))  # type: ignore[arg-type]
        if largest == 0:
            largest = float(v.norm(infinity))  # type: ignore[arg-type]
        scale = 1e-6 / largest
        x0 = x.duplicate()
        dolfinx.fem.petsc.assign(nlp.u, x0)
        x0.axpy(scale, v)
        insert: Any = PETSc.InsertMode.INSERT
        forward: Any = PETSc.ScatterMode.FORWARD
        x0.ghostUpdate(addv=insert, mode=forward)
        unknowns: Any = nlp.u
        dolfinx.fem.petsc.assign(x0, unknowns)  # type: ignore[arg-type]
        problem.sync()
        after = _mechanism_readings(problem)
        for obj in (M, diagonal, v, b, x0, weights):
            obj.destroy()
        return [name for name in before if _moved(before[name], after[name], scale)]
    finally:
        if ksp is not None:
            ksp.destroy()
        state.set(saved)
        problem.set_load_factor(saved_factor)


def _quaternion_mask(problem: BeamProblem, like: PETSc.Vec) -> PETSc.Vec:
    """1 on the rotation-quaternion entries of the unknown vector, 0 elsewhere."""
    mask = like.duplicate()
    values = np.zeros(mask.getLocalSize())
    size, _, rotation = problem.node_layout
    offset = 0
    for f in problem.unknowns[: len(problem.groups)]:
        V = f.function_space
        n = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        values[offset : offset + n].reshape(-1, size)[:, rotation] = 1.0
        offset += n
    mask.setArray(values)  # type: ignore[arg-type]
    return mask


def _mechanism_readings(problem: BeamProblem) -> dict[str, npt.NDArray[np.float64]]:
    """Frame at each spring-less pivot, angle or slide of each spring-less joint motion.

    Only those can be free: clamps, rigid joints and springs resist every motion.
    Collective.
    """
    readings: dict[str, npt.NDArray[np.float64]] = {}
    for s in problem.scene.supports:
        if s.kind == "pivot" and s.stiffness == 0.0:
            axis = np.asarray(s.axis if s.axis is not None else (0.0, 0.0, 1.0), dtype=float)
            _, frame = problem.end_state(s.beam, s.at)
            name = f"the pivot at the {s.at} of beam {s.beam!r} (rotation about {_vector(axis)})"
            readings[name] = np.concatenate([axis, frame.ravel()])
    for j in problem.scene.joints:
        turns = (j.kind in ("revolute", "spherical") and j.stiffness == 0.0) or (
            j.kind == "cylindrical" and j.rotational_stiffness == 0.0
        )
        slides = (j.kind == "prismatic" and j.stiffness == 0.0) or (
            j.kind == "cylindrical" and j.axial_stiffness == 0.0
        )
        if turns or slides:
            state = problem.joint_state(j.name)
            if turns:
                readings[f"{j.kind} joint {j.name!r} (rotation)"] = np.array([state.angle])
            if slides:
                readings[f"{j.kind} joint {j.name!r} (slide)"] = np.array([state.slide])
    return readings


def _moved(
    before: npt.NDArray[np.float64], after: npt.NDArray[np.float64], scale: float
) -> bool:
    """Whether a reading changed at the order of the probing motion's size."""
    if before.size == 1:  # a joint's angle or slide
        return bool(abs(after[0] - before[0]) > 1e-3 * scale)
    axis, f0, f1 = before[:3], before[3:].reshape(3, 3), after[3:].reshape(3, 3)
    relative = f1 @ f0.T
    spin = 0.5 * np.array(
        [relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0],
         relative[1, 0] - relative[0, 1]]
    )  # fmt: skip
    return bool(abs(spin @ axis) > 1e-3 * scale)


def _vector(v: npt.NDArray[np.float64]) -> str:
    return "(" + ", ".join(f"{c:g}" for c in v) + ")"
