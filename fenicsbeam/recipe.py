"""A problem's DOLFINx forms made without UFL, where a problem of its structure came before.

A warm set-up of a small problem spends most of its time in UFL, not in DOLFINx or PETSc:
building the kinematics and the forms, and walking them for the keys of the JIT cache (the
45° bend's 23 ms set-up, 13–15 ms of it; ``benchmarks/bench_setup.py``). Two problems whose
scenes differ only in numbers (loads, stiffnesses, lengths, element counts) have the same
forms up to their data: the same modules compute them, bound to each problem's own
functions.

The first set-up of a :meth:`~fenicsbeam.problem.ChainProblem.structure` in a process goes
through UFL and records, for each DOLFINx form, a :class:`Plan`: the UFCx forms of its code
and, by name (:meth:`~fenicsbeam.problem.ChainProblem.form_objects`), the spaces, functions,
constants, subdomain data and mesh it was made with. A later problem of that structure
makes its DOLFINx forms from the plans (:meth:`Recipe.forms`), with its own objects of the
same names, and no UFL. Its UFL objects are still made when first read (an output field, a
user's energy: :class:`~fenicsbeam.problem.Derived`).

The structure lists the decisions the forms' code takes from the scene; one it missed would
bind a wrong form. So ``FENICSBEAM_RECIPES=check`` (the test suite's setting: every test's
second set-up of a structure is checked) makes the UFL forms and their code anyway, raises
where they are not the recipe's (other UFCx forms, other names or order of the data, another
Newton matrix symmetry), then makes the DOLFINx forms from the recipe.
``FENICSBEAM_RECIPES=off`` records and uses none. A planar half-angle problem's residual
and Newton matrix are its recorded forms' kernels with the chain rule applied
(:func:`.nodal.chain_rule_forms`), as through UFL.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mpi4py import MPI

import ufl

from . import nodal
from .canonical import Binding, Compiled, FormData, Split, form_data
from .jit import create_form, leaves

__all__ = ["Piece", "Plan", "Recipe", "check", "find", "key", "mode", "record"]

#: The recipes of this process, by structure (with the JIT options and the ranks).
_RECIPES: dict[tuple[Any, ...], Recipe] = {}


def mode() -> str:
    """``$FENICSBEAM_RECIPES``: ``"on"`` (the default), ``"check"`` or ``"off"``."""
    value = os.environ.get("FENICSBEAM_RECIPES", "on")
    if value not in ("on", "check", "off"):
        raise ValueError(f"FENICSBEAM_RECIPES={value!r}: expected 'on', 'check' or 'off'")
    return value


@dataclass(frozen=True)
class Piece:
    """One compiled form (or a piece of a split form) with its data by name.

    Attributes:
        address: its UFCx form's address (equal pieces have the same code).
        spaces: the arguments' spaces.
        coefficients, constants: its data in the module's order (:class:`.canonical.Binding`).
        subdomains: the binding's subdomain ids (``None``: the module's own).
        subdomain_data: integral type -> its measures' subdomain data.
        mesh: the integration domain's mesh.
        ufcx_form, module: its code (not compared).
    """

    address: int
    spaces: tuple[str, ...]
    coefficients: tuple[str, ...]
    constants: tuple[str, ...]
    subdomains: tuple[tuple[tuple[str, int], int], ...] | None
    subdomain_data: tuple[tuple[str, tuple[str, ...]], ...]
    mesh: str
    ufcx_form: Any = field(compare=False, repr=False)
    module: Any = field(compare=False, repr=False)

    def make(self, objects: dict[str, Any]) -> tuple[FormData, Compiled]:
        """The form data and code of this piece on a problem's ``objects``."""
        data = FormData(
            tuple(objects[n] for n in self.spaces),
            {kind: [objects[n] for n in names] for kind, names in self.subdomain_data},
            objects[self.mesh],
        )
        binding = Binding(
            tuple(objects[n] for n in self.coefficients),
            tuple(objects[n] for n in self.constants),
            None if self.subdomains is None else dict(self.subdomains),
        )
        return data, Compiled(self.ufcx_form, self.module, binding)


@dataclass(frozen=True)
class Plan:
    """One DOLFINx form: its pieces, joined (``split``) or one whole form."""

    pieces: tuple[Piece, ...]
    split: bool


class _Unnamed(Exception):
    """A form holds an object that ``form_objects`` does not name, or has no code: no recipe."""


def _piece(form: ufl.Form, code: Compiled, names: dict[int, str]) -> Piece:
    def name(obj: Any) -> str:
        found = names.get(id(obj))
        if found is None:
            raise _Unnamed
        return found

    data = form_data(form)
    ufcx_form, module, binding = code
    address = int(module.ffi.cast("uintptr_t", module.ffi.addressof(ufcx_form)))
    subdomains = None if binding.subdomains is None else tuple(sorted(binding.subdomains.items()))
    measures = data.subdomain_data.items()
    return Piece(
        address,
        tuple(name(V) for V in data.spaces),
        tuple(name(c) for c in binding.coefficients),
        tuple(name(c) for c in binding.constants),
        subdomains,
        tuple((kind, tuple(name(v) for v in values)) for kind, values in measures),
        name(data.mesh),
        ufcx_form,
        module,
    )


def _plans(nested: Any, compiled: dict[int, Compiled | Split], names: dict[int, str]) -> Any:
    """The nested lists of forms ``nested`` as :class:`Plan` (``None`` stays)."""
    if isinstance(nested, list | tuple):
        return [_plans(f, compiled, names) for f in nested]
    if nested is None:
        return None
    code = compiled.get(id(nested))
    if code is None:
        raise _Unnamed
    if isinstance(code, Split):
        pieces = [_piece(p, c, names) for p, c in code.pieces]  # type: ignore[arg-type]
        return Plan(tuple(pieces), True)
    return Plan((_piece(nested, code, names),), False)


