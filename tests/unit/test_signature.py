"""``fenicsbeam.signature``: every form has UFL's own signature, analysis and constants."""

from pathlib import Path

from mpi4py import MPI

import pytest
import ufl

import fenicsbeam
import fenicsbeam.jit
import fenicsbeam.signature
from fenicsbeam.solver import Solver, discretise

MESHES = Path(__file__).resolve().parents[2] / "meshes"


def _compiled_forms(scene, monkeypatch) -> list[ufl.Form]:
    """The forms a solver of ``scene`` hands to the JIT, unsigned (the index not asked)."""
    seen: list[ufl.Form] = []
    monkeypatch.setattr(fenicsbeam.jit, "sign", seen.append)
    monkeypatch.setattr(fenicsbeam.jit, "_index_entry", lambda part, options, jit: None)
    Solver(discretise(scene, MPI.COMM_WORLD))
    monkeypatch.undo()
    return seen


def test_written_against_this_ufl() -> None:
    """The UFL functions ``sign`` follows are the ones it was written against (else it does
    nothing, and this environment would not test it)."""
    assert fenicsbeam.signature.fast()


@pytest.mark.parametrize("name", sorted(p.stem for p in MESHES.glob("*.toml")))
def test_same_signature_and_analysis_as_ufl(name: str, monkeypatch) -> None:
    """On every form of every demo's scene (3D and planar, the "mip" and exact tangents,
    joints of every kind, arc length): the signature, and what UFL computes on the way
    (arguments, coefficients, geometric quantities, terminal and domain numbering), are
    UFL's, from a fresh copy of each form."""
    forms = _compiled_forms(fenicsbeam.load_scene(MESHES / f"{name}.toml"), monkeypatch)
    assert len(forms) >= 2
    for form in forms:
        assert isinstance(form, fenicsbeam.signature.LazyForm)  # (made without UFL's walk)
        ours, theirs = ufl.Form(form.integrals()), ufl.Form(form.integrals())
        fenicsbeam.signature.sign(ours)
        assert ours._signature is not None  # (computed here, not left to UFL)
        assert ours.signature() == theirs.signature()
        lazy, asked = (fenicsbeam.signature.make_form(list(form.integrals())) for _ in "ab")
        assert lazy._constants is None and asked._constants is None
        fenicsbeam.signature.sign(lazy)  # (lists them from its terminals)
        assert lazy.constants() == asked.constants() == theirs.constants()  # (asked: UFL's)
        assert lazy.signature() == theirs.signature()
        assert lazy.equals(theirs) and lazy.equals(asked) and not lazy.equals(0)
        assert ours.arguments() == theirs.arguments()
        assert ours.coefficients() == theirs.coefficients()
        assert ours.geometric_quantities() == theirs.geometric_quantities()
        assert ours.terminal_numbering() == theirs.terminal_numbering()
        assert ours.domain_numbering() == theirs.domain_numbering()


def test_left_to_ufl_where_not_followed(monkeypatch) -> None:
    """Against other UFL modules than those it follows, ``sign`` leaves the form alone."""
    forms = _compiled_forms(fenicsbeam.load_scene(MESHES / "bend45.toml"), monkeypatch)
    monkeypatch.setattr(fenicsbeam.signature, "_WRITTEN_AGAINST", "another UFL's")
    assert not fenicsbeam.signature.fast.__wrapped__()  # (uncached)
    monkeypatch.setattr(fenicsbeam.signature, "fast", fenicsbeam.signature.fast.__wrapped__)
    form = ufl.Form(forms[0].integrals())
    fenicsbeam.signature.sign(form)
    assert form._signature is None and form._terminal_numbering is None


@pytest.mark.parametrize("name", ["report_chain", "helix_rollup", "lee_frame", "three_link_arm"])
def test_a_set_up_walks_no_form_to_list_its_constants(name: str, monkeypatch) -> None:
    """The forms of a set-up (3D with joints and the "mip" tangent, 3D with a dead moment,
    arc length's exact tangent, planar with joints) are made without UFL's walk of their
    expressions: they list their constants when they are signed, and have UFL's."""
    scene = fenicsbeam.load_scene(MESHES / f"{name}.toml")
    walks: list[ufl.Form] = []
    extract = ufl.algorithms.analysis.extract_constants
    monkeypatch.setattr(
        ufl.algorithms.analysis, "extract_constants", lambda f: walks.append(f) or extract(f)
    )
    problem = discretise(scene, MPI.COMM_WORLD)
    Solver(problem)
    assert walks == []
    made = [*problem.residual(), *problem.virtual_work, problem.energy]
    forms = [f for f in made if f is not None]
    for form in forms:
        fenicsbeam.signature.sign(form)
        assert form.constants() == extract(ufl.Form(form.integrals()))
    assert any(problem.load_factor in f.constants() for f in forms)  # (the loads' factor)


def test_plain_forms_where_not_followed(monkeypatch) -> None:
    """Against other UFL modules, ``make_form`` and ``integrate`` make UFL's own forms."""
    monkeypatch.setattr(fenicsbeam.signature, "fast", lambda: False)
    problem = discretise(fenicsbeam.load_scene(MESHES / "bend45.toml"), MPI.COMM_WORLD)
    forms = [problem.energy, *problem.strain_energy, *problem.residual()]
    assert all(type(f) is ufl.Form for f in forms if f is not None)
