"""Forms equal up to the names of their data (fenicsbeam.canonical): one module, same numbers."""

import sys
from pathlib import Path

from mpi4py import MPI

import dolfinx.fem
import dolfinx.jit
import numpy as np
import pytest
import ufl

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from test_assembly import PROBLEMS, _matrix, _perturbed  # noqa: E402
from test_planar import SCENES  # noqa: E402

import fenicsbeam  # noqa: E402
import fenicsbeam.jit  # noqa: E402
from fenicsbeam.canonical import Numbering, _graph, _labels, labels  # noqa: E402
from fenicsbeam.signature import Nodes  # noqa: E402
from fenicsbeam.solver import Solver, discretise, jit_options  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "meshes"


def _forms(problem) -> dict[str, ufl.Form]:
    """A problem's residual blocks and Newton blocks, by name (F0, ..., J01, ...)."""
    F = problem.residual()
    J = problem.jacobian(F)
    named = {f"F{i}": f for i, f in enumerate(F)}
    named |= {f"J{i}{j}": b for i, row in enumerate(J) for j, b in enumerate(row) if b is not None}
    return named


@pytest.mark.parametrize("name", ["lee_frame", "three_link_arm"])
def test_a_chain_s_two_groups_are_twins(name: str, monkeypatch) -> None:
    """Group 1's forms are group 0's up to the names of their data (3D with the exact tangent,
    and planar): one module computes both; the set-up compiles no two forms (or pieces) of
    one key."""
    scene = fenicsbeam.load_scene(MESHES / f"{name}.toml")
    forms = _forms(discretise(scene, MPI.COMM_WORLD))
    keys = {n: labels(f).key for n, f in forms.items()}  # type: ignore[union-attr]
    for a, b in (("F0", "F1"), ("J00", "J11"), ("J01", "J10"), ("J02", "J12"), ("J20", "J21")):
        assert keys[a] == keys[b], (a, b)
    assert len(set(keys.values())) == 7
    handed: list[ufl.Form] = []  # (the forms handed to the JIT, and those it compiles)
    compiled: list[ufl.Form] = []
    forms_of, names = fenicsbeam.jit.compiled_forms, fenicsbeam.jit._module_names
    monkeypatch.setattr(
        fenicsbeam.jit,
        "compiled_forms",
        lambda parts, *args, **kw: handed.extend(sum(parts, [])) or forms_of(parts, *args, **kw),
    )
    monkeypatch.setattr(
        fenicsbeam.jit,
        "_module_names",
        lambda part, *args: compiled.extend(part) or names(part, *args),
    )
    Solver(discretise(scene, MPI.COMM_WORLD))
    # (in 3D, forms are compiled in pieces: fenicsbeam.jit.pieces)
    distinct = {labels(f).key for f in compiled}  # type: ignore[union-attr]
    assert len(distinct) == len(compiled) <= len(handed) - 3


@pytest.mark.parametrize("name", ["lee_frame", "report_chain", "three_link_arm"])
def test_labels_of_shared_nodes_are_each_form_s_own(name: str) -> None:
    """Labels made with one :class:`Nodes` for all of a set-up's forms and their pieces (as
    the JIT makes them) are those each form makes alone: key, data in order, subdomains."""
    forms = list(_forms(discretise(fenicsbeam.load_scene(MESHES / f"{name}.toml"))).values())
    forms += [p for f in forms for p in fenicsbeam.jit.pieces(f)]  # (labels cached on each)
    nodes = Nodes()
    shared = [_labels(f, nodes) for f in forms]
    alone = [_labels(f, None) for f in forms]
    assert all(a is not None for a in alone)
    if name == "lee_frame":  # (what sharing saves: the forms' graphs share most nodes)
        walked = sum(len(_graph([i.integrand() for i in f.integrals()]).codes) for f in forms)
        assert walked > 2 * len(nodes._codes)  # (the distinct nodes, walked once)
    assert len({a.key for a in alone}) > 3  # type: ignore[union-attr]
    for a, b in zip(alone, shared, strict=True):
        assert b is not None and a is not None
        assert (a.key, a.coefficients, a.constants, a.subdomains) == (
            b.key, b.coefficients, b.constants, b.subdomains,
        )  # fmt: skip
        assert list(a.numbers.items()) == list(b.numbers.items())


