"""The JIT cache's index: structure keys name the modules the forms' signatures name."""

import dataclasses
import sys
from pathlib import Path

from mpi4py import MPI

import pytest
import ufl

import fenicsbeam
import fenicsbeam.jit
import fenicsbeam.signature
from fenicsbeam.canonical import labels
from fenicsbeam.signature import structure_key
from fenicsbeam.solver import Solver, discretise, jit_options

MESHES = Path(__file__).resolve().parents[2] / "meshes"

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="one JIT cache per test")


def _parts(scene, monkeypatch) -> list[list[ufl.Form]]:
    """The parts (lists of forms, one module each) a solver of ``scene`` looks up."""
    seen: list[list[ufl.Form]] = []
    names = fenicsbeam.jit._module_names

    def record(part, options, jit):
        seen.append(list(part))
        return names(part, options, jit)

    monkeypatch.setattr(fenicsbeam.jit, "_module_names", record)
    Solver(discretise(scene, MPI.COMM_WORLD))
    monkeypatch.undo()
    return seen


def _by_signature(part: list[ufl.Form]) -> tuple[str, list[str]]:
    """(module, form names) as FFCx names them, from fresh copies of the forms."""
    options, jit = fenicsbeam.jit._options(jit_options())
    copies = [ufl.Form(form.integrals()) for form in part]
    name = fenicsbeam.jit._module_name(copies, options, jit)
    return name, [fenicsbeam.jit.ffcx.naming.form_name(f, i, name) for i, f in enumerate(copies)]


def test_the_index_names_the_signatures_modules(monkeypatch) -> None:
    """On every part of every demo's scene (3D and planar, both tangents, joints of every kind,
    arc length): the module found through the index is the one the signatures name, no key
    stands for two modules, and the forms' analysis stored by the key's walk is UFL's."""
    modules: dict[str, str] = {}
    for path in sorted(MESHES.glob("*.toml")):
        for part in _parts(fenicsbeam.load_scene(path), monkeypatch):
            options, jit = fenicsbeam.jit._options(jit_options())
            entry = fenicsbeam.jit._index_entry(part, options, jit)
            assert entry is not None and entry.exists()  # (entered by the set-up)
            found = fenicsbeam.jit._read_index(entry, len(part))
            assert found is not None and found[:2] == _by_signature(part), path.stem
            assert found[2] == [fenicsbeam.jit._numbering(f) for f in part]
            assert modules.setdefault(entry.name, found[0]) == found[0]
            for form in part:  # (what the key's walk stores on a form: UFL's analysis)
                ours = fenicsbeam.signature.make_form(list(form.integrals()))
                theirs = ufl.Form(form.integrals())
                assert structure_key(ours) is not None and ours._signature is None
                assert ours.arguments() == theirs.arguments()
                assert ours.coefficients() == theirs.coefficients()
                assert ours.constants() == theirs.constants()
                assert ours.geometric_quantities() == theirs.geometric_quantities()
                assert ours.terminal_numbering() == theirs.terminal_numbering()
    assert len(set(modules.values())) == len(modules) > 10


def test_a_key_changes_with_the_forms_structure() -> None:
    """Another degree, another quadrature, another integrand: other keys. Other numbers
    (load, stiffness, element count): the same keys."""
    scene = fenicsbeam.load_scene(MESHES / "bend45.toml")

    def keys(s) -> list[str | None]:
        return [structure_key(f) for f in discretise(s, MPI.COMM_WORLD).residual()]

    base = keys(scene)
    assert None not in base
    solver = scene.solver
    assert keys(dataclasses.replace(scene, solver=dataclasses.replace(solver, degree=3))) != base
    beams = [dataclasses.replace(b, elements=b.elements + 3) for b in scene.beams]
    assert keys(dataclasses.replace(scene, beams=beams)) == base
    form = discretise(scene, MPI.COMM_WORLD).residual()[0]
    itg = form.integrals()[0]
    for other in (
        itg.reconstruct(metadata={"quadrature_degree": 7}),
        itg.reconstruct(2 * itg.integrand()),
    ):
        changed = ufl.Form([other, *form.integrals()[1:]])
        assert structure_key(changed) not in (None, structure_key(form))


