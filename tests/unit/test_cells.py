"""The cells' C loop (fenicsbeam/cells.py) against DOLFINx's assembly, bit for bit."""

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import pytest
import ufl
from dolfinx import cpp as _cpp

from fenicsbeam import cells, clib
from fenicsbeam.cells import MIN_CELLS, CellAssembly
from fenicsbeam.solver import jit_options

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="the cells' loop is serial")


@pytest.fixture(scope="module")
def setting():
    """A P2 field of 2 components on 7 intervals of a bent line, two subdomains, its ends.

    Its forms: a nonlinear residual with a DG0 and a P1 coefficient, cell integrals on each
    subdomain and one at the right end, and its derivative; a condition on one component at
    the left end.
    """
    mesh = dolfinx.mesh.create_interval(MPI.COMM_SELF, 7, [0.0, 2.0])
    mesh.geometry.x[:, 1] = 0.3 * mesh.geometry.x[:, 0] ** 2  # (a curved line in 2D)
    cells = np.arange(7, dtype=np.int32)
    tags = dolfinx.mesh.meshtags(mesh, 1, cells, np.where(cells < 3, 1, 2).astype(np.int32))
    end = dolfinx.mesh.locate_entities_boundary(mesh, 0, lambda x: np.isclose(x[0], 2.0))
    ends = dolfinx.mesh.meshtags(mesh, 0, end, np.full(len(end), 5, np.int32))
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2, (2,)))
    k = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("DG", 0)))
    k.x.array[:] = 1.0 + 0.1 * cells
    g = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("Lagrange", 1)))
    g.interpolate(lambda x: np.cos(x[0]))
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: np.vstack([np.sin(3 * x[0]), x[0] ** 2 - 0.5]))
    v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=tags)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=ends)
    c = dolfinx.fem.Constant(mesh, 0.7)
    energy = k * (1 + ufl.dot(u, u)) * ufl.dot(u.dx(0), u.dx(0)) * dx(1)
    energy += c * g * ufl.dot(u, u) ** 2 * dx(2) + (u[0] * u[1]) ** 2 * ds(5)
    F = ufl.derivative(energy, u, v)
    J = ufl.derivative(F, u, du)
    forms = [dolfinx.fem.form(f, jit_options=jit_options()) for f in (F, J)]
    left = dolfinx.mesh.locate_entities_boundary(mesh, 0, lambda x: np.isclose(x[0], 0.0))
    dofs = dolfinx.fem.locate_dofs_topological(V.sub(1), 0, left)
    bc = dolfinx.fem.dirichletbc(0.0, dofs, V.sub(1))
    return {"forms": forms, "u": u, "bcs": [bc], "V": V, "dx": dx, "c": c}


def _dolfinx_matrix(a: dolfinx.fem.Form, bcs: list, A: PETSc.Mat | None = None) -> PETSc.Mat:
    """DOLFINx's matrix of ``a`` with the conditions' rows and columns (``A`` refilled)."""
    if A is None:
        A = dolfinx.fem.petsc.create_matrix(a, kind="baij")
    A.zeroEntries()
    dolfinx.fem.petsc.assemble_matrix(A, a, bcs=bcs)
    A.assemble()
    return A


def _same(A: PETSc.Mat, B: PETSc.Mat) -> bool:
    return all(
        np.array_equal(p, q) for p, q in zip(A.getValuesCSR(), B.getValuesCSR(), strict=True)
    )


def _garbage(A: PETSc.Mat) -> None:
    """Every stored entry of ``A`` NaN (what the loop must overwrite)."""
    indptr, cols, values = A.getValuesCSR()
    A.setValuesCSR(indptr, cols, np.full_like(values, np.nan))
    A.assemble()


def _threaded(form, threads: int, monkeypatch) -> CellAssembly:
    """The loop of ``form`` with its integrals shared between ``threads`` threads where they
    have that many entities (one entity per thread at least)."""
    monkeypatch.setattr(cells, "THREAD_CELLS", {1: 1, 2: 1})
    loop = CellAssembly.of(form, min_cells=1, threads=threads)
    assert loop is not None
    assert [g.threads for g in loop._integrals] == [min(threads, g.n) for g in loop._integrals]
    return loop