def test_labels_hold_the_structure_not_the_names() -> None:
    """Group 1's Newton block with its two joint ids swapped is still group 0's twin (the ids
    are names); with one integral changed, or another quadrature, it is not."""
    forms = _forms(discretise(fenicsbeam.load_scene(MESHES / "lee_frame.toml"), MPI.COMM_WORLD))
    J00, J11 = forms["J00"], forms["J11"]
    swap = {0: 1, 1: 0}

    def remade(change) -> ufl.Form:
        return ufl.Form([change(itg) for itg in J11.integrals()])

    def ids(itg):
        if itg.integral_type() != "interior_facet":
            return itg
        return itg.reconstruct(subdomain_id=swap[itg.subdomain_id()])

    def doubled(itg):
        if itg.integral_type() != "interior_facet" or itg.subdomain_id() != 0:
            return itg
        return itg.reconstruct(2 * itg.integrand())

    def quadrature(itg):
        if itg.integral_type() != "cell":
            return itg
        return itg.reconstruct(metadata={**itg.metadata(), "quadrature_degree": 5})

    key = labels(J00).key  # type: ignore[union-attr]
    assert labels(remade(ids)).key == key  # type: ignore[union-attr]
    for change in (doubled, quadrature):
        assert labels(remade(change)).key != key  # type: ignore[union-attr]
    assert labels(ufl.Form((ufl.Constant(J00.ufl_domain()) * ufl.dx).integrals())) is None


def test_a_numbering_is_read_back() -> None:
    """The index's line of a numbering gives it back; a line not well formed gives none."""
    forms = _forms(discretise(fenicsbeam.load_scene(MESHES / "lee_frame.toml"), MPI.COMM_WORLD))
    for form in forms.values():
        numbering = labels(form).numbering(form)  # type: ignore[union-attr]
        assert Numbering.parse(numbering.text()) == numbering
    for bad in ("", "c=1;k=;s=", "c=1;k=0;s=cell:0", "c=a;k=0;s=", "c=;k=;s=volume:0:0"):
        assert Numbering.parse(bad) is None


def _without_labels(monkeypatch) -> None:
    """The JIT as without fenicsbeam.canonical: every form its own module."""
    monkeypatch.setattr(fenicsbeam.jit, "labels", lambda form, nodes=None: None)
    monkeypatch.setattr(fenicsbeam.jit, "stored", lambda form: None)


def _residual(solver: Solver, x) -> np.ndarray:
    """The solver's callbacks' residual at ``x``."""
    b = solver._nlp.b.duplicate()
    solver._callbacks.residual(solver.snes, x, b)
    return b.array_r.copy()


def _newton_matrix(solver: Solver, x) -> list[np.ndarray]:
    """The solver's callbacks' Newton matrix at ``x`` (its CSR arrays), the "mip" predictor
    moved on from the anchored state."""
    solver.problem.predictor.restart()
    A = _matrix(solver)
    solver._callbacks.jacobian(solver.snes, x, A, A)
    return [a.copy() for a in A.getValuesCSR()]