@pytest.mark.parametrize("name", ["bend45", "lee_frame"])
def test_a_bad_index_entry_is_found_again(name: str, monkeypatch) -> None:
    """A truncated or foreign index file is not trusted: the signatures name the module,
    and the entry is written again (one form keyed by its structure, and by its labels)."""
    part = _parts(fenicsbeam.load_scene(MESHES / f"{name}.toml"), monkeypatch)[0]
    options, jit = fenicsbeam.jit._options(jit_options())
    entry = fenicsbeam.jit._index_entry(part, options, jit)
    assert entry is not None
    good = entry.read_text()
    assert (";s=cell:0:0" in good) == (name == "lee_frame")  # (the labels' numberings)
    bads = ["", "libffcx_forms_x\n", "rm -rf /\nform_a\n", good.replace("form_", "f-")]
    if name == "lee_frame":
        bads += [good.replace("c=", "c=x"), good.replace(";s=", ";"), good.replace("cell:", "x:")]
    for bad in bads:
        entry.write_text(bad)
        assert fenicsbeam.jit._read_index(entry, len(part)) is None
        name, names, *_ = fenicsbeam.jit._module_names(part, options, jit)
        assert (name, names) == _by_signature(part)
        assert entry.read_text() == good


def test_no_key_for_an_expression_deeper_than_recursion(monkeypatch) -> None:
    """Where the key's walk would recurse too deep there is no key: the signatures name the
    module."""
    part = _parts(fenicsbeam.load_scene(MESHES / "bend45.toml"), monkeypatch)[0]
    fresh = [fenicsbeam.signature.make_form(list(f.integrals())) for f in part]
    assert all(structure_key(f) is not None for f in fresh)  # (at the usual recursion limit)
    # (new forms of the same integrals: a form keeps its key and labels once made)
    copies, others = (
        [fenicsbeam.signature.make_form(list(f.integrals())) for f in part] for _ in "ab"
    )
    limit = sys.getrecursionlimit()
    try:
        sys.setrecursionlimit(60)
        keys = [structure_key(f) for f in others]
        found = [labels(f) for f in copies]
    finally:
        sys.setrecursionlimit(limit)
    assert keys == found == [None] * len(fresh)
    options, jit = fenicsbeam.jit._options(jit_options())
    monkeypatch.setattr(fenicsbeam.jit, "structure_key", lambda form, nodes=None: None)
    monkeypatch.setattr(fenicsbeam.jit, "labels", lambda form, nodes=None: None)
    assert fenicsbeam.jit._index_entry(fresh, options, jit) is None
    name, names, *_ = fenicsbeam.jit._module_names(fresh, options, jit)
    assert (name, names) == _by_signature(part)


def test_a_second_set_up_signs_nothing(monkeypatch) -> None:
    """Once a scene's modules are in the index, a set-up with other numbers computes no
    signature (the index names every module)."""
    scene = fenicsbeam.load_scene(MESHES / "report_chain.toml")
    Solver(discretise(scene, MPI.COMM_WORLD))
    signed: list[ufl.Form] = []
    monkeypatch.setattr(fenicsbeam.jit, "sign", signed.append)
    beams = [dataclasses.replace(b, elements=b.elements + 1) for b in scene.beams]
    Solver(discretise(dataclasses.replace(scene, beams=beams), MPI.COMM_WORLD))
    assert signed == []


def test_a_key_does_not_depend_on_how_nodes_are_shared() -> None:
    """Equal expressions held as one node or as equal copies (UFL's caches of small objects
    and the garbage collector decide which): the same key, as the same signature."""
    import dolfinx.fem
    import dolfinx.mesh

    msh = dolfinx.mesh.create_interval(MPI.COMM_SELF, 2, [0.0, 1.0])
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (2,)))
    u, v = dolfinx.fem.Function(V), ufl.TestFunction(V)
    shared = ufl.sin(u[0])
    one = ufl.Form((shared * shared * v[1] * ufl.dx).integrals())
    two = ufl.Form((ufl.sin(u[0]) * ufl.sin(u[0]) * v[1] * ufl.dx).integrals())
    other = ufl.Form((ufl.sin(u[0]) * ufl.cos(u[0]) * v[1] * ufl.dx).integrals())
    assert one.signature() == two.signature() != other.signature()
    assert structure_key(one) == structure_key(two) != structure_key(other)
    assert labels(one) is None  # (the whole domain: a subdomain id that is not a number)
    forms = [
        ufl.Form([itg.reconstruct(subdomain_id=3) for itg in f.integrals()])
        for f in (one, two, other)
    ]
    keys = [found.key for found in map(labels, forms) if found is not None]
    assert len(keys) == 3 and keys[0] == keys[1] != keys[2]
