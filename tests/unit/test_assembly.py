"""The SNES callbacks (fenicsbeam.assembly) against DOLFINx's, bit for bit."""

import sys
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem.petsc
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from test_planar import SCENES  # noqa: E402

from fenicsbeam.planar import PlanarProblem  # noqa: E402
from fenicsbeam.problem import BeamProblem  # noqa: E402
from fenicsbeam.solver import Solver  # noqa: E402

PROBLEMS = {
    "3d": BeamProblem,
    "half-angle": lambda scene: PlanarProblem(scene, rotation="half-angle"),
}


def _u(solver: Solver):
    """Newton's unknowns as the NonlinearProblem holds them (a list for blocks)."""
    blocks = solver._nlp.b.getAttr("_blocks")
    return solver.problem.unknowns if blocks is not None else solver.problem.unknowns[0]


def _matrix(solver: Solver) -> PETSc.Mat:
    """A new matrix of the Newton matrix's layout and type."""
    blocked = solver._nlp.b.getAttr("_blocks") is not None
    return dolfinx.fem.petsc.create_matrix(solver.J, kind="mpi" if blocked else "baij")


def _perturbed(solver: Solver) -> PETSc.Vec:
    """Newton's unknowns moved off the reference state, the same on any number of ranks
    (and the half-angle forms' y synchronised with them)."""
    x = solver._nlp.x.duplicate()
    dolfinx.fem.petsc.assign(_u(solver), x)
    lo, hi = x.getOwnershipRange()
    with x.localForm() as local:  # (owned entries first)
        local.array[: hi - lo] += 0.03 * np.sin(np.arange(lo, hi))
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    dolfinx.fem.petsc.assign(x, _u(solver))
    solver.problem.sync()
    return x


def _dolfinx_residual(solver: Solver, x: PETSc.Vec) -> PETSc.Vec:
    nlp, problem = solver._nlp, solver.problem
    b = nlp.b.duplicate()
    blocks = nlp.b.getAttr("_blocks")
    dolfinx.fem.petsc.assemble_residual(
        None, x, b, _u(solver), solver.F, solver.J, problem.bcs, blocks
    )
    return b


def _dolfinx_matrix(solver: Solver, x: PETSc.Vec) -> PETSc.Mat:
    problem = solver.problem
    A = _matrix(solver)
    dolfinx.fem.petsc.assemble_jacobian(None, x, A, None, _u(solver), solver.J, None, problem.bcs)
    return A


def _compare(solver: Solver, x: PETSc.Vec) -> PETSc.Vec:
    """The installed callbacks' residual and matrix at ``x`` against DOLFINx's; our residual.

    (For the half-angle problem: the chain-rule forms' part, without D.) The residuals come
    first: with the "mip" tangent the Newton matrix moves the predictor on, and the
    residual's lifting assembles the matrix's forms, which read it.
    """
    callbacks = solver._callbacks
    b = solver._nlp.b.duplicate()
    callbacks.residual(solver.snes, x, b)
    b_ref = _dolfinx_residual(solver, x)
    assert np.array_equal(b.array_r, b_ref.array_r)
    A = _matrix(solver)
    callbacks.jacobian(solver.snes, x, A, A)
    A_ref = _dolfinx_matrix(solver, x)
    for part, part_ref in zip(A.getValuesCSR(), A_ref.getValuesCSR(), strict=True):
        assert np.array_equal(part, part_ref)
    return b


@pytest.mark.mpi
@pytest.mark.parametrize("kind", sorted(PROBLEMS))
@pytest.mark.parametrize("name", ["elastica", "report_chain"])
def test_callbacks_are_dolfinx_s(name, kind):
    """One form (elastica) and blocks (the chain): the same residual and matrix as DOLFINx's
    callbacks, at a state that violates the Dirichlet conditions (lifted) and at one that
    satisfies them (not lifted)."""
    problem = PROBLEMS[kind](SCENES[name]())
    solver = Solver(problem)
    problem.set_load_factor(0.7)
    x = _perturbed(solver)
    b = _compare(solver, x)
    assert solver._callbacks._gaps(x, b)[1]  # the perturbation moved constrained dofs
    assert b.norm() > 0
    # on the conditions: then the lifting is zero and is skipped
    blocks = solver._nlp.b.getAttr("_blocks")
    bcs = (
        dolfinx.fem.petsc._bcs_by_block(
            dolfinx.fem.petsc._extract_function_spaces(solver.F), problem.bcs
        )
        if blocks is not None
        else problem.bcs
    )
    if blocks is not None:
        x.setAttr("_blocks", blocks)
    dolfinx.fem.petsc.set_bc(x, bcs)
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    b = _compare(solver, x)
    assert not solver._callbacks._gaps(x, b)[1]


