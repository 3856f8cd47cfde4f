"""The band's block LU (fenicsbeam/band.py) against dense solves, PETSc's LU and its failures."""

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest

from fenicsbeam import band
from fenicsbeam.band import MAX_BLOCK, MAX_WIDTH, BandLU, bandwidth

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="the band's LU is serial")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """One folder for the compiled library of this module's tests."""
    return tmp_path_factory.mktemp("band")


def banded(n: int, bs: int, width: int, seed: int = 0) -> np.ndarray:
    """A dense block-banded matrix whose diagonal blocks need row pivoting (zero diagonals).

    Each diagonal block is a row permutation of a dominant block, so its own diagonal holds
    zeros; the blocks off the diagonal are small, so that no pivoting across blocks is needed.
    """
    rng = np.random.default_rng(seed)
    A = np.zeros((n * bs, n * bs))
    for i in range(n):
        for j in range(max(0, i - width), min(n, i + width + 1)):
            block = rng.uniform(-0.5, 0.5, (bs, bs)) / (2 * width + 1)
            if i == j:
                block = (block + 4 * np.eye(bs))[np.roll(np.arange(bs), 1)]
                if bs > 1:
                    block[np.diag_indices(bs)] = 0.0
            A[i * bs : (i + 1) * bs, j * bs : (j + 1) * bs] = block
    return A


def with_holes(A: np.ndarray, bs: int, width: int) -> np.ndarray:
    """``A`` with zero blocks inside its band: in every other row, its first, its last and
    the one left of the diagonal. Blocks that the LU fills, and blocks that stay zero, as a
    P2 or P3 beam's do (the odd rows keep the band's width)."""
    n = A.shape[0] // bs
    for i in range(0, n, 2):
        for j in (i - width, i - 1, i + width):
            if 0 <= j < n:
                A[i * bs : (i + 1) * bs, j * bs : (j + 1) * bs] = 0.0
    return A


def baij(A: np.ndarray, bs: int) -> PETSc.Mat:
    """``A`` as a PETSc SeqBAIJ matrix of its nonzero blocks."""
    n = A.shape[0] // bs
    blocks = A.reshape(n, bs, n, bs).transpose(0, 2, 1, 3)
    nonzero = (blocks != 0).any(axis=(2, 3))  # (NaN blocks too)
    M = PETSc.Mat().createBAIJ(A.shape, bs, nnz=nonzero.sum(axis=1).astype(np.int32),
                               comm=MPI.COMM_SELF)  # fmt: skip
    for i, j in zip(*np.nonzero(nonzero), strict=True):
        M.setValuesBlocked([i], [j], blocks[i, j])
    M.assemble()
    return M


def solver(M: PETSc.Mat, folder, threads: int | None = None) -> PETSc.KSP:
    ksp = PETSc.KSP().create(MPI.COMM_SELF)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("python")
    pc.setPythonContext(BandLU(folder, threads))
    ksp.setOperators(M)
    return ksp


def solves_twice(ksp: PETSc.KSP, M: PETSc.Mat, A: np.ndarray, b: np.ndarray, tol: float):
    """``ksp`` solves as the dense LU of ``A`` does, and again once ``M`` is scaled by 3 (a
    new factorisation in the same pattern)."""
    x = M.createVecRight()
    for scale in (1.0, 3.0):
        ksp.solve(PETSc.Vec().createWithArray(b), x)
        expected = np.linalg.solve(scale * A, b)
        assert np.abs(x.array - expected).max() < tol * np.abs(expected).max()
        M.scale(3.0)
        ksp.setOperators(M)


