"""The band's block LU, PETSc's own LU (RCM ordering) and MUMPS give the same answers."""

import dataclasses

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest
from cases import bend45

from fenicsbeam.band import BAND_NODES, WIDE_BAND_NODES, BandLU
from fenicsbeam.problem import BeamProblem
from fenicsbeam.scene import SceneError
from fenicsbeam.solver import Solver, solve

serial = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="the block LUs are serial")


def with_solver(scene, name):
    return dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, linear_solver=name))


@serial
def test_band_petsc_and_mumps_agree():
    tips, iterations = {}, {}
    for name in ("band", "petsc", "mumps"):
        problem, report = solve(with_solver(bend45(P=600.0, elements=16), name))
        assert report.converged
        tips[name] = problem.end_state("bend", "end")[0]
        iterations[name] = report.newton_iterations
    assert np.linalg.norm(tips["band"] - tips["mumps"]) < 1e-9
    assert np.linalg.norm(tips["petsc"] - tips["mumps"]) < 1e-9
    assert iterations["band"] == iterations["petsc"]  # the same LU, to round-off


@serial
def test_the_band_and_the_cells_on_two_threads_solve_as_on_one(monkeypatch):
    """The bend of 3000 P1 elements (the band's LU with both ends at once and threaded
    solves, the cells' loop on two threads) against one thread and MUMPS: the same tip to
    1e-9, the same Newton iterations."""
    from fenicsbeam import band, cells

    scene = bend45(P=600.0, elements=band.THREAD_ROWS["solve"], degree=1, steps=2)
    tips, iterations = {}, {}
    for threads in ("1", "2"):
        monkeypatch.setenv("FENICSBEAM_THREADS", threads)
        solver = Solver(BeamProblem(scene))
        assert solver.linear_solver == "band"
        report = solver.solve()
        assert report.converged
        context = solver.snes.getKSP().getPC().getPythonContext()
        n = context.n
        assert context._solve_shape[2:] == ((n - 1) // 2, 2) if threads == "2" else (n, 1)
        loop = solver._callbacks._cells
        assert loop._integrals[0].threads == int(threads) and cells.THREAD_CELLS[2] < n
        tips[threads] = solver.problem.end_state("bend", "end")[0]
        iterations[threads] = report.newton_iterations
    mumps = solve(with_solver(scene, "mumps"))[0].end_state("bend", "end")[0]
    assert np.linalg.norm(tips["2"] - mumps) < 1e-9 and np.linalg.norm(tips["1"] - mumps) < 1e-9
    assert iterations["1"] == iterations["2"]


@serial
def test_auto_keeps_petscs_lu_for_a_long_planar_p2_beam(monkeypatch):
    """A planar group's node blocks of 3 (the half-angle problem): PETSc's LU with P2 even
    on two threads; the band with P1."""
    from cases import cantilever, isotropic

    from fenicsbeam.solver import discretise

    monkeypatch.setenv("FENICSBEAM_THREADS", "2")
    for degree, expected in ((2, "petsc"), (1, "band")):
        scene = cantilever(
            elements=WIDE_BAND_NODES, degree=degree, section=isotropic(), force=(0, 1.0, 0)
        )
        problem = discretise(scene)
        assert problem.unknowns[0].function_space.dofmap.index_map_bs < 8  # (planar)
        assert Solver(problem).linear_solver == expected


@serial
@pytest.mark.parametrize("degree", [2, 3])
def test_long_p2_p3_beams_take_the_band_in_rcm_order(monkeypatch, degree):
    """On two threads: the nodes reordered into a band of ``degree`` blocks, the tip of
    MUMPS' solve to 1e-9."""
    monkeypatch.setenv("FENICSBEAM_THREADS", "2")
    scene = bend45(P=600.0, elements=WIDE_BAND_NODES // degree + 1, degree=degree, steps=2)
    solver = Solver(BeamProblem(scene))
    assert solver.linear_solver == "band"
    assert solver.solve().converged
    context = solver.snes.getKSP().getPC().getPythonContext()
    assert context.perm is not None and context.width == degree
    assert context._shape[2] < context.n  # (both ends at once)
    tip = solver.problem.end_state("bend", "end")[0]
    mumps = solve(with_solver(scene, "mumps"))[0].end_state("bend", "end")[0]
    assert np.linalg.norm(tip - mumps) < 1e-9


@serial
def test_auto_picks_petscs_lu_for_one_beam_and_can_switch():
    problem = BeamProblem(bend45(P=600.0, elements=8))
    solver = Solver(problem)
    assert solver.linear_solver == "petsc"
    assert solver.snes.getKSP().getPC().getFactorSolverType() == "petsc"
    solver.use_mumps()
    assert solver.snes.getKSP().getPC().getFactorSolverType() == "mumps"
    report = solver.solve()
    assert report.converged


@serial
@pytest.mark.parametrize(("elements", "degree", "threads", "expected"), [
    (BAND_NODES - 1, 1, "1", "band"), (BAND_NODES - 2, 1, "2", "petsc"),
    (WIDE_BAND_NODES // 2, 2, "2", "band"), (WIDE_BAND_NODES // 2 - 1, 2, "2", "petsc"),
    (WIDE_BAND_NODES // 3 + 1, 3, "2", "band"), (WIDE_BAND_NODES, 2, "1", "petsc"),
    (WIDE_BAND_NODES, 3, "1", "petsc"),
])  # fmt: skip
def test_auto_picks_the_band_for_a_long_beam(elements, degree, threads, expected, monkeypatch):
    """P1 from BAND_NODES nodes; 3D P2 and P3 from WIDE_BAND_NODES with two threads, never on
    one."""
    monkeypatch.setenv("FENICSBEAM_THREADS", threads)
    scene = bend45(P=600.0, elements=elements)
    scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, degree=degree))
    solver = Solver(BeamProblem(scene))
    assert solver.linear_solver == expected
    pc = solver.snes.getKSP().getPC()
    assert isinstance(pc.getPythonContext(), BandLU) if expected == "band" else pc.getType() == "lu"


@serial
def test_a_zero_pivot_of_the_band_switches_to_mumps(monkeypatch):
    """The band's LU meets a zero pivot (made to, at its first factorisation): MUMPS takes over."""
    set_up = BandLU.setUp
    calls = []

    def first_fails(self, pc):
        set_up(self, pc)
        if not calls:
            pc.setFailedReason(PETSc.PC.FailedReason.FACTOR_NUMERIC_ZEROPIVOT)
            self._failed = True
        calls.append(pc)

    monkeypatch.setattr(BandLU, "setUp", first_fails)
    scene = bend45(P=600.0, elements=BAND_NODES)
    scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, degree=1))
    problem = BeamProblem(scene)
    solver = Solver(problem)
    assert solver.linear_solver == "band"
    report = solver.solve()
    assert report.converged and solver.linear_solver == "mumps" and len(calls) == 1
    reference, _ = solve(with_solver(scene, "mumps"))
    tip = problem.end_state("bend", "end")[0]
    assert np.linalg.norm(tip - reference.end_state("bend", "end")[0]) < 1e-9


@pytest.mark.mpi
@pytest.mark.parametrize("name", ["band", "petsc"])
def test_the_block_lus_are_serial(name):
    """On more than one process a block LU is a SceneError naming the key, before compiling."""
    scene = with_solver(bend45(P=600.0, elements=8), name)
    problem = BeamProblem(scene)
    if MPI.COMM_WORLD.size == 1:
        assert Solver(problem).linear_solver == name
        return
    with pytest.raises(SceneError, match=rf"\[solver\]: 'linear_solver' '{name}' is serial"):
        Solver(problem)