@pytest.mark.mpi
def test_callbacks_follow_a_changed_list_of_conditions():
    """An end stop replaces a condition in the list the SNES holds: the callbacks take the new
    one (a stale list would leave the stop's multiplier row free or fixed wrongly)."""
    problem = BeamProblem(SCENES["end_stop"]())
    solver = Solver(problem)
    problem.set_load_factor(1.0)
    x = _perturbed(solver)
    _compare(solver, x)  # the callbacks' layout made for the first list
    problem.set_stop(0, 0.1)
    _compare(solver, x)
    problem.set_stop(0, None)
    _compare(solver, x)
    assert MPI.COMM_WORLD.allreduce(len(problem.bcs)) > 0


def _entries(A: PETSc.Mat) -> dict[tuple[int, int], float]:
    """The nonzero entries of this rank's rows, by global (row, column)."""
    indptr, cols, values = A.getValuesCSR()
    lo, _ = A.getOwnershipRange()
    rows = lo + np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    keep = values != 0
    return dict(zip(zip(rows[keep], cols[keep], strict=True), values[keep], strict=True))


def _row_lengths(A: PETSc.Mat) -> np.ndarray:
    indptr, _, _ = A.getValuesCSR()
    return np.diff(indptr)


def _chain(n: int):
    """N beams of 4 elements along x, revolute joints with springs, a tip force."""
    from fenicsbeam.scene import Beam, Joint, Load, Scene, Section, Support

    section = Section(EA=1e4, GA1=1e4, GA2=1e4, GJ=10.0, EI1=10.0, EI2=10.0)
    beams = tuple(Beam(f"b{i}", 4, (i, 0, 0), section, end=(i + 1, 0, 0)) for i in range(n))
    joints = tuple(
        Joint(f"j{i}", "revolute", f"b{i}", f"b{i + 1}", axis=(0, 0, 1.0), stiffness=5.0)
        for i in range(n - 1)
    )
    load = Load(f"b{n - 1}", "end", force=(0, 0.05, 0.01))
    return Scene(beams, (Support("b0", "start", "clamp"),), (load,), joints)