@pytest.mark.parametrize(
    ("bs", "width"), [*((bs, 1) for bs in range(1, MAX_BLOCK + 1)), (5, 2), (8, 3)]
)
def test_the_band_solves_as_a_dense_lu(folder, bs, width):
    """Each block size's specialisation, bandwidths of 1-3, row pivoting inside the blocks."""
    n = 40
    A = banded(n, bs, width, seed=bs + 10 * width)
    assert bs == 1 or np.count_nonzero(np.diag(A) == 0) == n * bs  # pivoting is needed
    M = baij(A, bs)
    b = np.random.default_rng(1).uniform(-1, 1, n * bs)
    ksp = solver(M, folder)
    x = M.createVecRight()
    ksp.solve(PETSc.Vec().createWithArray(b), x)
    assert ksp.getConvergedReason() > 0
    context = ksp.getPC().getPythonContext()
    assert context._fallback is None and context.width == width
    expected = np.linalg.solve(A, b)
    assert np.abs(x.array - expected).max() < 1e-13 * np.abs(expected).max()


def _factor_and_solve(folder, A: np.ndarray, bs: int, split: int, threads: int, b: np.ndarray):
    """``band.c`` called directly on ``A`` with this split: (its return, the solution)."""
    M = baij(A, bs)
    ia, ja = (np.ascontiguousarray(v, dtype=np.int32) for v in M.getRowIJ(compressed=True))
    n, width = len(ia) - 1, bandwidth(ia, ja)
    rows = np.repeat(np.arange(n), np.diff(ia))
    blocks = A.reshape(n, bs, n, bs).transpose(0, 2, 1, 3)[rows, ja]
    values = np.ascontiguousarray(blocks.transpose(0, 2, 1)).ravel()  # (column major)
    F = np.full(n * (2 * width + 1) * bs * bs, np.nan)
    pivots = np.zeros(n * bs, np.int32)
    nonzero = np.full(n * (2 * width + 1), 7, np.uint8)  # (set by the factorisation)
    lib = band.library(folder, bs)
    shape = (n, width, split, threads)
    code = lib.band_factor(*shape, None, None, ia.ctypes.data, ja.ctypes.data,
                           values.ctypes.data, F.ctypes.data, pivots.ctypes.data,
                           nonzero.ctypes.data)  # fmt: skip
    x = np.full(n * bs, np.nan)
    lib.band_solve(*shape, None, F.ctypes.data, pivots.ctypes.data, nonzero.ctypes.data,
                   b.ctypes.data, x.ctypes.data, None)  # fmt: skip
    return code, x


@pytest.mark.parametrize(
    ("bs", "width", "holes"),
    [(1, 1, False), (3, 2, False), (8, 1, False), (8, 3, False), (2, MAX_WIDTH, False),
     (3, 2, True), (8, 3, True), (2, MAX_WIDTH, True)],
)  # fmt: skip
def test_both_ends_at_once_solve_as_a_dense_lu(folder, bs, width, holes):
    """Every split of the rows into a top, a separator and a bottom, on one thread or two,
    solves as the dense LU does (the split 0: all bottom; n: all top, the one-ended LU),
    also with zero blocks inside the band (skipped by the elimination where they stay zero)."""
    n = 3 * width + 9
    A = banded(n, bs, width, seed=3 + bs)
    if holes:
        A = with_holes(A, bs, width)
    b = np.random.default_rng(4).uniform(-1, 1, n * bs)
    expected = np.linalg.solve(A, b)
    for split in range(n + 1):
        for threads in (1, 2):
            code, x = _factor_and_solve(folder, A, bs, split, threads, b)
            assert code == 0
            assert np.abs(x - expected).max() < 1e-13 * np.abs(expected).max(), (split, threads)


def test_both_ends_at_once_report_the_failing_row(folder):
    """A zero row in the bottom (rows 11-29), in the top (0-9) and the bottom: the top's;
    in the separator (row 10): its; in the separator and the bottom: the bottom's (the
    separator comes after the ends)."""
    n, bs = 30, 8
    b = np.ones(n * bs)
    for rows, expected in (((20,), 20), ((20, 4), 4), ((10,), 10), ((10, 25), 25)):
        A = banded(n, bs, 1)
        for row in rows:
            A[8 * row + 3, :] = 0.0
        for threads in (1, 2):
            code, _ = _factor_and_solve(folder, A, bs, 10, threads, b)
            assert (code - 1) // bs == expected, (rows, threads, code)
    A = banded(n, bs, 1)
    A[8 * 27 + 2, 8 * 27 + 4] = np.inf
    assert _factor_and_solve(folder, A, bs, 10, 2, b)[0] == 27 * bs + 1


