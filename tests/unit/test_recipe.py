"""Forms from a recipe (fenicsbeam.recipe): UFL's to the last bit, and a key that misses a
decision is caught."""

import dataclasses
from pathlib import Path

from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem.petsc
import numpy as np
import pytest
import ufl

import fenicsbeam
from fenicsbeam import recipe
from fenicsbeam.problem import BeamProblem
from fenicsbeam.solver import Solver, discretise

MESHES = Path(__file__).resolve().parents[2] / "meshes"

#: Scenes of the demos, in 3D: a single group (bend, helix roll-up from a mesh file), chains
#: of two groups with revolute, rigid, prismatic and cylindrical joints, springs, a pivot
#: support with its axis, distributed loads and joint loads; planar: a beam on a pivot
#: (half-angle), a chain of three links with springs (half-angle, and quaternion)
SCENES = [
    ("bend45", "3d"), ("helix_rollup", "3d"), ("report_chain", "3d"), ("lee_frame", "3d"),
    ("prismatic_cylindrical", "3d"), ("foundation", "planar"), ("three_link_arm", "planar"),
    ("three_link_arm", "planar-quaternion"),
]  # fmt: skip


def _scene(name: str, formulation: str = "3d") -> fenicsbeam.Scene:
    s = fenicsbeam.load_scene(MESHES / f"{name}.toml")
    return dataclasses.replace(s, solver=dataclasses.replace(s.solver, formulation=formulation))


def _other_numbers(s: fenicsbeam.Scene) -> fenicsbeam.Scene:
    """``s`` with other loads, stiffnesses and element counts (the same structure)."""
    beams = tuple(
        dataclasses.replace(
            b,
            elements=b.elements + 3 if b.mesh is None else b.elements,
            force_per_length=tuple(1.7 * f for f in b.force_per_length),
        )
        for b in s.beams
    )
    loads = tuple(
        dataclasses.replace(
            x, force=tuple(0.6 * f for f in x.force), moment=tuple(1.3 * m for m in x.moment)
        )
        for x in s.loads
    )
    joints = tuple(dataclasses.replace(j, stiffness=2.0 * j.stiffness) for j in s.joints)
    return dataclasses.replace(s, beams=beams, loads=loads, joints=joints)


def _state(solver: Solver) -> PETSc.Vec:
    """Newton's unknowns moved off the reference state (the same on any number of ranks)."""
    blocks = solver._nlp.b.getAttr("_blocks")
    u = solver.problem.unknowns if blocks is not None else solver.problem.unknowns[0]
    x = solver._nlp.x.duplicate()
    dolfinx.fem.petsc.assign(u, x)
    lo, hi = x.getOwnershipRange()
    with x.localForm() as local:
        local.array[: hi - lo] += 0.03 * np.sin(np.arange(lo, hi))
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    return x


def _assembled(solver: Solver) -> tuple[np.ndarray, list[np.ndarray]]:
    """The residual and the Newton matrix (CSR arrays) at :func:`_state`, load factor 0.7."""
    solver.problem.set_load_factor(0.7)
    x = _state(solver)
    b = solver._nlp.b.duplicate()
    solver._callbacks.residual(solver.snes, x, b)
    blocked = solver._nlp.b.getAttr("_blocks") is not None
    A = dolfinx.fem.petsc.create_matrix(solver.J, kind="mpi" if blocked else "baij")
    solver._callbacks.jacobian(solver.snes, x, A, A)
    return b.array_r.copy(), [a.copy() for a in A.getValuesCSR()]


@pytest.fixture
def recipes(monkeypatch):
    """An empty store of recipes, used without checks."""
    monkeypatch.setattr(recipe, "_RECIPES", {})
    monkeypatch.setenv("FENICSBEAM_RECIPES", "on")
    return recipe._RECIPES


@pytest.mark.mpi
@pytest.mark.parametrize(("name", "formulation"), SCENES)
def test_forms_of_a_recipe_are_ufl_s(name, formulation, recipes, monkeypatch):
    """A problem of a recorded structure, other numbers: no UFL form or kinematics made, and
    the residual, the Newton matrix and the solution equal to the last bit those of its UFL
    forms (planar half-angle: with the chain rule; on 2 ranks the solution to 1e-10)."""
    s = _scene(name, formulation)
    Solver(discretise(s))  # (records)
    assert len(recipes) == 1
    other = _other_numbers(s)
    problem = discretise(other)
    from_recipe = Solver(problem)
    assert "_forms_made" not in problem.__dict__  # (no UFL form made)
    assert all("_kinematics" not in g.__dict__ for g in problem.groups)
    monkeypatch.setenv("FENICSBEAM_RECIPES", "off")
    through_ufl = Solver(discretise(other))
    assert from_recipe.symmetric == through_ufl.symmetric
    b, A = _assembled(from_recipe)
    b_ref, A_ref = _assembled(through_ufl)
    assert np.linalg.norm(b) > 0
    assert np.array_equal(b, b_ref)
    for part, part_ref in zip(A, A_ref, strict=True):
        assert np.array_equal(part, part_ref)
    if name in ("bend45", "report_chain", "three_link_arm"):
        tips = []
        for way in ("on", "off"):  # (new problems: the ones above are off the reference state)
            monkeypatch.setenv("FENICSBEAM_RECIPES", way)
            solver = Solver(discretise(other))
            assert solver.solve().converged
            tips.append(solver.problem.end_state(s.beams[-1].name, "end")[0])
        if MPI.COMM_WORLD.size == 1:
            assert np.array_equal(*tips)
        else:  # (MUMPS' parallel factorisation need not repeat its round-off)
            assert np.allclose(*tips, rtol=1e-10, atol=0)


