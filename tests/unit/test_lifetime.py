"""Solved problems are freed (PETSc objects and MPI communicators do not leak)."""

import gc
import weakref

from petsc4py import PETSc

from fenicsbeam.scene import Beam, Load, Scene, Section, SolverOptions, Support
from fenicsbeam.solver import Solver, discretise, solve


def _cantilever(out_of_plane: float = 0.0) -> Scene:
    """Two P1 elements, clamped, a tip force (3D with ``out_of_plane``, else planar)."""
    section = Section(EA=1e4, GA1=1e4, GA2=1e4, GJ=1.0, EI1=1.0, EI2=1.0)
    return Scene(
        beams=(Beam("b", 2, (0.0, 0, 0), section, end=(1.0, 0, 0)),),
        supports=(Support("b", "start", "clamp"),),
        loads=(Load("b", "end", force=(0.0, 0.1, out_of_plane)),),
        solver=SolverOptions(degree=1, steps=1),
    )


def test_problem_and_solver_are_collected():
    problem, report = solve(_cantilever())
    assert report.converged
    ref = weakref.ref(problem)
    del problem
    gc.collect()
    assert ref() is None


def test_a_cold_compile_keeps_no_mesh_alive(tmp_path, monkeypatch):
    """Compiling forms (FFCx, UFL's derivative algorithms) keeps nothing of the problem: on
    CPython 3.13.0-3.13.1 the ``singledispatchmethod`` cache kept UFL's algorithms and so the
    meshes and their MPI communicators (fenicsbeam.jit.no_dispatch_cache)."""
    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))  # compiled here, in this test
    problem, report = solve(_cantilever(out_of_plane=0.05))
    assert report.converged
    assert any(p.suffix == ".so" for p in tmp_path.rglob("*"))
    mesh = weakref.ref(problem.beam_mesh.mesh)
    del problem, report
    gc.collect()
    assert mesh() is None


def test_a_solver_leaves_no_options_behind():
    """Each solver's options (its own prefix) leave PETSc's global database with it."""
    solver = Solver(discretise(_cantilever(out_of_plane=0.05)))
    prefix = solver.prefix
    assert any(name.startswith(prefix) for name in PETSc.Options().getAll())
    assert solver.solve().converged
    del solver
    gc.collect()
    assert not any(name.startswith(prefix) for name in PETSc.Options().getAll())