def test_the_pc_takes_both_ends_on_two_threads(folder, monkeypatch):
    """From THREAD_ROWS rows with two threads; a new matrix of the pattern factorised again."""
    monkeypatch.setattr(band, "THREAD_ROWS", {"factor": 20, "solve": 20})
    A = banded(30, 8, 1, seed=5)
    M = baij(A, 8)
    ksp = solver(M, folder, threads=2)
    solves_twice(ksp, M, A, np.random.default_rng(6).uniform(-1, 1, 240), 1e-13)
    context = ksp.getPC().getPythonContext()
    assert context._shape == context._solve_shape == (30, 1, 14, 2)
    viewer = PETSc.Viewer().createASCII(str(folder / "view2.txt"), comm=MPI.COMM_SELF)
    ksp.view(viewer)
    viewer.destroy()
    assert "both ends at once (split at row 14)" in (folder / "view2.txt").read_text()


def test_a_new_matrix_of_the_same_pattern_is_factorised_again(folder):
    """The pattern is read once; new values are factorised at each set-up."""
    A = banded(30, 8, 1)
    M = baij(A, 8)
    ksp = solver(M, folder)
    b = PETSc.Vec().createWithArray(np.ones(240))
    x = M.createVecRight()
    ksp.solve(b, x)
    M.scale(2.0)
    ksp.setOperators(M)
    ksp.solve(b, x)
    assert np.abs(x.array - np.linalg.solve(2 * A, np.ones(240))).max() < 1e-13


@pytest.mark.parametrize("bs", [3, 8])
def test_blocks_missing_from_the_band_are_zeros(folder, bs):
    """Blocks of the band that the matrix does not store (first, middle and last of a row)
    are zeros of the factor, whatever its storage held before."""
    n, width = 30, 3
    A = with_holes(banded(n, bs, width, seed=7), bs, width)
    M = baij(A, bs)
    ksp = solver(M, folder)
    ksp.setUp()
    context = ksp.getPC().getPythonContext()
    full = n * (2 * width + 1) - width * (width + 1)  # the band's blocks
    assert context.width == width and len(context.ja) < full - n // 2
    context.F[:] = np.nan  # the factor's storage as a failed factorisation would leave it
    M.assemble()
    ksp.setOperators(M)  # (the same pattern: factorised again in the same storage)
    b = np.random.default_rng(2).uniform(-1, 1, n * bs)
    x = M.createVecRight()
    ksp.solve(PETSc.Vec().createWithArray(b), x)
    expected = np.linalg.solve(A, b)
    assert np.abs(x.array - expected).max() < 1e-13 * np.abs(expected).max()


def test_a_zero_pivot_fails_the_factorisation(folder):
    """A singular diagonal block (a node with no stiffness): PETSc's zero-pivot reason."""
    A = banded(20, 8, 1)
    A[8 * 5 + 3, :] = 0.0  # a zero row in block 5
    M = baij(A, 8)
    ksp = solver(M, folder)
    x = M.createVecRight()
    ksp.solve(PETSc.Vec().createWithArray(np.ones(160)), x)
    assert ksp.getConvergedReason() == PETSc.KSP.ConvergedReason.DIVERGED_PCSETUP_FAILED
    assert ksp.getPC().getFailedReason() == PETSc.PC.FailedReason.FACTOR_NUMERIC_ZEROPIVOT
    assert np.isinf(x.array).all()  # (as PETSc's PCApply of a failed factorisation)


def test_a_non_finite_entry_fails_the_factorisation(folder):
    A = banded(20, 8, 1)
    A[8 * 7 + 2, 8 * 7 + 4] = np.nan
    M = baij(A, 8)
    ksp = solver(M, folder)
    ksp.solve(PETSc.Vec().createWithArray(np.ones(160)), M.createVecRight())
    assert ksp.getConvergedReason() == PETSc.KSP.ConvergedReason.DIVERGED_PCSETUP_FAILED