@pytest.mark.mpi
@pytest.mark.parametrize(
    ("name", "kind"),
    [("hanging_chain", "3d"), ("hanging_chain", "half-angle"), ("report_chain", "3d")],
)
def test_a_twin_computes_what_its_own_module_does(name: str, kind: str, monkeypatch) -> None:
    """A chain whose groups are twins (3D, and planar through the half-angle chain rule), and
    one whose groups' beams only are (the report chain: one group is its joint's parent,
    the other its child; in 3D its forms are joined from pieces): the residual and Newton
    matrix made with one module per pair of twins are those made with every form's own
    module, to the last bit, at a state off the reference one."""
    monkeypatch.setenv("FENICSBEAM_RECIPES", "off")  # (the second solver takes other modules)
    problem = PROBLEMS[kind](SCENES[name]())
    shared = Solver(problem)
    _without_labels(monkeypatch)
    own = Solver(problem)
    monkeypatch.undo()
    problem.set_load_factor(0.7)
    x = _perturbed(shared)
    b, b_own = _residual(shared, x), _residual(own, x)  # (both before a matrix moves "mip" on)
    assert np.linalg.norm(b) > 0
    assert np.array_equal(b, b_own)
    for part, part_own in zip(_newton_matrix(shared, x), _newton_matrix(own, x), strict=True):
        assert np.array_equal(part, part_own)


def test_a_module_made_from_a_twin_serves_the_other(monkeypatch) -> None:
    """A joint block (group 1's residual by group 0's unknowns) compiled alone, then its twin
    (group 0's by group 1's) found through the index in its module: the twin assembles as
    DOLFINx's form of its own module does, though the two number their data differently."""
    problem = PROBLEMS["3d"](SCENES["odd_joints"]())
    forms = _forms(problem)
    first, twin = forms["J10"], forms["J01"]
    jit, maps, comm = jit_options(), problem.entity_maps, MPI.COMM_WORLD
    fenicsbeam.jit.compiled_forms([[first]], jit, comm)
    (made,) = fenicsbeam.jit.forms([twin], [[twin]], jit, maps, comm)
    numberings = [labels(f).numbering(f) for f in (first, twin)]  # type: ignore[union-attr]
    assert numberings[0] != numberings[1]
    _without_labels(monkeypatch)
    ((own_ufcx,), own_module, _) = fenicsbeam.jit.compile_parts(comm, [[twin]], jit)[0]
    assert own_module is not made.module  # (the first form's module served the twin)
    monkeypatch.setattr(dolfinx.jit, "ffcx_jit", lambda *a, **k: (own_ufcx, own_module, None))
    reference = dolfinx.fem.form(twin, entity_maps=maps)  # (DOLFINx's own way)
    monkeypatch.undo()
    A, A_ref = (dolfinx.fem.assemble_matrix(a) for a in (made, reference))
    A.scatter_reverse()
    A_ref.scatter_reverse()
    assert np.array_equal(A.indptr, A_ref.indptr) and np.array_equal(A.indices, A_ref.indices)
    assert np.abs(A.data).max() > 0
    assert np.array_equal(A.data, A_ref.data)


def test_a_form_is_joined_from_pieces_only_where_dolfinx_takes_it() -> None:
    """A form of beams' and joints' integrals comes in two pieces, unless the joined form
    would hold more coefficients than DOLFINx 0.11 indexes (int8), or has one kind only."""
    import dolfinx.mesh

    msh = dolfinx.mesh.create_interval(MPI.COMM_SELF, 2, [0.0, 1.0])
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1))
    v = ufl.TestFunction(V)

    def form(count: int) -> ufl.Form:
        fs = [dolfinx.fem.Function(V) for _ in range(count)]
        beams = sum(f * v for f in fs) * ufl.dx(0)
        joints = sum(f("+") * v("+") for f in fs) * ufl.dS(0)
        return ufl.Form((beams + joints).integrals())

    assert [len(p.integrals()) for p in fenicsbeam.jit.pieces(form(60))] == [1, 1]
    assert len(fenicsbeam.jit.pieces(form(70))) == 1  # (140 coefficients joined)
    beams_only = ufl.Form((dolfinx.fem.Function(V) * v * ufl.dx(0)).integrals())
    assert fenicsbeam.jit.pieces(beams_only) == [beams_only]