def test_at_most_max_threads(setting, monkeypatch):
    """More threads asked for than ``cells.c`` makes: ``MAX_THREADS``, the same vector."""
    F, _ = setting["forms"]
    monkeypatch.setattr(cells, "THREAD_CELLS", {1: 1, 2: 1})
    monkeypatch.setattr(cells, "MAX_THREADS", 2)
    loop = CellAssembly.of(F, min_cells=1, threads=5)
    assert max(g.threads for g in loop._integrals) == 2
    ours = dolfinx.fem.petsc.assemble_vector(F)
    expected = ours.array.copy()
    ours.set(np.nan)
    loop.vector(ours)
    assert np.array_equal(ours.array, expected)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_the_vector_is_dolfinx_s(setting, threads, monkeypatch):
    """Two cell integrals (3 and 4 cells) and an end's, a DG0, a P1 and a P2 coefficient, a
    constant; every entry overwritten (NaN before). The same on 1, 2 or 3 threads."""
    F, _ = setting["forms"]
    loop = _threaded(F, threads, monkeypatch)
    assert len(loop._integrals) == 3
    theirs = dolfinx.fem.petsc.assemble_vector(F)
    assert np.abs(theirs.array).min() < np.abs(theirs.array).max()
    ours = theirs.duplicate()
    for c in (0.7, 2.5):  # (constants are read at each call)
        setting["c"].value = c
        ours.set(np.nan)
        loop.vector(ours)
        theirs = dolfinx.fem.petsc.assemble_vector(F)
        assert np.array_equal(ours.array, theirs.array)
    setting["c"].value = 0.7


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_the_matrix_is_dolfinx_s(setting, threads, monkeypatch):
    """With a condition: its rows and columns zero, a unit diagonal; every entry overwritten
    (NaN before), the first contribution to a block written, the others added. The same on
    1, 2 or 3 threads."""
    _, J = setting["forms"]
    bcs = setting["bcs"]
    loop = _threaded(J, threads, monkeypatch)
    theirs = _dolfinx_matrix(J, bcs)
    A = _dolfinx_matrix(J, [])
    _garbage(A)
    assert loop.matrix(A, bcs)
    assert _same(A, theirs)
    dof = bcs[0].dof_indices()[0][0]
    assert A.getValue(dof, dof) == 1.0 and np.count_nonzero(A.getRow(dof)[1]) == 1
    setting["u"].x.array[:] *= 1.5  # (a new state: the coefficients are read at each call)
    assert loop.matrix(A, [])
    assert _same(A, _dolfinx_matrix(J, []))


def test_blocks_no_integral_touches_are_zeros(setting):
    """A matrix of a larger pattern (every cell's blocks) for a form of one subdomain."""
    V, dx, u = setting["V"], setting["dx"], setting["u"]
    v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
    a = dolfinx.fem.form(
        (1 + ufl.dot(u, u)) * ufl.inner(du.dx(0), v.dx(0)) * dx(1), jit_options=jit_options()
    )
    full = dolfinx.fem.form(ufl.inner(du, v) * dx, jit_options=jit_options())
    A = _dolfinx_matrix(full, [])
    _garbage(A)
    assert CellAssembly.of(a, min_cells=1).matrix(A, [])
    theirs = _dolfinx_matrix(a, [], A.duplicate(copy=True))
    assert _same(A, theirs)
    assert np.count_nonzero(A.getValuesCSR()[2] == 0) > 0


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_the_newton_matrix_of_a_beam_is_dolfinx_s(threads, monkeypatch):
    """The 3D "mip" Newton matrix and residual of a clamped beam at a state off the reference
    (of ``MIN_CELLS`` elements: the loop's smallest), its cells on 1, 2 or 3 threads."""
    monkeypatch.setenv("FENICSBEAM_THREADS", str(threads))
    monkeypatch.setattr(cells, "THREAD_CELLS", {1: 100, 2: 100})
    from fenicsbeam.problem import BeamProblem
    from fenicsbeam.scene import Beam, Load, Scene, Section, Support
    from fenicsbeam.solver import Solver

    section = Section(EA=1e4, GA1=1e4, GA2=1e4, GJ=1.0, EI1=1.0, EI2=2.0)
    scene = Scene(
        beams=(Beam("b", MIN_CELLS, (0.0, 0, 0), section, end=(1.0, 0.2, 0)),),
        supports=(Support("b", "start", "clamp"),),
        loads=(Load("b", "end", force=(0, 2.0, 0.3), moment=(0.1, 0, 0)),),
    )
    problem = BeamProblem(scene, MPI.COMM_SELF)
    solver = Solver(problem)
    problem.set_load_factor(0.8)
    callbacks = solver._callbacks
    assert callbacks._cells is not None and callbacks._assemble_residual._cells is not None
    for loop in (callbacks._cells, callbacks._assemble_residual._cells):
        assert loop._integrals[0].threads == threads
    x = solver._nlp.x
    x.array[:] += 0.02 * np.sin(np.arange(x.getLocalSize()))
    A = solver._nlp.A
    callbacks.jacobian(solver.snes, x, A, A)  # (the first: DOLFINx's, the pattern made)
    _garbage(A)
    callbacks.jacobian(solver.snes, x, A, A)
    theirs = dolfinx.fem.petsc.create_matrix(solver.J, kind="baij")
    dolfinx.fem.petsc.assemble_jacobian(
        None, x, theirs, None, problem.unknowns[0], solver.J, None, problem.bcs
    )
    assert _same(A, theirs)
    b = x.duplicate()
    callbacks.residual(solver.snes, x, b)
    b_ref = x.duplicate()
    dolfinx.fem.petsc.assemble_residual(
        None, x, b_ref, problem.unknowns[0], solver.F, solver.J, problem.bcs, None
    )
    assert np.array_equal(b.array, b_ref.array)