def test_output_reads_ufl_made_when_first_read(recipes):
    """A problem from a recipe makes its UFL kinematics when an output reads them."""
    s = _scene("bend45")
    Solver(discretise(s))
    problem = discretise(_other_numbers(s))
    Solver(problem)
    g = problem.groups[0]
    assert "_kinematics" not in g.__dict__
    assert g.n.ufl_shape == (3,) and "_kinematics" in g.__dict__
    assert "_forms_made" not in problem.__dict__
    assert problem.energy is problem.energy  # (made once, when read)
    assert "_forms_made" in problem.__dict__


@pytest.mark.mpi
def test_a_key_missing_a_decision_is_caught(monkeypatch):
    """With checks (the suite's setting), a structure key that misses a decision (here the
    load terms: a tip moment added) raises, on every rank; without the decision missing it
    does not."""
    monkeypatch.setattr(recipe, "_RECIPES", {})
    monkeypatch.setenv("FENICSBEAM_RECIPES", "check")
    s = _scene("bend45")
    moment = dataclasses.replace(s.loads[0], force=(0.0, 0.0, 0.0), moment=(0.0, 0.0, 1.0))
    with_moment = dataclasses.replace(s, loads=(*s.loads, moment))
    Solver(discretise(s))
    Solver(discretise(with_moment))  # (another key: recorded too)
    Solver(discretise(_other_numbers(with_moment)))  # (its recipe, checked)
    assert len(recipe._RECIPES) == 2
    structure = BeamProblem.structure
    monkeypatch.setattr(
        BeamProblem, "structure", lambda self: tuple(structure(self)[i] for i in (0, 1, 3))
    )
    monkeypatch.setattr(recipe, "_RECIPES", {})
    Solver(discretise(s))
    with pytest.raises(RuntimeError, match="misses a decision"):
        Solver(discretise(with_moment))


def _structure(s: fenicsbeam.Scene) -> tuple:
    problem = discretise(s, MPI.COMM_SELF)
    return problem.structure()


def test_structure_keeps_decisions_and_drops_numbers():
    """Scenes that differ in a decision the forms' code takes have other structures; other
    numbers keep it."""
    chain = _scene("report_chain")
    same = _structure(chain)
    assert _structure(_other_numbers(chain)) == same
    load = chain.loads[0]
    decisions = {
        "a load's moment": dataclasses.replace(
            chain, loads=(dataclasses.replace(load, moment=(0.0, 1.0, 0.0)),)
        ),
        "a follower moment": dataclasses.replace(
            chain,
            loads=(dataclasses.replace(load, moment=(0.0, 1.0, 0.0), moment_type="follower"),),
        ),
        "no loads": dataclasses.replace(chain, loads=()),
        "a distributed force": dataclasses.replace(
            chain,
            beams=(dataclasses.replace(chain.beams[0], force_per_length=(0.0, 1.0, 0.0)),)
            + chain.beams[1:],
        ),
        "a rigid joint": dataclasses.replace(
            chain, joints=(dataclasses.replace(chain.joints[0], kind="rigid"),)
        ),
        "degree 3": dataclasses.replace(chain, solver=dataclasses.replace(chain.solver, degree=3)),
        "the exact tangent": dataclasses.replace(
            chain, solver=dataclasses.replace(chain.solver, tangent="exact")
        ),
        "stability": dataclasses.replace(
            chain, solver=dataclasses.replace(chain.solver, stability=True)
        ),
    }
    for what, scene in decisions.items():
        assert _structure(scene) != same, what
    arm = _scene("three_link_arm", "planar")
    planar = _structure(arm)
    assert _structure(_other_numbers(arm)) == planar
    pivot = dataclasses.replace(arm.supports[0], kind="clamp")
    for what, scene in {
        "quaternions": _scene("three_link_arm", "planar-quaternion"),
        "a clamp": dataclasses.replace(arm, supports=(pivot,)),
        "no distributed force": dataclasses.replace(
            arm, beams=tuple(dataclasses.replace(b, force_per_length=(0, 0, 0)) for b in arm.beams)
        ),
    }.items():
        assert _structure(scene) != planar, what


def test_no_recipe_with_an_energy_of_the_user_s(recipes):
    """A user's energy may hold anything: such a problem is set up through UFL."""
    problem = discretise(_scene("bend45"))
    g = problem.groups[0]
    problem.add_energy(1e-3 * ufl.dot(g.u, g.u) * g.dx)
    assert problem.structure() is None
    Solver(problem)
    assert not recipes


def test_no_recipe_for_forms_made_before_the_solver(recipes):
    """Forms made (read, and so perhaps changed) before the solver are taken as they are."""
    s = _scene("bend45")
    Solver(discretise(s))
    problem = discretise(s)
    problem.other_energy = None  # (the loads' energy dropped)
    solver = Solver(problem)
    assert problem.structure() is None
    assert solver.solve().converged
    unloaded = discretise(dataclasses.replace(s, loads=()))  # (the tip where it started)
    tip = problem.end_state("bend", "end")[0]
    assert np.allclose(tip, unloaded.end_state("bend", "end")[0], rtol=0, atol=1e-9)


def test_recipes_mode(monkeypatch, recipes):
    """``off`` records and finds none; a bad value is refused by name."""
    monkeypatch.setenv("FENICSBEAM_RECIPES", "off")
    Solver(discretise(_scene("bend45")))
    assert not recipes
    monkeypatch.setenv("FENICSBEAM_RECIPES", "yes")
    with pytest.raises(ValueError, match="FENICSBEAM_RECIPES='yes'"):
        recipe.mode()