def test_an_entry_whose_module_is_gone_is_not_trusted(monkeypatch, tmp_path) -> None:
    """The index names a module made from a twin, and the module has been deleted: the
    other twin is compiled as its own module, with its own numbering (compiled under the
    entry's name, it would take the twin's numbering), and assembles as its own."""
    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    problem = PROBLEMS["3d"](SCENES["odd_joints"]())
    forms = _forms(problem)
    first, twin = forms["J10"], forms["J01"]
    jit, maps, comm = jit_options(), problem.entity_maps, MPI.COMM_WORLD
    assert jit["cache_dir"] == str(tmp_path)
    fenicsbeam.jit.compiled_forms([[first]], jit, comm)
    for f in tmp_path.glob("*/libffcx_forms_*"):  # (the cache emptied, the index kept)
        f.unlink()
    (made,) = fenicsbeam.jit.forms([twin], [[twin]], jit, maps, comm)
    _without_labels(monkeypatch)
    ((own_ufcx,), own_module, _) = fenicsbeam.jit.compile_parts(comm, [[twin]], jit)[0]
    monkeypatch.setattr(dolfinx.jit, "ffcx_jit", lambda *a, **k: (own_ufcx, own_module, None))
    reference = dolfinx.fem.form(twin, entity_maps=maps)
    monkeypatch.undo()
    A, A_ref = (dolfinx.fem.assemble_matrix(a) for a in (made, reference))
    A.scatter_reverse()
    A_ref.scatter_reverse()
    assert np.abs(A_ref.data).max() > 0
    assert np.array_equal(A.data, A_ref.data)


@pytest.mark.mpi
def test_exterior_facet_domains_are_dolfinx_s() -> None:
    """``canonical._domains`` gives DOLFINx's entities for every integral type and tag.

    Exterior facets: the tagged facets that are on the boundary (here also interior ones
    are tagged, which must be left out), as ``dolfinx.fem.forms.get_integration_domains``.
    """
    from dolfinx.fem.forms import get_integration_domains

    from fenicsbeam.canonical import _domains

    msh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, 4, 3)
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    facets = np.arange(msh.topology.index_map(tdim - 1).size_local, dtype=np.int32)
    tags = dolfinx.mesh.meshtags(msh, tdim - 1, facets, (facets % 3).astype(np.int32))
    for kind in (dolfinx.fem.IntegralType.exterior_facet, dolfinx.fem.IntegralType.interior_facet):
        ids = [0, 1, 2]
        ours, theirs = _domains(kind, tags, ids), get_integration_domains(kind, tags, ids)
        assert [i for i, _ in ours] == [i for i, _ in theirs] == [0, 1, 2]
        for (_, a), (_, b) in zip(ours, theirs, strict=True):
            assert np.array_equal(a, b), kind
    assert sum(len(e) for _, e in ours) > 0


def test_a_process_s_first_solve_imports_no_numpy_ma(tmp_path) -> None:
    """Nothing on a solve's path calls ``np.unique``, whose first call imports ``numpy.ma``
    (about a sixth of a small problem's first set-up): ``geometry.distinct`` and
    ``canonical._domains`` stand in for it."""
    import subprocess

    code = (
        "import sys; import fenicsbeam; from fenicsbeam.solver import solve; "
        f"scene = fenicsbeam.load_scene({str(MESHES / 'report_chain.toml')!r}); "
        "problem, report = solve(scene); assert report.converged; "
        "print('numpy.ma' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False", out.stdout + out.stderr


def test_distinct_is_np_unique() -> None:
    """``geometry.distinct``: the sorted distinct values, as ``np.unique`` (empty too)."""
    from fenicsbeam.geometry import distinct

    rng = np.random.default_rng(1)
    for values in (rng.integers(0, 20, 50), np.array([], dtype=np.int32), [3, 3, 1], rng.random(7)):
        assert np.array_equal(distinct(values), np.unique(values))