@pytest.mark.mpi
@pytest.mark.parametrize(
    "problem",
    [
        pytest.param(lambda: BeamProblem(SCENES["report_chain"]()), id="report-chain-3d"),
        pytest.param(
            lambda: PlanarProblem(SCENES["report_chain"](), rotation="half-angle"),
            id="report-chain-half-angle",
        ),
        pytest.param(lambda: BeamProblem(_chain(12)), id="12-beam-chain"),
    ],
)
def test_the_matrix_holds_the_entries_the_forms_touch(problem):
    """The Newton matrix made from the integrals (assembly.create_matrix) has every nonzero of
    the same assembly into DOLFINx's matrix, with the same value to the last bit, and stores
    fewer entries: none of the dense rows that DOLFINx 0.11's pattern of the joints' facet
    integrals gives each group's first node. A nonzero written outside it is an error."""
    problem = problem()
    solver = Solver(problem)
    problem.set_load_factor(0.7)
    x = _perturbed(solver)
    A = solver._nlp.A
    solver._callbacks.jacobian(solver.snes, x, A, A)
    A_ref = _dolfinx_matrix(solver, x)
    ours, theirs = _entries(A), _entries(A_ref)
    assert len(theirs) > 0
    assert ours == theirs
    stored = MPI.COMM_WORLD.allreduce(A.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"])
    stored_ref = MPI.COMM_WORLD.allreduce(A_ref.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"])
    assert stored < stored_ref
    # a row couples a node with the nodes of its cells (2p + 1 at most), at a joint also with
    # the other beam's cell (p + 1) and the joint's multipliers
    p = problem.scene.solver.degree
    spaces = [u.function_space.dofmap for u in problem.unknowns]
    G = len(problem.groups)
    node = max(d.index_map_bs for d in spaces[:G])
    bound = (3 * p + 2) * node + sum(d.index_map_bs for d in spaces[G:])
    assert _row_lengths(A).max(initial=0) <= bound
    # outside the pattern: a nonzero is an error, a zero is ignored
    lo, hi = A.getOwnershipRange()
    far = (lo + A.getSize()[1] // 2) % A.getSize()[1]
    if hi > lo and (lo, far) not in ours:
        A.setValue(lo, far, 0.0, addv=PETSc.InsertMode.ADD)
        with pytest.raises(PETSc.Error):
            A.setValue(lo, far, 1.0, addv=PETSc.InsertMode.ADD)


@pytest.mark.mpi
def test_the_matrix_is_not_made_without_the_maps_to_the_spaces_meshes():
    """Without the entity maps from the integration mesh to the groups' submeshes the
    integrals' cells cannot be mapped: no matrix (the solver keeps DOLFINx's)."""
    from fenicsbeam.assembly import create_matrix

    solver = Solver(BeamProblem(SCENES["report_chain"]()))
    assert create_matrix(solver.J, []) is None
    A = create_matrix(solver.J, solver.problem.entity_maps)
    assert A is not None and A.getSize() == solver._nlp.A.getSize()


@pytest.mark.mpi
@pytest.mark.parametrize("name", ["report_chain", "end_stop", "hanging_chain", "odd_joints"])
def test_block_local_to_global_maps_are_dolfinx_s(name):
    """``block_lgmaps`` numbers a block matrix's rows and columns as DOLFINx's
    ``create_matrix`` does (owned unknowns rank after rank and block after block, ghosts at
    their owners' numbers), so the solver need not make DOLFINx's matrix for them."""
    from fenicsbeam.assembly import block_lgmaps

    solver = Solver(BeamProblem(SCENES[name]()))
    spaces = dolfinx.fem.petsc._extract_function_spaces
    ours = block_lgmaps(spaces(solver.J, 0), spaces(solver.J, 1))
    theirs = dolfinx.fem.petsc.create_matrix(solver.J, kind="mpi").getLGMap()
    for a, b in zip(ours, theirs, strict=True):
        assert np.array_equal(a.getIndices(), b.getIndices())
    assert np.array_equal(solver._nlp.A.getLGMap()[0].getIndices(), ours[0].getIndices())


def test_csr_of_sorted_entries():
    """``_csr`` gives each row's columns in order, empty rows (first and last too) included."""
    from fenicsbeam.assembly import _csr

    rng = np.random.default_rng(3)
    nrows, ncols = 9, 6
    dense = rng.random((nrows, ncols)) < 0.4
    dense[[0, 4, nrows - 1]] = False
    r, c = np.nonzero(dense)
    starts, columns = _csr((r * ncols + c).astype(np.int64), nrows, ncols)
    assert starts.tolist() == np.concatenate([[0], np.cumsum(dense.sum(axis=1))]).tolist()
    for i in range(nrows):
        assert columns[starts[i] : starts[i + 1]].tolist() == np.flatnonzero(dense[i]).tolist()


@pytest.mark.mpi
@pytest.mark.parametrize("name", ["report_chain", "odd_joints", "12-beam chain"])
def test_the_pattern_does_not_depend_on_the_partition(name):
    """The Newton matrix stores as many entries on all ranks together as on one: the ranks'
    preallocation (rows counted at their owners, ghost rows' entries sent there) makes the
    serial pattern, no entry more or less."""
    scene = _chain(12) if name == "12-beam chain" else SCENES[name]()
    stored = []
    for comm in (MPI.COMM_WORLD, MPI.COMM_SELF):
        solver = Solver(BeamProblem(scene, comm))  # (it owns the matrix: keep it)
        info = solver._nlp.A.getInfo(PETSc.Mat.InfoType.LOCAL)
        assert info["nz_used"] > 0
        stored.append(comm.allreduce(int(info["nz_used"])))
    assert stored[0] == stored[1]