def test_a_wide_matrix_goes_to_petscs_lu(folder):
    """Blocks farther than MAX_WIDTH from the diagonal in any order (the first node coupled
    to every other): PETSc's block LU, the same answer."""
    n, bs = 30, 3
    A = banded(n, bs, 1)
    A[:bs, bs:] = 0.01  # an arrow: a band of n / 2 blocks at least in any order
    A[bs:, :bs] = 0.01
    M = baij(A, bs)
    ia, ja = M.getRowIJ(symmetric=False, compressed=True)
    assert bandwidth(ia, ja) == n - 1 > MAX_WIDTH
    ksp = solver(M, folder)
    x = M.createVecRight()
    b = np.linspace(-1, 1, n * bs)
    ksp.solve(PETSc.Vec().createWithArray(b), x)
    assert ksp.getPC().getPythonContext()._fallback is not None
    assert np.abs(x.array - np.linalg.solve(A, b)).max() < 1e-12


@pytest.mark.parametrize(("bs", "width"), [(8, 2), (3, 3)])
def test_nodes_out_of_order_are_put_in_a_band(folder, bs, width):
    """A banded matrix with its nodes shuffled (a band of nearly n blocks), and a ring (the
    last node coupled to the first): reordered by reverse Cuthill-McKee into a band of at
    most 2 width blocks, solved as the dense LU does; again after new values."""
    n = 40
    A = banded(n, bs, width, seed=11)
    shuffle = np.random.default_rng(12).permutation(n)
    dofs = (shuffle[:, None] * bs + np.arange(bs)).ravel()
    ring = banded(n, bs, 1, seed=13)
    ring[:bs, -bs:] = ring[-bs:, :bs] = 0.01 * np.eye(bs)
    for matrix, at_most in ((A[np.ix_(dofs, dofs)], 2 * width), (ring, 2)):
        M = baij(matrix, bs)
        ia, ja = M.getRowIJ(symmetric=False, compressed=True)
        assert bandwidth(ia, ja) > MAX_WIDTH
        ksp = solver(M, folder)
        solves_twice(ksp, M, matrix, np.random.default_rng(14).uniform(-1, 1, n * bs), 1e-12)
        context = ksp.getPC().getPythonContext()
        assert context._fallback is None and context.perm is not None
        assert context.width <= at_most


def test_the_library_is_compiled_once_into_its_folder(tmp_path):
    """One shared library per source and compiler, named by their hash."""
    A = banded(10, 4, 1)
    for _ in range(2):
        ksp = solver(baij(A, 4), tmp_path)
        ksp.solve(PETSc.Vec().createWithArray(np.ones(40)), PETSc.Vec().createSeq(40))
    built = list(tmp_path.glob("libfenicsbeam_band4_*.so"))
    assert len(built) == 1 and not [p for p in tmp_path.iterdir() if p.is_dir()]


def test_ksp_view_names_the_band(folder):
    ksp = solver(baij(banded(10, 8, 1), 8), folder)
    ksp.setUp()
    viewer = PETSc.Viewer().createASCII(str(folder / "view.txt"), comm=MPI.COMM_SELF)
    ksp.view(viewer)
    viewer.destroy()
    assert "the band's block LU: 10 block rows of 8, a band of 1 blocks" in (
        folder / "view.txt"
    ).read_text()


def test_a_failed_compile_says_why(tmp_path, monkeypatch):
    """The compiler's own message, and nothing left in the folder."""
    broken = tmp_path / "band.c"
    broken.write_text("int band_factor(void) { return }\n")
    monkeypatch.setattr(band, "_SOURCE", broken)
    with pytest.raises(RuntimeError, match=r"(?s)-DBLOCK_SIZE=8 .* failed:\n.*error"):
        band.library(tmp_path / "cache", 8)
    assert not list((tmp_path / "cache").iterdir())