@dataclass(frozen=True)
class Recipe:
    """The DOLFINx forms of a problem's structure, and what the solver reads of its UFL.

    Attributes:
        plans: nested lists of :class:`Plan` (or ``None``), as the solver's forms.
        symmetric_tangent: the problem's :attr:`~fenicsbeam.problem.ChainProblem.symmetric_tangent`.
    """

    plans: Any
    symmetric_tangent: bool

    def forms(self, problem: Any, entity_maps: list[Any], cache: Path) -> tuple[Any, ...]:
        """The DOLFINx forms of ``problem``, a problem of this recipe's structure (collective).

        The residual and the Newton matrix, nested as the plans, and what must outlive them:
        a planar half-angle problem's residual and matrix on Newton's unknowns by the chain
        rule, the matrix with the nodal map's D from the plans' third, the D residual
        (:func:`.nodal.chain_rule_forms`, whose wrappers are returned last; ``None``
        elsewhere). ``cache``: the JIT cache's folder (the
        wrappers' libraries).
        """
        objects = problem.form_objects()

        def made(plan: Any) -> Any:  # (nested lists of _Made)
            if isinstance(plan, list):
                return [made(p) for p in plan]
            if plan is None:
                return None
            return _Made([p.make(objects) for p in plan.pieces], plan.split)

        F, J, F_D = (made(p) for p in self.plans)
        wrapped = None
        if problem.reduced:  # (whole forms: the planar problems' are not split)
            x, y = problem.unknowns, problem.form_unknowns
            whole: list[Any] = leaves([F, J])
            mapped = [m.pieces[0] for m in whole if nodal.is_mapped(m.pieces[0][0], x, y)]
            pairs = [
                (a.pieces[0], r.pieces[0]) for a, r in nodal.diagonal_blocks(J, F_D)
                if a is not None and r is not None and nodal.is_mapped(a.pieces[0][0], x, y)
            ]  # fmt: skip
            kernels = {id(d): c for d, c in [*mapped, *(r for _, r in pairs)]}
            comm = problem.beam_mesh.comm
            wrapped = nodal.chain_rule_forms(
                [d for d, _ in mapped], kernels, x, y, entity_maps, comm, cache,
                {id(a[0]): r[0] for a, r in pairs},
            )  # fmt: skip

        def create(m: Any) -> Any:
            if isinstance(m, list):
                return [create(g) for g in m]
            if m is None:
                return None
            if m.split:
                return create_form(m.pieces[0][0], Split(m.pieces), entity_maps, cache)
            ((data, code),) = m.pieces
            if wrapped is not None and id(data) in wrapped.forms:
                return wrapped.forms[id(data)]
            return create_form(data, code, entity_maps, cache)

        return create(F), create(J), wrapped


@dataclass(frozen=True)
class _Made:
    """A :class:`Plan` made on a problem's objects: its pieces' form data and code."""

    pieces: list[tuple[FormData, Compiled]]
    split: bool


def key(problem: Any, jit: dict[str, Any]) -> tuple[Any, ...] | None:
    """The recipe key of ``problem`` with the JIT options ``jit``; ``None``: no recipe."""
    if mode() == "off":
        return None
    structure = problem.structure()
    if structure is None:
        return None
    return (structure, repr(sorted(jit.items())), problem.beam_mesh.comm.size)


def find(key: tuple[Any, ...] | None, comm: MPI.Comm) -> Recipe | None:
    """The recipe of ``key`` where every rank of ``comm`` has it (collective)."""
    found = _RECIPES.get(key) if key is not None else None
    everywhere = comm.allreduce(found is not None, op=MPI.LAND) if comm.size > 1 else True
    return found if everywhere else None


def _names(problem: Any) -> dict[int, str]:
    """``id`` -> name of ``problem``'s form objects (the first name of each)."""
    names: dict[int, str] = {}
    for name, obj in problem.form_objects().items():
        names.setdefault(id(obj), name)
    return names


def record(
    key: tuple[Any, ...], problem: Any, forms: Any, compiled: dict[int, Compiled | Split]
) -> Recipe | None:
    """Record and return the recipe of ``problem``'s ``forms`` (UFL, nested), or ``None``.

    ``compiled``: the code of every form (:func:`.jit.compiled_forms`). ``None`` where a
    form holds an object :meth:`~fenicsbeam.problem.ChainProblem.form_objects` does not name.
    """
    try:
        plans = _plans(forms, compiled, _names(problem))
    except _Unnamed:
        return None
    recipe = Recipe(plans, problem.symmetric_tangent)
    _RECIPES[key] = recipe
    return recipe


def check(recipe: Recipe, problem: Any, forms: Any, compiled: dict[int, Compiled | Split]) -> None:
    """Raise where ``problem``'s UFL ``forms`` and their code are not ``recipe``'s.

    Collective: every rank raises if one finds a difference.
    """
    try:
        plans = _plans(forms, compiled, _names(problem))
    except _Unnamed:
        plans = None
    same = plans == recipe.plans and problem.symmetric_tangent == recipe.symmetric_tangent
    comm = problem.beam_mesh.comm
    if not (comm.allreduce(same, op=MPI.LAND) if comm.size > 1 else same):
        raise RuntimeError(
            "fenicsbeam.recipe: a problem of a recorded structure has other forms: the "
            "structure key (ChainProblem.structure) misses a decision of the forms' code"
        )
