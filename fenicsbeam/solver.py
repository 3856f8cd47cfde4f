"""PETSc SNES Newton on the exact Jacobian, with load stepping and automatic step cutting.

The solver owns its options prefix; nothing is left in the global PETSc options database.
A failed solve keeps the last converged load step in the unknowns and says why.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import os
import time
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem
import dolfinx.fem.petsc
import numpy as np
import numpy.typing as npt

from fenicsbeam import band, clib, nodal, recipe
from fenicsbeam import jit as jit_forms
from fenicsbeam.arclength import ArcLength
from fenicsbeam.assembly import Callbacks, create_matrix
from fenicsbeam.joints import KINDS
from fenicsbeam.problem import BeamProblem
from fenicsbeam.scene import Scene, SceneError
from fenicsbeam.stability import Inertia, active_constraints, free_motions, stability_events

__all__ = [
    "LoadStep", "SolveReport", "Solver", "discretise", "jit_options", "set_up", "solve",
    "vector_flags",
]  # fmt: skip

_counter = itertools.count()

_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int)}
_REASONS[PETSc.SNES.ConvergedReason.DIVERGED_DTOL] = "DIVERGED_DTOL (the residual grew 100-fold)"


def cache_dir() -> Path:
    """JIT cache folder: ``$FENICSBEAM_CACHE_DIR``, else ``$XDG_CACHE_HOME/fenicsbeam``."""
    if "FENICSBEAM_CACHE_DIR" in os.environ:
        return Path(os.environ["FENICSBEAM_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "fenicsbeam"


def vector_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> list[str]:
    """``-mavx2 -mfma`` where the processor has both (its flags in ``cpuinfo``), else none.

    An x86-64 processor without them (or another processor, or a system without
    ``/proc/cpuinfo``) gets the compiler's default instruction set. The flags are part of
    the JIT cache's keys: a cache shared by machines with and without them keeps a module of
    each.
    """
    try:
        text = cpuinfo.read_text(errors="replace")
    except OSError:
        return []
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return ["-mavx2", "-mfma"] if {"avx2", "fma"} <= set(value.split()) else []
    return []


#: C flags of the form kernels. Reassociation (``-funsafe-math-optimizations``, which keeps
#: NaN and infinity semantics) lets GCC share and vectorise the long sums of products of the
#: Jacobian: the 3D beam's kernel runs 2x faster; results change at round-off level only.
#: With it, ``-O1`` kernels are as fast as ``-O2`` ones and compile in 35 % less time
#: (``benchmarks/bench_newton.py``; a cold start of the report's chain: 8.2 s against 11.5 s).
#: One region for the register allocator and no guessed branch probabilities take another
#: 8-11 % off the C compiler's time on the large kernels of chains, at the same kernel
#: speed (``benchmarks/bench_cold.py``, ``bench_scenes.py``, ``bench_newton.py``).
#: AVX2 and fused multiply-adds where the processor has them (:func:`vector_flags`) take
#: 8-10 % off the 3D beam's Newton matrix and 15 % off its residual.
KERNEL_FLAGS = [
    "-O1", "-g0", "-funsafe-math-optimizations", "-fno-math-errno", "-fira-region=one",
    "-fno-guess-branch-probability", *vector_flags(),
]  # fmt: skip

#: The largest turn of a node in one Newton step where the loads swing a spring far (rad):
#: see :meth:`Solver._limit_turns`.
MAX_TURN = 0.75


def jit_options() -> dict[str, Any]:
    """CFFI JIT options: cache folder, lock timeout (long enough for a cold compile), flags.

    The flags are :data:`KERNEL_FLAGS`.
    """
    return {
        "cache_dir": str(cache_dir()),
        "timeout": 600,
        "cffi_extra_compile_args": KERNEL_FLAGS,
    }


@dataclass(frozen=True)
class LoadStep:
    """One converged load increment.

    Attributes:
        load_factor: the load factor reached.
        iterations: Newton iterations it took (predictor retries included).
        residual: the final residual norm.
        negative_eigenvalues: unstable modes of the equilibrium (``None`` unless the
            scene asks for ``stability``); see :mod:`fenicsbeam.stability`.
    """

    load_factor: float
    iterations: int
    residual: float
    negative_eigenvalues: int | None = None


@dataclass
class SolveReport:
    """What a solve did.

    Attributes:
        converged: the full load (factor 1) was reached.
        load_factor: the last converged load factor.
        steps: converged load increments, in order.
        message: why a solve stopped short (empty when converged).
        failed_iterations: Newton iterations spent on attempts that were discarded.
        timings: seconds spent in ``compile``, ``setup`` and ``solve``.
        events: stability changes between converged steps (with ``stability``): a limit
            point where the load factor turns back, a bifurcation where it does not.
    """

    converged: bool
    load_factor: float
    steps: list[LoadStep] = field(default_factory=list)
    message: str = ""
    failed_iterations: int = 0
    timings: dict[str, float] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)

    @property
    def newton_iterations(self) -> int:
        """Newton iterations summed over the converged steps."""
        return sum(s.iterations for s in self.steps)


class Solver:
    """Newton-Raphson (SNES ``newtonls``, full steps) with LU on a :class:`BeamProblem`.

    Args:
        problem: the discretised scene; its extra energies must be added before this.
        petsc_options: options overriding the defaults, without prefix.
    """

    def __init__(self, problem: BeamProblem, *, petsc_options: dict[str, Any] | None = None):
        """Compile the forms and create the SNES (collective)."""
        self.problem = problem
        # the forms are the model's own (no energy added, none read or replaced before)
        self._model_forms = not problem._own_forms()
        opts = problem.scene.solver
        t0 = time.perf_counter()
        jit = jit_options()
        maps = problem.entity_maps
        comm = problem.beam_mesh.comm
        unknowns: Any = problem.unknowns
        self.linear_solver = self._linear_solver(problem)  # (its SceneError: before compiling)
        clib.thread_count()  # (a bad $FENICSBEAM_THREADS: its ValueError here, not in a PC)
        # a single block: plain forms, block-sparse (node blocks)
        kind: str | None = "baij" if len(unknowns) == 1 else "mpi"
        if kind == "baij":
            unknowns = unknowns[0]
        # a problem of a structure set up before: its forms from the recipe, without UFL
        key = recipe.key(problem, jit)
        found = recipe.find(key, comm)
        if found is not None and recipe.mode() != "check":
            self.F, self.J, self._chain_rule = found.forms(problem, maps, cache_dir())
            symmetric_tangent = found.symmetric_tangent
        else:
            self.F, self.J = self._forms(jit, found, key)
            symmetric_tangent = problem.symmetric_tangent
        t1 = time.perf_counter()
        #: MUMPS factorises the Newton matrix as LDL^T (unless ``petsc_options`` say otherwise):
        #: a symmetric tangent (no 3D moments) in blocks (AIJ: MUMPS' LDL^T does not read
        #: BAIJ, a single group's matrix)
        self.symmetric = kind == "mpi" and self.linear_solver == "mumps" and symmetric_tangent
        # tolerances: see _convergence_test, which replaces SNES's own test
        options: dict[str, Any] = {
            "snes_type": "newtonls",
            "snes_linesearch_type": "basic",
            "snes_max_it": opts.max_iterations,
            "snes_divergence_tolerance": 1e300,
            "ksp_type": "preonly",
            "pc_type": "lu",
            **_lu_options(self.linear_solver, self.symmetric, comm.size > 1),
        }
        options.update(petsc_options or {})
        #: MUMPS' ordering (ICNTL(7)): 5 METIS (LDL^T on more than one rank), 0 AMD, 7 MUMPS'
        #: choice (PETSc's LU, until it switches to MUMPS); a failed Newton solve turns 5 to 0
        self.ordering = int(options.get("mat_mumps_icntl_7", 7))
        self.prefix = f"fenicsbeam_{next(_counter)}_"
        # blocks: the matrix with the nonzeros the forms touch, not those DOLFINx 0.11 makes
        A = create_matrix(self.J, problem.entity_maps) if kind == "mpi" else None
        with _newton_matrix(self.J, A):
            self._nlp = dolfinx.fem.petsc.NonlinearProblem(
                self.F,
                unknowns,
                J=self.J,
                bcs=problem.bcs,
                kind=kind,
                petsc_options_prefix=self.prefix,
                petsc_options=options,
            )
        self.snes = self._nlp.solver
        # DOLFINx leaves the options in PETSc's database (petsc4py's ``del`` misses the pushed
        # prefix), and MUMPS reads its own at the first factorisation: they go with the solver
        weakref.finalize(self, _forget_options, self.prefix)
        # the same assembly as DOLFINx's callbacks, without their per-call set-up (assembly.py)
        # (with "mip" the predictor moves on before each matrix; the half-angle forms' y
        # follows x at every assignment)
        layout: Any = self._nlp.b.getAttr("_blocks")
        self._callbacks = Callbacks(
            self.F, self.J, unknowns, problem.bcs, layout,
            after_assign=problem.sync if problem.reduced else None,
            before_matrix=problem.predictor.advance if problem.uses_mip else None,
        )  # fmt: skip
        self._callbacks.install(self.snes, self._nlp.A)
        self.force_scale = self._force_scale()
        self._floor = self._round_off_floor()
        self._step = _StepTolerance()
        #: the residual of the whole load path's load at its start (the full load's in the
        #: reference configuration; the change of loads, for a continuation): a load step's
        #: increment is its fraction of it (step_rtol, :meth:`_load_path`)
        self._path_scale = self.force_scale
        # A closure, not a bound method: the SNES must not keep the solver alive.
        test: Any = self.convergence_test()
        self.snes.setConvergenceTest(test)
        self.inertia = Inertia(problem.beam_mesh.comm) if opts.stability else None
        self._turn_limit = self._limit_turns()  # (installed by _load_path where needed)
        self.timings = {"compile": t1 - t0, "setup": time.perf_counter() - t1}

    def _forms(self, jit: dict[str, Any], found: recipe.Recipe | None, key: Any) -> Any:
        """The DOLFINx residual and Newton matrix, through UFL.

        With a ``found`` recipe (``FENICSBEAM_RECIPES=check``) the forms are checked against
        it and made from it; else recorded as the recipe of ``key`` where it has one.
        """
        problem = self.problem
        maps = problem.entity_maps
        F: Any = problem.residual()
        J: Any = problem.jacobian(F)
        # the half-angle matrix's nodal-map term D: from the residual in y, or with "mip"
        # from the residual of the predicted stresses (reduced.py)
        F_D: Any = []
        if problem.reduced:
            F_D = problem.mip_residual(F) if problem.uses_mip else F
        single = len(F) == 1
        if single:  # a single block: plain forms
            F, J = F[0], J[0][0]
            F_D = F_D[0] if F_D else []
        # the groups' diagonal Jacobian blocks (most of the code) each in a module of its
        # own, then the residuals, then the other blocks: their C compilers run side by
        # side, and the last, smallest module leaves little compiling after the code
        # generation (a cold three-link arm: 9.5 s against 10.3 s with one rest module)
        blocks = [J] if single else [J[i][i] for i in range(len(problem.groups))]
        big = [b for b in blocks if b is not None]
        rest = [f for f in jit_forms.leaves([F, J]) if all(f is not b for b in big)]
        residuals = jit_forms.leaves(F)
        blocks_left = [f for f in rest if all(f is not r for r in residuals)]
        residuals += [f for f in jit_forms.leaves(F_D) if all(f is not r for r in residuals)]
        parts = [p for p in [*([b] for b in big), residuals, blocks_left] if p]
        comm = problem.beam_mesh.comm
        # a chain's groups' forms, equal up to names (fenicsbeam.canonical), compiled once; in
        # 3D the beams' integrals apart from the joints' (the planar chain rule takes whole
        # forms)
        twins = len(problem.groups) > 1
        compiled = jit_forms.compiled_forms(
            parts, jit, comm, twins=twins, split=not problem.reduced
        )
        if found is not None:
            recipe.check(found, problem, [F, J, F_D], compiled)
            *made, self._chain_rule = found.forms(problem, maps, cache_dir())
            return made
        if key is not None:
            recipe.record(key, problem, [F, J, F_D], compiled)
        if problem.reduced:  # the same kernels with the chain rule, on Newton's spaces
            F, J, self._chain_rule = self._chain_rule_forms(F, J, F_D, compiled)
        return jit_forms.forms([F, J], [], jit, maps, comm, compiled)

    def _group_ranges(self) -> list[tuple[int, int]]:
        """The groups' owned parts of Newton's vectors (local array ranges)."""
        blocks: Any = self._nlp.b.getAttr("_blocks")
        if blocks is None:  # one group: the vector is its owned dofs
            return [(0, self._nlp.b.getLocalSize())]
        offsets = blocks[0]
        return [(int(offsets[i]), int(offsets[i + 1])) for i in range(len(self.problem.groups))]

    def _coordinate_scale(self) -> Callable[[PETSc.SNES], float]:
        """The largest displacement over the scene's length, at least 1 (collective).

        The residual's round-off grows with the coordinates: a strain is a difference of
        neighbouring positions over the element's length, so it carries eps |u| / h. The
        round-off floor (:meth:`_round_off_floor`) assumes coordinates of the scene's size;
        the convergence test scales it by this where they are larger (a slide of thousands
        of lengths: ``bench_robustness.py``'s "Slides").
        """
        size, displacement, _ = self.problem.node_layout
        ranges = self._group_ranges()
        comm = self.problem.beam_mesh.comm
        length = sum(c.length for c in self.problem.beam_mesh.curves)

        def scale(snes: PETSc.SNES) -> float:  # (not a method: the SNES keeps it)
            x = snes.getSolution().getArray(readonly=True)
            local = [np.abs(x[a:b].reshape(-1, size)[:, displacement]) for a, b in ranges]
            largest = max((float(u.max(initial=0.0)) for u in local), default=0.0)
            return max(1.0, comm.allreduce(largest, op=MPI.MAX) / length)

        return scale

    def _limit_turns(self) -> Callable[[PETSc.Vec, PETSc.Vec], None]:
        """The Newton-step limit of far-swung springs, a line-search pre-check.

        Installed, it scales a Newton step down to turn no node by more than
        :data:`MAX_TURN` (collective). A step in a nodal angle (the planar ``"half-angle"``
        and ``"angle"`` problems) turns the node by as much, one in a unit quaternion by
        about twice its length. :meth:`_load_path` installs it where the loads swing a
        spring of any stiffness by more than a radian per load step
        (:meth:`ChainProblem.soft_swing` over every spring). There an unlimited first
        step, the link turned by its linear response F L / k, carried links past their
        unstable equilibria: to the branch against the force, folded back, or a turn
        further, which with a linear spring law is another equilibrium
        (``benchmarks/bench_robustness.py``, "Hinge branches": 18 of 80 two-link scenes
        had planar and 3D answers apart, 16 of their 160 solves a link against the force).
        With the limit every one of its scenes ends on the stable branch, planar and 3D
        alike. A limit of 1 rad left a 5-link chain folded (planar), 0.5 rad cost more
        iterations, 0.25 rad failed. Off elsewhere: on the elastica, without springs, it
        cost iterations.
        """
        problem = self.problem
        size, _, rotation = problem.node_layout
        factor = 1.0 if rotation.stop - rotation.start == 1 else 2.0
        ranges = self._group_ranges()
        comm = problem.beam_mesh.comm

        def limit(x: PETSc.Vec, y: PETSc.Vec) -> None:  # (not a method: the SNES keeps it)
            step = y.getArray(readonly=True)
            turns = [
                factor * np.linalg.norm(step[a:b].reshape(-1, size)[:, rotation], axis=1)
                for a, b in ranges
            ]
            turn = max((float(t.max(initial=0.0)) for t in turns), default=0.0)
            turn = comm.allreduce(turn, op=MPI.MAX)
            if turn > MAX_TURN:
                y.scale(MAX_TURN / turn)

        return limit

    def _chain_rule_forms(
        self, F: Any, J: Any, F_D: Any, compiled: dict[int, Any]
    ) -> tuple[Any, Any, Any]:
        """The residual and Newton matrix on Newton's unknowns from those in y (nodal.py).

        The mapped groups' diagonal blocks get the nodal map's term D from ``F_D``. Forms
        without an argument of a mapped group are left as they are.
        """
        x, y = self.problem.unknowns, self.problem.form_unknowns
        mapped = [f for f in jit_forms.leaves([F, J]) if nodal.is_mapped(f, x, y)]
        diagonals = {
            id(a): r for a, r in nodal.diagonal_blocks(J, F_D)
            if a is not None and r is not None and nodal.is_mapped(a, x, y)
        }  # fmt: skip
        kernels = {id(f): compiled[id(f)] for f in [*mapped, *diagonals.values()]}
        wrapped = nodal.chain_rule_forms(
            mapped, kernels, x, y, self.problem.entity_maps, self.problem.beam_mesh.comm,
            cache_dir(), diagonals,
        )  # fmt: skip

        def on_x(f: Any) -> Any:
            if isinstance(f, list):
                return [on_x(g) for g in f]
            return wrapped.forms.get(id(f), f) if f is not None else None

        return on_x(F), on_x(J), wrapped

    def convergence_test(
        self, max_iterations: int | None = None
    ) -> Callable[[PETSc.SNES, int, tuple[float, float, float]], int]:
        """A fresh SNES convergence test with this problem's tolerances.

        See :func:`_convergence_test`; ``max_iterations`` overrides the scene's.
        """
        opts = self.problem.scene.solver
        limit = opts.max_iterations if max_iterations is None else max_iterations
        return _convergence_test(
            opts.rtol * self.force_scale, self._floor, opts.stol, limit,
            coordinates=self._coordinate_scale(), step=self._step, scale=self.force_scale,
        )  # fmt: skip

    def stability(self) -> int:
        """Unstable modes of the current state (collective).

        The negative eigenvalues of the stiffness restricted to the constraints; needs
        ``stability`` in the scene's solver options.
        """
        assert self.inertia is not None
        x, A = self._nlp.x, self._nlp.A
        dolfinx.fem.petsc.assign(self._nlp.u, x)
        self.problem.predictor.anchor()  # the exact tangent
        self.snes.computeJacobian(x, A, A)
        return self.inertia.negative_eigenvalues(A) - active_constraints(self.problem)

    def after_step(self, step: LoadStep, report: SolveReport) -> LoadStep:
        """Record a converged step (with its stability when asked for) in ``report``."""
        self.problem.predictor.anchor()
        if self.inertia is not None:
            step = dataclasses.replace(step, negative_eigenvalues=self.stability())
        report.steps.append(step)
        report.load_factor = step.load_factor
        return step

    @staticmethod
    def _linear_solver(problem: BeamProblem) -> str:
        choice = problem.scene.solver.linear_solver
        serial = problem.beam_mesh.comm.size == 1
        if choice == "auto":
            if not serial or len(problem.unknowns) > 1:
                return "mumps"
            # the band's LU is faster on long P1 beams (block tridiagonal), and on long 3D P2
            # and P3 beams (their nodes in RCM order: a band of 2 or 3) with two threads;
            # PETSc's elsewhere (band.py's BAND_NODES, WIDE_BAND_NODES)
            scene = problem.scene
            degree = scene.solver.degree
            nodes = degree * sum(b.elements for b in scene.beams) + len(scene.beams)
            if degree == 1:
                return "band" if nodes >= band.BAND_NODES else "petsc"
            blocks = problem.unknowns[0].function_space.dofmap.index_map_bs
            wide = nodes >= band.WIDE_BAND_NODES and blocks == band.MAX_BLOCK
            return "band" if wide and clib.thread_count() > 1 else "petsc"
        if choice in ("band", "petsc") and not serial:
            where = problem.scene.locate("solver", "linear_solver")
            raise SceneError(
                f"{where}: [solver]: 'linear_solver' {choice!r} is serial: use 'auto' or "
                f"'mumps' on {problem.beam_mesh.comm.size} MPI processes"
            )
        return choice

    def use_mumps(self) -> None:
        """Switch the Newton systems to MUMPS (after PETSc's LU met a zero pivot)."""
        old = self.snes.getKSP()
        ksp = PETSc.KSP().create(old.getComm())
        ksp.setOptionsPrefix(old.getOptionsPrefix())
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        self.snes.setKSP(ksp)
        self.linear_solver = "mumps"

    def use_amd(self) -> bool:
        """Order MUMPS' factorisations by AMD from now on, if METIS ordered them (collective).

        METIS' ordering is the parallel default: its elimination tree splits between the
        ranks. On the nearly singular Newton systems of long floppy chains it keeps fewer
        digits than AMD's, the serial default, and Newton can fail where AMD's converges:
        ``bench_chain.py 1000 --load 500`` on 2 ranks failed its first step with METIS (25
        iterations) and converged in 9 with AMD. A failed Newton solve is therefore redone
        once with AMD (:meth:`_try`), which is then kept; it costs nothing where Newton
        converges. Returns whether the ordering changed.
        """
        if self.linear_solver != "mumps" or self.ordering != 5:
            return False
        PETSc.Options().setValue(f"-{self.prefix}mat_mumps_icntl_7", 0)
        self.snes.getKSP().getPC().reset()  # the next factorisation analyses afresh
        self.ordering = 0
        return True

    def _round_off_floor(self) -> float:
        """An estimate of the residual's round-off floor: eps x stiffness x sqrt(unknowns).

        Each residual entry sums stress resultants such as EA Gamma, where Gamma is a
        difference of O(1) numbers, so it carries an error of about eps EA (or eps EI / h,
        or eps kappa for a joint spring).
        """
        beams, curves = self.problem.scene.beams, self.problem.beam_mesh.curves
        stiffness = 0.0
        for b, curve in zip(beams, curves, strict=True):
            h = curve.length / b.elements
            stiffness = max(stiffness, *b.section.force_stiffness())
            stiffness = max(stiffness, *(c / h for c in b.section.moment_stiffness()))
        scene = self.problem.scene  # springs too: a stiff hinge carries eps * kappa
        springs = [s.stiffness for s in scene.supports] + [
            max(j.stiffness, j.rotational_stiffness, j.axial_stiffness) for j in scene.joints
        ]
        stiffness = max([stiffness, *springs])
        size = sum(
            f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
            for f in self.problem.unknowns
        )
        return float(np.finfo(np.float64).eps * stiffness * math.sqrt(size))

    def _force_scale(self) -> float:
        """Norm of the residual in the reference configuration under the full load.

        The residual tolerance is relative to it: the same absolute accuracy at every load
        step (so the answer does not depend on the steps) and no dependence on how good
        the predictor was.
        """
        scale = self._residual_norm(1.0)
        self.problem.set_load_factor(0.0)
        return scale if scale > 0 else 1.0

    def _residual_norm(self, load_factor: float) -> float:
        """|F| of the current state at ``load_factor`` (collective)."""
        self.problem.set_load_factor(load_factor)
        x, b = self._nlp.x, self._nlp.b
        dolfinx.fem.petsc.assign(self._nlp.u, x)
        self.snes.computeFunction(x, b)
        return float(b.norm())  # type: ignore[arg-type]

    def _try(self, load_factor: float) -> tuple[bool, int, float, str]:
        """One Newton solve at ``load_factor`` from the current state.

        If PETSc's LU fails on the way (a zero pivot: no pivoting), the same solve is redone
        from the same state with MUMPS, which is then kept. If Newton fails with MUMPS
        ordered by METIS, it is redone once with AMD's ordering (:meth:`use_amd`); the
        iterations returned count both attempts.
        """
        self.problem.set_load_factor(load_factor)
        self.problem.predictor.restart()
        state = _State(self.problem)
        start = state.get()
        try:
            self._nlp.solve()
        except PETSc.Error as e:  # a factorisation failure: treat as divergence
            return False, self.snes.getIterationNumber(), float("nan"), f"PETSc error {e}"
        reason = int(self.snes.getConvergedReason())  # type: ignore[call-overload]
        codes: Any = PETSc.SNES.ConvergedReason
        if (
            reason in (codes.DIVERGED_LINEAR_SOLVE, codes.DIVERGED_FUNCTION_NANORINF)
            and self.linear_solver in ("band", "petsc")
            and self.problem.scene.solver.linear_solver == "auto"
        ):
            self.use_mumps()
            state.set(start)
            return self._try(load_factor)
        if reason <= 0 and self.use_amd():
            its = self.snes.getIterationNumber()
            state.set(start)
            ok, more, residual, why = self._try(load_factor)
            return ok, its + more, residual, why
        residual = self.snes.getFunctionNorm()
        return (
            reason > 0,
            self.snes.getIterationNumber(),
            residual,
            _REASONS.get(reason, str(reason)),
        )

    def _stiffened(self, load_factor: float) -> tuple[bool, int, float, str]:
        """Continuation from stiff joints to the real soft ones, at one load factor.

        Soft hinges and pivots let a link swing far at small loads; Newton's additive update
        of a large rotation then stretches the stiff links and diverges. With every
        rotational spring stiffened by k = max EI/L, then k/10, ..., 1e-8 k and finally 0,
        each Newton solve starts next to its answer. Nothing reads the stages before the
        last: they stop at ``step_rtol`` of the step's load increment (as a step before the
        last that nothing reads; see :meth:`_load_path`), the last at the step's tolerance.
        """
        problem = self.problem
        scale = problem.spring_scale()
        total = 0
        ok, its, residual, why = False, 0, float("nan"), ""
        step = self._step
        atol = step.atol
        try:
            for extra in [scale * 10.0**-k for k in range(9)] + [0.0]:
                problem.stiffen_rotations(extra)
                step.atol = atol if extra == 0.0 else max(atol, step.stage)  # (see _load_path)
                ok, its, residual, why = self._try(load_factor)
                total += its
                if not ok:
                    break
                problem.predictor.anchor()
        finally:
            step.atol = atol
        problem.stiffen_rotations(0.0)
        return ok, total, residual, why

    def _update_stops(self) -> bool:
        """Touch the end stops that the slide passed, release those that would pull."""
        problem = self.problem
        changed = False
        for i, joint in enumerate(problem.scene.joints):
            limit = KINDS[joint.kind].max_slide(joint)
            if limit is None:
                continue
            state = problem.joint_state(joint.name)
            if i in problem.stops:
                if state.multipliers[2] * problem.stops[i] < 0:  # the stop would pull
                    problem.set_stop(i, None)
                    changed = True
            elif abs(state.slide) > limit * (1 + 1e-12):
                problem.set_stop(i, math.copysign(limit, state.slide))
                changed = True
        return changed

    def solve(
        self, on_step: Callable[[LoadStep], None] | None = None, *, step_states: bool = True
    ) -> SolveReport:
        """Apply the load in ``steps`` equal increments, halving an increment that fails.

        Each step starts from the secant extrapolation of the last two converged states if
        its residual is the smaller one (from the last state otherwise, or when that
        fails); the converged answer does not depend on the predictor, only the iteration
        count does. The steps before the last are solved to ``step_rtol`` of their
        increment's residual (:class:`~fenicsbeam.scene.SolverOptions`) where nothing
        reads their states, to ``rtol`` otherwise.

        Args:
            on_step: called after each converged step (e.g. to write output).
            step_states: whether ``on_step`` reads the states of the steps (the unknowns,
                as a recorder of the load path does); ``False`` if it reads only the
                :class:`LoadStep` (a progress line).

        Returns:
            The report; on failure the unknowns hold the last converged step.
        """
        opts = self.problem.scene.solver
        t0 = time.perf_counter()
        report = SolveReport(converged=False, load_factor=0.0, timings=dict(self.timings))
        self.problem.predictor.anchor()
        initial = self.stability() if self.inertia is not None else None
        try:
            if opts.path == "arclength":
                ArcLength(self).solve(report, on_step)
            else:
                # the steps before the last to step_rtol where nothing reads their states
                unread = (on_step is None or not step_states) and not opts.stability
                self._load_path(report, on_step, unread)
        finally:
            self._step.atol = self._step.stage = 0.0  # (the tests' own outside a load path)
        self.problem.set_load_factor(report.load_factor)
        report.converged = report.load_factor == 1.0
        if not report.converged and (free := free_motions(self)):
            report.message += (
                f"; the structure is a mechanism, free: {', '.join(free)}: there may be no "
                "equilibrium (add a spring or a support, or loads these can balance)"
            )
        if initial is not None:
            report.events = stability_events(initial, report.steps)
        report.timings["solve"] = time.perf_counter() - t0
        return report

    def resolve(
        self,
        scene: Scene,
        *,
        start: Literal["reference", "current"] = "reference",
        on_step: Callable[[LoadStep], None] | None = None,
        step_states: bool = True,
    ) -> SolveReport:
        """Solve another case of the same problem: no new set-up, nothing compiled.

        ``scene`` is the problem's scene with other loads (point loads, distributed forces)
        or stiffnesses (sections, springs, end stops): :func:`fenicsbeam.scene.check_case`
        and :meth:`BeamProblem.update` check that, before any collective call. The
        tolerances are a fresh solve's.

        Args:
            scene: the case.
            start: ``"reference"``: from the reference configuration in the scene's load
                steps, as a fresh :func:`solve` would (its answer to round-off);
                ``"current"``: from the current state and its loads, every load moving
                linearly to the new one as the load factor goes from 0 to 1, under the new
                stiffnesses (continuation: quasi-static paths, load sweeps; fewer
                iterations, and the branch of the current state where there are several).
            on_step: called after each converged step.
            step_states: whether ``on_step`` reads the steps' states (see :meth:`solve`).

        Returns:
            The report (``timings["setup"]`` is this update's); on failure the unknowns
            hold the last converged step, whose loads are at its load factor.

        Raises:
            SceneError: (a ValueError) if ``scene`` is not a case of the problem.

        """
        if start not in ("reference", "current"):
            raise ValueError(f"start must be 'reference' or 'current', got {start!r}")
        t0 = time.perf_counter()
        problem = self.problem
        before = problem.load_values() if start == "current" else None
        problem.update(scene)  # (checks first)
        state = _State(problem)
        current = state.get()
        state.set(np.concatenate(problem.reference_unknowns()))
        self.force_scale = self._force_scale()  # the tolerances of a fresh solve
        self._floor = self._round_off_floor()
        test: Any = self.convergence_test()
        self.snes.setConvergenceTest(test)
        self._path_scale = self.force_scale
        if before is None:
            for joint in list(problem.stops):  # the reference touches no end stop
                problem.set_stop(joint, None)
        else:
            state.set(current)
            problem.start_load_path(before)
            self._path_scale = self._residual_norm(1.0)  # (the change of loads; collective)
        problem.set_load_factor(0.0)
        setup = time.perf_counter() - t0
        report = self.solve(on_step, step_states=step_states)
        report.timings.update(compile=0.0, setup=setup)
        return report

    def _load_path(
        self, report: SolveReport, on_step: Callable[[LoadStep], None] | None, unread: bool
    ) -> None:
        """Load control: the increments of :meth:`solve`.

        ``unread``: nothing reads the states of the steps before the last, which are then
        solved to ``step_rtol``.
        """
        opts = self.problem.scene.solver
        state = _State(self.problem)
        increment = 1.0 / opts.steps
        smallest = increment / 2**opts.max_cuts
        current, previous = state.get(), None
        previous_factor = 0.0
        # Where the loads swing a spring of any stiffness by more than a radian per step,
        # Newton's steps turn no node by more than MAX_TURN (:meth:`_limit_turns`).
        far = self.problem.soft_swing(math.inf) > opts.steps  # (off: no call per iteration)
        self.snes.setLineSearchPreCheck(self._turn_limit if far else None)
        # From the reference configuration Newton's first step turns a link on a soft hinge
        # or pivot by its linear response, F L / k radians: when that may pass a radian it
        # can end on an unstable branch (the planar angle problems did, with the link
        # against the force). The first load step is then solved by the homotopy from
        # stiffened springs (:meth:`_stiffened`).
        soft_start = (
            self.problem.soft_swing() > opts.steps
            and self.problem.beam_mesh.comm.allreduce(
                np.array_equal(current, np.concatenate(self.problem.reference_unknowns())),
                op=MPI.LAND,
            )
        )  # (every rank takes the same path)
        while report.load_factor < 1.0:
            self.problem.predictor.anchor()  # the last converged state (or the start)
            target = min(1.0, report.load_factor + increment)
            if 1.0 - target < 1e-12:
                target = 1.0
            # step_rtol of the increment's residual (SolverOptions.step_rtol) for a step
            # before the last that nothing reads and for its continuation's stages but the
            # last (never read); rtol for the rest
            self._step.stage = opts.step_rtol * self._path_scale * (target - report.load_factor)
            self._step.atol = self._step.stage if unread and target < 1.0 else 0.0
            ok = False
            if previous is not None:
                ratio = (target - report.load_factor) / (report.load_factor - previous_factor)
                plain = self._residual_norm(target)
                state.set(current + ratio * (current - previous))
                if self._residual_norm(target) < plain:  # the secant starts closer
                    ok, its, residual, why = self._try(target)
                    report.failed_iterations += 0 if ok else its
            homotopy = soft_start and report.load_factor == 0.0
            if not ok:
                state.set(current)
                ok, its, residual, why = (self._stiffened if homotopy else self._try)(target)
            if not ok and not homotopy and self.problem.has_soft_rotations():
                state.set(current)
                ok, its, residual, why = self._stiffened(target)
            for _ in range(8):  # end stops touched or released: solve the same load again
                if not ok or not self._update_stops():
                    break
                ok, more, residual, why = self._try(target)
                its += more
            if ok:
                previous, current = current, state.get()
                previous_factor = report.load_factor
                step = self.after_step(LoadStep(target, its, residual), report)
                increment = min(2 * increment, 1.0 / opts.steps)
                if on_step is not None:
                    on_step(step)
                continue
            report.failed_iterations += its
            state.set(current)
            if increment / 2 < smallest * (1 - 1e-12):  # (a limit point stops here)
                report.message = (
                    f"Newton failed at load factor {target:.6g} (last converged "
                    f"{report.load_factor:.6g}) after {opts.max_cuts} step cuts: SNES {why}, "
                    f"residual {residual:.3e}, {its} iterations"
                )
                break
            increment /= 2


def _forget_options(prefix: str) -> None:
    """Remove every option of ``prefix`` from PETSc's global options database."""
    options = PETSc.Options()
    for name in [n for n in options.getAll() if n.startswith(prefix)]:
        options.delValue(f"-{name}")


def _lu_options(solver: str, symmetric: bool = False, parallel: bool = False) -> dict[str, Any]:
    """PETSc options of one LU backend; MUMPS' LDL^T for a ``symmetric`` matrix.

    LDL^T reads one triangle and stores half the factor: on the 1000-beam chain
    (``benchmarks/bench_chain_lu.py``; the table in ``benchmarks/README.md``) 53 instead of
    100 MFlop and a factorisation about half as long. Its pivots are MUMPS' symmetric
    indefinite ones (1 x 1 and 2 x 2): the joints' and the gauge's multipliers make the matrix
    a saddle point.
    ``parallel``: on more than one rank, METIS' ordering, whose elimination tree splits
    between the ranks (AMD's does not, and its factorisation was slower on 2 ranks than on
    one); it costs the chain's first step digits and Newton a few more iterations.
    """
    if solver in ("band", "petsc"):
        # Block LU on BAIJ: each node's 8 x 8 diagonal block is factorised with partial
        # pivoting, so the gauge multipliers' zero diagonals need no reordering. Without
        # pivoting across blocks it loses digits when EA/EI reaches 1e11; FGMRES on the
        # LU-preconditioned system recovers them (one iteration when they are not lost).
        # "band": the same LU in the matrix's band (fenicsbeam/band.py), PETSc's otherwise.
        krylov = {
            "ksp_type": "fgmres",  # right-preconditioned, keeps M^-1 v: one LU solve per step
            "ksp_rtol": 1e-6,
            "ksp_atol": 0.0,
            "ksp_max_it": 10,
        }
        if solver == "band":
            return {**krylov, "pc_type": "python", "pc_python_type": "fenicsbeam.band.BandLU"}
        return {
            **krylov,
            "pc_factor_mat_solver_type": "petsc",
            "pc_factor_mat_ordering_type": "rcm",
        }
    if symmetric:
        return {
            "pc_type": "cholesky",
            "pc_factor_mat_solver_type": "mumps",
            "mat_mumps_icntl_7": 5 if parallel else 0,
        }
    return {"pc_factor_mat_solver_type": "mumps", "mat_mumps_icntl_7": 0}  # AMD ordering


@contextlib.contextmanager
def _newton_matrix(J: Any, A: PETSc.Mat | None) -> Iterator[None]:
    """Have ``NonlinearProblem`` take ``A`` as the matrix of ``J`` (``None``: make its own).

    :func:`fenicsbeam.assembly.create_matrix` stores only the nonzeros the forms touch: on
    the 1000-beam chain (``benchmarks/bench_chain.py``) 2.9 instead of 4.1 million entries;
    a Newton matrix then took 58 ms instead of 124 ms, and MUMPS' LU factorisation 100
    instead of 184 MFlop, 107 ms instead of 175 ms (measured before LDL^T became the
    chain's). Handed over here, DOLFINx's own matrix is never made: 0.13 s there, and the
    serial peak memory fell from 317-325 to 301 MB.
    """
    if A is None:
        yield
        return
    original = dolfinx.fem.petsc.create_matrix

    def same(a: Any, b: Any) -> bool:  # (NonlinearProblem keeps the forms, not the lists)
        if isinstance(a, list | tuple) and isinstance(b, list | tuple):
            return len(a) == len(b) and all(map(same, a, b))
        return a is b

    def hand_over(a: Any, *args: Any, **kwargs: Any) -> PETSc.Mat:
        return A if same(a, J) else original(a, *args, **kwargs)

    dolfinx.fem.petsc.create_matrix = hand_over  # (NonlinearProblem makes its matrix by it)
    try:
        yield
    finally:
        dolfinx.fem.petsc.create_matrix = original


def _convergence_test(
    atol: float, floor: float, stol: float, max_iterations: int,
    coordinates: Callable[[PETSc.SNES], float] | None = None,
    step: _StepTolerance | None = None,
    scale: float | None = None,
) -> Callable[[PETSc.SNES, int, tuple[float, float, float]], int]:  # fmt: skip
    """Residual below ``atol``, a Newton step below ``stol`` of x, or stagnation at round-off.

    ``atol`` is ``rtol`` times the residual of the full load in the reference configuration:
    the same absolute accuracy at every load step (so the answer does not depend on the
    steps) and no dependence on how good the predictor was. The residual has a round-off
    ``floor`` that grows with the stiffness and the number of unknowns: a residual within
    1000 floors of zero is as small as double precision allows. It is converged there
    when a Newton step (below 1e-6 of x) no longer halves it, or at once when the step
    that got it there was below 1e-8 of x and 100 times smaller than the one before
    (quadratic convergence: the error left is far below the step). Stiff
    beams (EA/EI of 1e6 and more) reach the floor long before ``atol``: this saves two
    iterations per load step. The estimate's constant is not every discretisation's: the
    residual of a long P2 or P3 beam stagnates above 1000 floors (a planar P3 cantilever of
    2000 elements at 1100 of them, its steps 1e-14 of x; a 3D one of 5000 at 1700, its steps
    1.6e-12 of x: the residual's round-off through the soft bending), and Newton went on to
    its last iteration. So a step below 1e-10 of x that no longer halves the residual
    converges too, within 1e6 floors and below 1e-5 of ``scale`` (the full load's residual
    in the reference configuration; no such step converges without it): Newton then only
    moves x by round-off, and no iteration lowers the residual any more. (The bound on the
    load keeps a stiff beam's step out: at EA/EI = 1e12, 1e-10 of x still moves its axial
    forces by more than the load.) (One step that fails to halve a residual at the
    floor is enough: the next is round-off again. Waiting for two cost the 1000-beam chain
    one iteration per load step, 14 against 12.)

    ``coordinates(snes)``, when given, is the factor (at least 1) by which the current
    coordinates exceed the scene's size; the floor grows with it. It is asked for only
    where the floor can decide, a residual above 1000 floors of the scene's size that
    Newton no longer halves or reached by a step below 1e-8 of x (the norms are the same
    on every rank, so every rank asks: it is collective).

    A Newton solve that blows up stops early: when a residual is 100 times the least one
    since the first iteration (the start left out: the first step often jumps up by orders
    of magnitude, the stretch of a linearised rotation). Newton has then left the basin of
    the answer (a load step too large for the rotations it asks), and the solver cuts the
    step at once instead of after ``max_iterations``. Newton iterations that converge, even
    slowly, wander within about ten times their best residual (the elastica's first step:
    ``tests/unit/test_convergence.py``).
    """
    reason: Any = PETSc.SNES.ConvergedReason
    history: list[float] = []
    steps: list[float] = []

    def converged(snes: PETSc.SNES, it: int, norms: tuple[float, float, float]) -> int:
        xnorm, dx, fnorm = norms
        tol = atol if step is None else max(atol, step.atol)
        if it == 0:
            history.clear()
            steps.clear()
        history.append(fnorm)
        steps.append(dx)
        if not math.isfinite(fnorm):
            return reason.DIVERGED_FUNCTION_NANORINF
        if fnorm <= tol:
            return reason.CONVERGED_FNORM_ABS
        level = floor  # (the floor at the current coordinates: see above)
        slow = it > 0 and (fnorm > 0.5 * history[-2] or dx <= 1e-8 * xnorm)
        if coordinates is not None and fnorm > 1e3 * floor and slow:
            level = floor * coordinates(snes)
        # (a tiny step alone is not enough: after a singular step |x| may be huge)
        if it > 0 and dx <= stol * xnorm and fnorm <= 1e3 * max(tol, level):
            return reason.CONVERGED_SNORM_RELATIVE
        at_floor = fnorm <= 1e3 * level and dx <= 1e-6 * xnorm
        stagnant = it > 0 and fnorm > 0.5 * history[-2]
        quadratic = it > 1 and dx <= 1e-8 * xnorm and dx <= 1e-2 * steps[-2]
        if at_floor and (stagnant or quadratic):
            return reason.CONVERGED_SNORM_RELATIVE
        small = scale is not None and fnorm <= min(1e6 * max(tol, level), 1e-5 * scale)
        if stagnant and dx <= 1e-10 * xnorm and small:
            return reason.CONVERGED_SNORM_RELATIVE  # (round-off steps: see above)
        if it >= max_iterations:
            return reason.DIVERGED_MAX_IT
        if it >= 2 and fnorm > 1e2 * min(history[1:-1]):
            return reason.DIVERGED_DTOL  # (blown up: see above)
        return reason.CONVERGED_ITERATING

    return converged


class _StepTolerance:
    """The residual tolerance of the current load step, read by the convergence tests.

    ``atol`` is 0 (the tests' own tolerance) but on the load steps before the last that
    nothing reads (:meth:`Solver._load_path`). ``stage`` is the tolerance of the
    continuation's stages before the last (:meth:`Solver._stiffened`), whose states
    nothing reads: ``step_rtol`` of the step's increment.
    """

    __slots__ = ("atol", "stage")

    def __init__(self) -> None:
        self.atol = 0.0
        self.stage = 0.0


class _State:
    """All of Newton's unknown arrays (owned and ghost values) as one vector."""

    def __init__(self, problem: BeamProblem):
        self.problem = problem
        self.arrays = [f.x.array for f in problem.unknowns]
        self.split = np.cumsum([len(a) for a in self.arrays])[:-1]

    def get(self) -> npt.NDArray[np.float64]:
        return np.concatenate(self.arrays)

    def set(self, values: npt.NDArray[np.float64]) -> None:
        for a, v in zip(self.arrays, np.split(values, self.split), strict=True):
            a[:] = v
        self.problem.sync()


def discretise(scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> BeamProblem:
    """The problem of ``scene`` in the formulation its solver options ask for (collective).

    ``formulation = "auto"`` takes the planar problem (:mod:`fenicsbeam.planar`, the 3D
    discretisation restricted to the plane: the same answers, 3 unknowns per node) when the
    scene is planar, unless ``stability`` is asked for: unstable modes out of the plane need
    the 3D problem.
    """
    from fenicsbeam.planar import PlanarProblem, is_planar

    choice = scene.solver.formulation
    if choice == "auto":
        planar = not scene.solver.stability and is_planar(scene) is not None
        choice = "planar" if planar else "3d"
    if choice == "3d":
        return BeamProblem(scene, comm)
    rotations: dict[str, Literal["half-angle", "angle", "quaternion"]] = {
        "planar": "half-angle", "planar-angle": "angle", "planar-quaternion": "quaternion",
    }  # fmt: skip
    problem: Any = PlanarProblem(scene, comm, rotation=rotations[choice])
    return problem  # (the same public interface)


def set_up(
    scene: Scene,
    comm: MPI.Comm = MPI.COMM_WORLD,
    *,
    extend: Callable[[BeamProblem], None] | None = None,
) -> Solver:
    """The solver of ``scene``'s problem, ready to solve it or its cases (collective).

    ``timings["setup"]`` counts :func:`discretise`, ``extend`` and the solver's set-up, the
    JIT aside (``timings["compile"]``); its reports carry both.

    Args:
        scene: the description.
        comm: the communicator to distribute the beams over.
        extend: may add energies to the problem before the forms are compiled.
    """
    t0 = time.perf_counter()
    problem = discretise(scene, comm)
    if extend is not None:
        extend(problem)
    solver = Solver(problem)
    solver.timings["setup"] = time.perf_counter() - t0 - solver.timings["compile"]
    return solver


def solve(
    scene: Scene,
    comm: MPI.Comm = MPI.COMM_WORLD,
    *,
    extend: Callable[[BeamProblem], None] | None = None,
    on_step: Callable[[LoadStep], None] | None = None,
    step_states: bool = True,
) -> tuple[BeamProblem, SolveReport]:
    """Discretise and solve ``scene`` (:func:`set_up`, then :meth:`Solver.solve`).

    Args:
        scene: the description.
        comm: the communicator to distribute the beams over.
        extend: may add energies to the problem before the forms are compiled.
        on_step: called after each converged load step.
        step_states: whether ``on_step`` reads the steps' states (see :meth:`Solver.solve`).
    """
    solver = set_up(scene, comm, extend=extend)
    return solver.problem, solver.solve(on_step, step_states=step_states)
