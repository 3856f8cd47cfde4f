"""The half-angle wrappers (fenicsbeam.nodal): their slots with many problems alive at once,
and the nodal map's term D that the Newton matrix's wrappers add."""

import ctypes
import gc
import sys
from pathlib import Path

from mpi4py import MPI

import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.mesh
import numpy as np
import pytest
import ufl

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from test_planar import SCENES  # noqa: E402

from fenicsbeam import jit, nodal  # noqa: E402
from fenicsbeam.geometry import lagrange_element  # noqa: E402
from fenicsbeam.planar import PlanarProblem  # noqa: E402
from fenicsbeam.reduced import NodalMap  # noqa: E402
from fenicsbeam.solver import Solver, cache_dir, jit_options  # noqa: E402


def test_more_wrappers_than_one_library_holds():
    """Problems alive together need more than ``SLOTS`` wrappers: another copy of the library
    is loaded, the first and the last problem solve to the same answer, and the slots come
    back when the problems go."""
    alive = []
    free_before = len(nodal._LIBRARIES.free)
    loaded_before = len(nodal._LIBRARIES.loaded)
    while len(nodal._LIBRARIES.loaded) - loaded_before < 1 or len(alive) < 2:
        problem = PlanarProblem(SCENES["tilted_chain"](), rotation="half-angle")
        alive.append((problem, Solver(problem)))
        assert len(alive) < 100
    tips = []
    for problem, solver in (alive[0], alive[-1]):
        report = solver.solve()
        assert report.converged, report.message
        tips.append(problem.end_state(problem.scene.beams[-1].name, "end")[0])
    assert np.allclose(tips[0], tips[1], rtol=0, atol=1e-14)
    del alive, problem, solver
    gc.collect()
    assert len(nodal._LIBRARIES.free) >= max(free_before, nodal.SLOTS)


@pytest.mark.parametrize("tagged", [False, True])
def test_the_newton_matrix_kernels_add_d(tagged):
    """The chain rule's matrix on x is T^T J_y T + D, D_ii = -1/4 (c_i, s_i).(r_c, r_s)_i of a
    residual r in y: here a mass matrix J_y and a residual whose boundary integral the matrix
    lacks (its (c, s) rows there are not zero; over every boundary facet, or over the tagged
    end), against numpy on the assembled y forms."""
    comm = MPI.COMM_SELF
    mesh = dolfinx.mesh.create_interval(comm, 4, [0.0, 1.0])
    X = dolfinx.fem.functionspace(mesh, lagrange_element(1, (3,)))
    Y = dolfinx.fem.functionspace(mesh, lagrange_element(1, (4,)))
    x, y = dolfinx.fem.Function(X), dolfinx.fem.Function(Y)
    rng = np.random.default_rng(3)
    x.x.array[:] = rng.standard_normal(x.x.array.size)
    NodalMap(x.x.array, y.x.array)()
    du, v = ufl.TrialFunction(Y), ufl.TestFunction(Y)
    J_y = ufl.inner(du, v) * ufl.dx
    ds = ufl.ds
    if tagged:  # the end at x = 1 only, id 7
        end = dolfinx.mesh.locate_entities_boundary(mesh, 0, lambda p: np.isclose(p[0], 1.0))
        tags = dolfinx.mesh.meshtags(mesh, 0, end, np.full(len(end), 7, dtype=np.int32))
        ds = ufl.Measure("ds", domain=mesh, subdomain_data=tags)(7)
    r_y = (ufl.inner(y, v) + y[2] * y[3] * v[3]) * ufl.dx + (2.0 * v[2] - 3.0 * v[3]) * ds
    compiled = jit.compiled_forms([[J_y, r_y]], jit_options(), comm, twins=False)
    wrapped = nodal.chain_rule_forms(
        [J_y], compiled, [x], [y], [], comm, cache_dir(), {id(J_y): r_y}
    )  # fmt: skip
    J_x = dolfinx.fem.petsc.assemble_matrix(wrapped.forms[id(J_y)])
    J_x.assemble()
    M = dolfinx.fem.petsc.assemble_matrix(dolfinx.fem.form(J_y))
    M.assemble()
    r = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(r_y)).array
    nodes = x.x.array.size // 3
    c, s = y.x.array[2::4], y.x.array[3::4]
    T = np.zeros((4 * nodes, 3 * nodes))
    for i in range(nodes):
        T[4 * i, 3 * i] = T[4 * i + 1, 3 * i + 1] = 1.0
        T[4 * i + 2, 3 * i + 2], T[4 * i + 3, 3 * i + 2] = -0.5 * s[i], 0.5 * c[i]
    D = np.zeros(3 * nodes)
    D[2::3] = -0.25 * (c * r[2::4] + s * r[3::4])
    expected = T.T @ M[:, :] @ T + np.diag(D)
    assert np.abs(D).max() > 0.1  # (the boundary's part of D included)
    assert np.allclose(J_x[:, :], expected, rtol=0, atol=1e-13)


def test_a_wrappers_library_is_built_once_and_a_failure_says_why(tmp_path):
    """Generated C through ``clib.build_code``: one library per source; a failure gives the
    compiler's message and leaves nothing in the folder."""
    comm = MPI.COMM_SELF
    good = "int fenicsbeam_test_one(void) { return 1; }\n"
    first = nodal._build(comm, tmp_path, good, "fenicsbeam_test")
    assert first.exists() and nodal._build(comm, tmp_path, good, "fenicsbeam_test") == first
    assert ctypes.CDLL(str(first)).fenicsbeam_test_one() == 1
    failed = r"(?s)^JIT: .*fenicsbeam_test_\w+\.c .* failed:\n.*error"
    with pytest.raises(RuntimeError, match=failed):
        nodal._build(comm, tmp_path, "int broken(void) { return }\n", "fenicsbeam_test")
    assert sorted(p.name for p in tmp_path.iterdir()) == [first.name]