def test_what_it_does_not_take(setting):
    """Interior facets, two spaces, an AIJ matrix, a matrix before its first assembly."""
    V, u = setting["V"], setting["u"]
    v = ufl.TestFunction(V)
    jumps = dolfinx.fem.form(ufl.dot(ufl.jump(u), ufl.avg(v)) * ufl.dS, jit_options=jit_options())
    assert CellAssembly.of(jumps, min_cells=1) is None
    W = dolfinx.fem.functionspace(V.mesh, ("Lagrange", 1, (2,)))
    mixed = dolfinx.fem.form(ufl.inner(ufl.TrialFunction(W), v) * ufl.dx, jit_options=jit_options())
    assert CellAssembly.of(mixed, min_cells=1) is None
    assert CellAssembly.of(None) is None
    F, _ = setting["forms"]
    assert CellAssembly.of(F) is None and CellAssembly.of(F, min_cells=7) is not None  # (7 cells)
    _, J = setting["forms"]
    loop = CellAssembly.of(J, min_cells=1)
    aij = dolfinx.fem.petsc.assemble_matrix(J)
    aij.assemble()
    assert not loop.matrix(aij, [])
    fresh = dolfinx.fem.petsc.create_matrix(J, kind="baij")
    assert not loop.matrix(fresh, [])
    packed = _cpp.fem.pack_coefficients(J._cpp_object)
    assert len(packed) == len(loop._integrals)


def test_threads(monkeypatch, tmp_path):
    """``$FENICSBEAM_THREADS``, or the cores (no more than a control group's CPU quota)
    shared among MPI's processes; bad values named."""
    monkeypatch.setenv("FENICSBEAM_THREADS", "3")
    assert clib.thread_count() == 3
    for bad in ("0", "-1", "two", "1.5"):
        monkeypatch.setenv("FENICSBEAM_THREADS", bad)
        with pytest.raises(ValueError, match=f"FENICSBEAM_THREADS .* not '{bad}'"):
            clib.thread_count()
    monkeypatch.delenv("FENICSBEAM_THREADS")
    monkeypatch.setattr(clib.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    monkeypatch.setattr(clib, "CGROUP_FILES", (tmp_path / "v2", tmp_path / "q", tmp_path / "p"))

    def count() -> int:
        clib._cpu_quota.cache_clear()  # (read once per process)
        return clib.thread_count()

    assert count() == 4 // MPI.COMM_WORLD.size  # (no control group's files)
    (tmp_path / "q").write_text("-1\n")
    (tmp_path / "p").write_text("100000\n")
    assert count() == 4 // MPI.COMM_WORLD.size  # (v1, no quota)
    (tmp_path / "q").write_text("150000\n")
    assert count() == max(1, 2 // MPI.COMM_WORLD.size)  # (v1: 1.5 CPUs)
    (tmp_path / "v2").write_text("max 100000\n")
    assert count() == 4 // MPI.COMM_WORLD.size  # (v2 first: no quota)
    (tmp_path / "v2").write_text("100000 100000\n")
    assert count() == 1  # (docker run --cpus=1)
    (tmp_path / "v2").write_text("900000 100000\n")
    assert count() == 4 // MPI.COMM_WORLD.size  # (a quota above the cores)
    (tmp_path / "v2").write_text("garbage\n")
    assert count() == 4 // MPI.COMM_WORLD.size
    clib._cpu_quota.cache_clear()  # (the machine's own for the tests after)


def test_shared_blocks():
    """A chain of 6 two-node cells on 2 threads (cells 0-2, 3-5): only node 3 is touched by
    both ranges, so only the blocks (3, 3) and the boundary cells 2 and 3."""
    dofs = np.array([[i, i + 1] for i in range(6)], np.int64)
    vector = cells._shared(dofs, 2).reshape(6, 2)
    assert vector.tolist() == [[0, 0], [0, 0], [0, 1], [1, 0], [0, 0], [0, 0]]
    matrix = cells._shared(dofs[:, :, None] * 7 + dofs[:, None, :], 2).reshape(6, 2, 2)
    assert np.flatnonzero(matrix).tolist() == [2 * 4 + 3, 3 * 4 + 0]
    assert cells._shared(dofs, 1).sum() == 0


def test_a_bad_thread_count_stops_the_solver(monkeypatch):
    """``$FENICSBEAM_THREADS`` is read when the solver is made, not first inside a PC."""
    from fenicsbeam.problem import BeamProblem
    from fenicsbeam.scene import Beam, Load, Scene, Section, Support
    from fenicsbeam.solver import Solver

    section = Section(EA=1e4, GA1=1e4, GA2=1e4, GJ=1.0, EI1=1.0, EI2=1.0)
    scene = Scene(
        beams=(Beam("b", 4, (0.0, 0, 0), section, end=(1.0, 0, 0)),),
        supports=(Support("b", "start", "clamp"),),
        loads=(Load("b", "end", force=(0, 1.0, 0)),),
    )
    problem = BeamProblem(scene, MPI.COMM_SELF)
    monkeypatch.setenv("FENICSBEAM_THREADS", "many")
    with pytest.raises(ValueError, match="FENICSBEAM_THREADS must be a whole number"):
        Solver(problem)
