"""Forms that differ only in the names of their data, compiled once.

A chain's beams alternate between two groups (:mod:`fenicsbeam.geometry`), and the code that
makes one group's forms makes the other's: group 1's Newton block is group 0's with group 1's
functions, its cells' subdomain id, and the joints' two sides (which subdomain id holds the
joints where the group is the parent) swapped. UFL's signature tells them apart (it numbers
coefficients in the order they were made, and hashes subdomain ids as they are), so FFCx
generated, and GCC compiled, the same kernels once per group: Lee's frame made eleven forms'
code where six differ, a third of its cold start (``benchmarks/bench_cold.py``).

:func:`labels` describes a form as UFL's signature does, but with its counted terminals
(coefficients, constants) and its meshes numbered in the order a walk of its integrals, in
an order that does not depend on those names, first meets them, and each integral type's
subdomain ids numbered by the integrals they hold. Two forms with the same description
(:attr:`Labels.key`) are one form up to a renaming of their data. One module serves both:
:func:`bind` gives a form's data in the order the module's own form numbered it
(:class:`Numbering`), which is what DOLFINx hands to the kernels.

The description is complete (every node of the expressions, every terminal's data, each
integral's type, subdomain, quadrature and meshes), so equal keys mean equal forms up to the
renaming: a wrong match is impossible short of a hash collision, while a missed one (two such
forms whose integrals tie in the canonical order and are walked in their own orders) costs
only a second module.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import ufl
from dolfinx.fem import IntegralType
from dolfinx.fem.forms import _ufl_to_dolfinx_domain, get_integration_domains
from ufl.algorithms.domain_analysis import canonicalize_metadata
from ufl.algorithms.signature import compute_multiindex_hashdata
from ufl.classes import (
    Argument,
    Coefficient,
    Constant,
    ConstantValue,
    GeometricQuantity,
    Label,
    MultiIndex,
)
from ufl.core.base_form_operator import BaseFormOperator
from ufl.utils.counted import Counted

from .signature import _store_analysis, fast

__all__ = ["Binding", "Labels", "Numbering", "bind", "integration_domains", "labels"]

#: Terminals whose signature data is their own ``_ufl_signature_data_`` (UFL's list).
_DATA = (ConstantValue, Coefficient, Constant, Argument, GeometricQuantity, Label)

#: Where a form stores its :class:`Labels` (``Form._cache``).
_CACHE_KEY = "fenicsbeam.canonical.labels"


class _Unhandled(Exception):
    """A node :func:`labels` does not describe (base form operators, unknown terminals)."""


class _Anonymous(dict[Any, int]):
    """A renumbering that numbers every counted terminal and mesh 0: data without names."""

    def __missing__(self, key: Any) -> int:
        return 0


class _FirstMet(dict[Any, int]):
    """A renumbering that numbers counted terminals (by class) and meshes as first asked."""

    def __init__(self) -> None:
        super().__init__()
        self.by_class: dict[Any, list[Any]] = {}

    def __missing__(self, key: Any) -> int:
        kind = key._counted_class if isinstance(key, Counted) else "mesh"
        met = self.by_class.setdefault(kind, [])
        number = self[key] = len(met)
        met.append(key)
        return number


@dataclass(frozen=True)
class Numbering:
    """How a module's own form numbered its data, in canonical numbers.

    Attributes:
        coefficients: the canonical number of each of its coefficients, in UFL's order
            (``form.coefficients()``, by count), which the module's coefficient positions
            refer to.
        constants: the same for its constants (``form.constants()``).
        subdomains: (integral type, the module's subdomain id, canonical id) of each.
    """

    coefficients: tuple[int, ...]
    constants: tuple[int, ...]
    subdomains: tuple[tuple[str, int, int], ...]

    def text(self) -> str:
        """One line for the JIT cache's index (:meth:`parse` reads it)."""
        ids = ",".join(f"{t}:{m}:{c}" for t, m, c in self.subdomains)
        c, k = (",".join(map(str, n)) for n in (self.coefficients, self.constants))
        return f"c={c};k={k};s={ids}"

    @staticmethod
    def parse(line: str) -> Numbering | None:
        """A numbering from :meth:`text`'s line, ``None`` where it is not well formed."""
        try:
            c, k, s = line.split(";")
            if not (c.startswith("c=") and k.startswith("k=") and s.startswith("s=")):
                return None
            numbers = [tuple(int(x) for x in part[2:].split(",") if x) for part in (c, k)]
            ids = []
            for item in filter(None, s[2:].split(",")):
                t, m, n = item.split(":")
                if t not in _ufl_to_dolfinx_domain:
                    return None
                ids.append((t, int(m), int(n)))
        except ValueError:
            return None
        if any(sorted(n) != list(range(len(n))) for n in numbers):  # (each a permutation)
            return None
        return Numbering(numbers[0], numbers[1], tuple(ids))


@dataclass(frozen=True, eq=False)
class Labels:
    """A form's description without the names of its data (:func:`labels`).

    Attributes:
        key: digest of the description: equal for forms equal up to the renaming.
        coefficients: the form's coefficients in canonical order.
        constants: its constants in canonical order.
        subdomains: (integral type, subdomain id) -> canonical id.
        numbers: each coefficient and constant -> its canonical number.
    """

    key: str
    coefficients: tuple[Any, ...]
    constants: tuple[Any, ...]
    subdomains: dict[tuple[str, int], int]
    numbers: dict[Any, int]

    def numbering(self, form: ufl.Form) -> Numbering:
        """How ``form`` (the one labelled) numbers its data: that of a module made from it."""
        return Numbering(
            tuple(self.numbers[c] for c in form.coefficients()),
            tuple(self.numbers[c] for c in form.constants()),
            tuple(sorted((t, i, c) for (t, i), c in self.subdomains.items())),
        )


@dataclass(frozen=True)
class Binding:
    """A form's data in the order of the module that computes it.

    Attributes:
        coefficients: the form's coefficients where the module's form had its own (the
            module's coefficient positions index this).
        constants: the form's constants in the module's order.
        subdomains: (integral type, the module's subdomain id) -> the form's own id.
    """

    coefficients: tuple[Any, ...]
    constants: tuple[Any, ...]
    subdomains: dict[tuple[str, int], int] | None  # None: the same ids


def _walk(root: Any) -> tuple[dict[Any, int], list[str], list[Any], int]:
    """The distinct nodes of an expression in post-order: (places, lines, terminals, root).

    Nodes are told apart by UFL's equality; a node's line is its type and its operands'
    places, a terminal's is left empty (filled by the caller).
    """
    place: dict[Any, int] = {}
    lines: list[str] = []
    terminals: list[Any] = []

    def visit(e: Any) -> int:
        k = place.get(e)
        if k is not None:
            return k
        if e._ufl_is_terminal_:
            terminals.append(e)
            lines.append("")
        elif isinstance(e, BaseFormOperator):
            raise _Unhandled
        else:
            ops = ",".join([str(visit(op)) for op in e.ufl_operands])
            lines.append(f"n{e._ufl_typecode_}:{ops}")
        k = place[e] = len(place)
        return k

    root_place = visit(root)
    return place, lines, terminals, root_place


def _fill(
    lines: list[str], place: dict[Any, int], terminals: list[Any], renumbering: dict[Any, int]
) -> str:
    """The expression's lines with each terminal's data under ``renumbering``."""
    filled = list(lines)
    indices: dict[Any, int] = {}  # (free indices numbered as the walk first meets them)
    for t in terminals:
        if isinstance(t, MultiIndex):
            data: Any = compute_multiindex_hashdata(t, indices)
        elif isinstance(t, _DATA):
            data = t._ufl_signature_data_(renumbering)
        else:
            raise _Unhandled
        filled[place[t]] = f"t{data!r}"
    return "\n".join(filled)


def labels(form: ufl.Form) -> Labels | None:
    """The description of ``form`` without the names of its data (module docstring).

    The integrals are walked in the order of (integral type, canonical subdomain id, the
    digest of their expression with every name taken out, quadrature); each type's integer
    subdomain ids are numbered in the order of the digests of the integrals they hold (ties
    by id). Stored on the form, with what :func:`.signature.structure_key` stores (UFL's
    analysis: constants, arguments, coefficients, terminal numbering), in whose place the
    JIT's index reads it. ``None`` where :func:`.signature.fast` is false, a subdomain id is
    not an integer (``dx`` over the whole mesh), or the expression holds what this does not
    describe (base form operators), or is deeper than Python's recursion.
    """
    cached = form._cache.get(_CACHE_KEY, False)
    if cached is not False:
        return cached  # type: ignore[no-any-return]
    found = _labels(form) if fast() else None
    form._cache[_CACHE_KEY] = found
    return found


def _labels(form: ufl.Form) -> Labels | None:
    anonymous = _Anonymous()
    walks = []
    try:
        for itg in form.integrals():
            if not isinstance(itg.subdomain_id(), int) or isinstance(itg.subdomain_id(), bool):
                return None
            place, lines, terminals, root = _walk(itg.integrand())
            metadata = repr(canonicalize_metadata(itg.metadata()))
            text = _fill(lines, place, terminals, anonymous) + metadata
            digest = hashlib.blake2b(text.encode("utf-8"), digest_size=16).hexdigest()
            walks.append((itg, place, lines, terminals, root, digest, metadata))
    except (RecursionError, _Unhandled):
        return None
    # what structure_key stores on the form (UFL's analysis: its constants, arguments, ...)
    if _store_analysis(form, list(dict.fromkeys(t for w in walks for t in w[3]))) is None:
        return None
    # each type's subdomain ids, by the digests of the integrals they hold (then by id)
    held: dict[tuple[str, int], list[str]] = {}
    for itg, *_, digest, _ in walks:
        held.setdefault((itg.integral_type(), itg.subdomain_id()), []).append(digest)
    subdomains: dict[tuple[str, int], int] = {}
    for kind in dict.fromkeys(t for t, _ in held):
        ids = sorted((sorted(d), i) for (t, i), d in held.items() if t == kind)
        subdomains.update({(kind, i): c for c, (_, i) in enumerate(ids)})

    def order(w: tuple[Any, ...]) -> tuple[Any, ...]:
        kind = w[0].integral_type()
        return (kind, subdomains[(kind, w[0].subdomain_id())], w[5], w[6])

    walks.sort(key=order)
    numbers = _FirstMet()
    description: list[str] = []
    try:
        for itg, place, lines, terminals, root, _, metadata in walks:
            kind = itg.integral_type()
            head = (
                itg.ufl_domain()._ufl_signature_data_(numbers), kind,
                tuple(
                    (d._ufl_signature_data_(numbers), it)
                    for d, it in itg.extra_domain_integral_type_map().items()
                ),
                subdomains[(kind, itg.subdomain_id())], metadata, root,
            )  # fmt: skip
            description += [repr(head), _fill(lines, place, terminals, numbers)]
    except _Unhandled:
        return None
    key = hashlib.blake2b("\n".join(description).encode("utf-8"), digest_size=32).hexdigest()
    met = list(numbers)  # (in the order numbered: each class's numbers increase)
    coefficients = tuple(c for c in met if isinstance(c, Coefficient))
    constants = tuple(c for c in met if isinstance(c, Constant))
    return Labels(key, coefficients, constants, subdomains, dict(numbers))


def bind(form: ufl.Form, numbering: Numbering | None) -> Binding:
    """``form``'s data in the order of a module whose form numbered its own by ``numbering``.

    ``None``: the module is ``form``'s own (UFL's order, the same ids).
    """
    found = labels(form) if numbering is not None else None
    if numbering is None or found is None:
        return Binding(tuple(form.coefficients()), tuple(form.constants()), None)
    own = {(t, c): i for (t, i), c in found.subdomains.items()}
    coefficients = tuple(found.coefficients[k] for k in numbering.coefficients)
    constants = tuple(found.constants[k] for k in numbering.constants)
    ids = {(t, m): own[(t, c)] for t, m, c in numbering.subdomains}
    return Binding(coefficients, constants, ids)


def integration_domains(
    form: ufl.Form, ufcx_form: Any, binding: Binding
) -> dict[IntegralType, list[tuple[int, np.ndarray]]]:
    """The entities of each of the module's integrals, from ``form``'s subdomain data.

    What :func:`dolfinx.fem.form` computes, with the module's subdomain ids mapped to the
    form's own (:attr:`Binding.subdomains`).
    """
    (domain,) = list(form.subdomain_data().keys())
    data = form.subdomain_data()[domain]
    ids: dict[str, list[int]] = {key: [] for key in data}
    offsets = [ufcx_form.form_integral_offsets[i] for i in range(len(IntegralType) + 1)]
    for i in range(len(offsets) - 1):
        for j in range(offsets[i], offsets[i + 1]):
            ids.setdefault(IntegralType(i).name, []).append(ufcx_form.form_integral_ids[j])
    domains = {}
    for key, value in data.items():
        kind = _ufl_to_dolfinx_domain[key]
        if binding.subdomains is None:
            domains[kind] = get_integration_domains(kind, value[0], ids[key])
            continue
        own = {binding.subdomains[(key, m)]: m for m in ids[key]}
        found = get_integration_domains(kind, value[0], list(own))
        domains[kind] = sorted((own[i], e) for i, e in found if i in own)
    return domains
