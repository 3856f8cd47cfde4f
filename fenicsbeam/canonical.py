"""Forms that differ only in the names of their data, compiled once.

A chain's beams alternate between two groups (:mod:`fenicsbeam.geometry`), and the code that
makes one group's forms makes the other's: group 1's Newton block is group 0's with group 1's
functions, its cells' subdomain id, and the joints' two sides (which subdomain id holds the
joints where the group is the parent) swapped. UFL's signature tells them apart (it numbers
coefficients in the order they were made, and hashes subdomain ids as they are), so FFCx
generated, and GCC compiled, the same kernels once per group: Lee's frame made twelve forms'
code where seven differ, 4.4 of its 11.3 s cold start (``benchmarks/bench_cold.py``). Where
the groups meet their joints differently, their beams' integrals are still twins: in 3D the
JIT compiles forms in pieces (:func:`fenicsbeam.jit.pieces`).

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
import marshal
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import ufl
from dolfinx import cpp as _cpp
from dolfinx.fem import IntegralType
from dolfinx.fem.forms import _ufl_to_dolfinx_domain, get_integration_domains
from dolfinx.mesh import MeshTags
from ufl.algorithms.domain_analysis import canonicalize_metadata
from ufl.algorithms.signature import compute_multiindex_hashdata
from ufl.classes import Coefficient, Constant, MultiIndex
from ufl.utils.counted import Counted

from .signature import _DATA, Nodes, _Graph, _store_analysis, _Unhandled, fast

__all__ = [
    "Binding",
    "Compiled",
    "FormData",
    "Labels",
    "Numbering",
    "Split",
    "bind",
    "form_data",
    "integration_domains",
    "labels",
    "stored",
]

#: Where a form stores its :class:`Labels` (``Form._cache``).
_CACHE_KEY = "fenicsbeam.canonical.labels"


class _Anonymous(dict[Any, int]):
    """A renumbering that numbers every counted terminal and mesh 0: data without names."""

    def __missing__(self, key: Any) -> int:
        return 0


_ANONYMOUS = _Anonymous()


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


class Compiled(NamedTuple):
    """A form's compiled code: the UFCx form and module computing it, and its binding.

    The binding is the form's data in the order the module takes it (:func:`.canonical.bind`).
    """

    ufcx_form: Any
    module: Any
    binding: Binding


class FormData(NamedTuple):
    """What a DOLFINx form takes of its UFL form, besides the compiled code and its binding.

    Attributes:
        spaces: the arguments' function spaces, in the form's order (test, trial).
        subdomain_data: integral type -> the subdomain data of its measures (UFL's lists).
        mesh: the integration domain's C++ mesh (``dolfinx.mesh.Mesh._cpp_object``).
    """

    spaces: tuple[Any, ...]
    subdomain_data: dict[str, list[Any]]
    mesh: Any


def form_data(form: ufl.Form | FormData) -> FormData:
    """``form``'s :class:`FormData` (a form of one integration domain)."""
    if isinstance(form, FormData):
        return form
    (domain,) = list(form.subdomain_data().keys())
    spaces = tuple(a.ufl_function_space() for a in form.arguments())
    return FormData(spaces, form.subdomain_data()[domain], domain.ufl_cargo())


class Split(NamedTuple):
    """A form compiled in pieces, each with its compiled code.

    The pieces: its beams' integrals and its joints' (:func:`.jit.pieces`), as UFL forms or
    their :class:`FormData` (a recipe's, :mod:`fenicsbeam.recipe`).
    """

    pieces: list[tuple[ufl.Form | FormData, Compiled]]


def _graph(integrands: list[Any], nodes: Nodes | None = None) -> _Graph:
    """The graph of ``integrands`` (one walk, the nodes UFL's equality tells apart)."""
    return (Nodes() if nodes is None else nodes).graph(integrands)


def _anonymous(t: Any) -> int:
    """A number for a terminal's data without its names (the same in every process)."""
    if not isinstance(t, _DATA):
        raise _Unhandled
    text = repr(t._ufl_signature_data_(_ANONYMOUS)).encode("utf-8")
    return int.from_bytes(hashlib.blake2b(text, digest_size=8).digest())


def _integrand(
    graph: _Graph, root: int, anonymous: dict[int, int]
) -> tuple[list[tuple[int, Any]], list[int]]:
    """One integrand's structure without the names of its data, and its data in order.

    Its nodes as a walk from ``root`` first meets them, each as its type and its operands'
    places (which tells apart two data of the same kind: a derivative by the coefficient
    restricted "+" or by the one restricted "-"), the terminals as their data without names
    (free indices numbered as met); and the terminals with names (coefficients, constants,
    arguments, ...), as graph nodes, in the order met.
    """
    codes, operands, terminals = graph.codes, graph.operands, graph.terminals
    place: dict[int, int] = {}
    items: list[tuple[int, Any]] = []
    named: list[int] = []
    indices: dict[Any, int] = {}

    def walk(k: int) -> int:  # (k not yet placed; an operand placed is not walked again)
        code = codes[k]
        if code != -1:
            item: tuple[int, Any] = (
                code, tuple([place[c] if c in place else walk(c) for c in operands[k]])
            )  # fmt: skip
        elif isinstance(terminals[k], MultiIndex):
            item = (-1, compute_multiindex_hashdata(terminals[k], indices))
        else:
            item = (-2, anonymous[k])
            named.append(k)
        found = place[k] = len(items)
        items.append(item)
        return found

    walk(root)
    return items, named


def labels(form: ufl.Form, nodes: Nodes | None = None) -> Labels | None:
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
    found = _labels(form, nodes) if fast() else None
    form._cache[_CACHE_KEY] = found
    return found


def stored(form: ufl.Form) -> Labels | None:
    """The labels :func:`labels` stored on ``form``, without making them (``None``: none)."""
    found = form._cache.get(_CACHE_KEY)
    return found if isinstance(found, Labels) else None


def _labels(form: ufl.Form, nodes: Nodes | None) -> Labels | None:
    integrals = form.integrals()
    ids = [itg.subdomain_id() for itg in integrals]
    if any(not isinstance(i, int) or isinstance(i, bool) for i in ids):
        return None
    kinds = [itg.integral_type() for itg in integrals]
    metadata = [repr(canonicalize_metadata(itg.metadata())) for itg in integrals]
    one_id = len(set(kinds)) == len(set(zip(kinds, ids, strict=True)))
    if one_id and len(set(zip(kinds, metadata, strict=True))) == len(integrals):
        return _labels_in_order(form, kinds, ids, metadata, nodes)
    try:
        graph = _graph([itg.integrand() for itg in integrals], nodes)
        anonymous = {
            k: _anonymous(t) for k, t in graph.terminals.items() if not isinstance(t, MultiIndex)
        }
        walks = {r: _integrand(graph, r, anonymous) for r in graph.roots}
    except (RecursionError, _Unhandled):
        return None
    # (Python's hash of tuples of integers, the same in every process, only orders the
    # integrals: a collision costs at worst a missed twin)
    shape = {r: hash(tuple(items)) for r, (items, _) in walks.items()}
    # what structure_key stores on the form (UFL's analysis: its constants, arguments, ...)
    if _store_analysis(form, list(graph.terminals.values())) is None:
        return None
    # each type's subdomain ids, by the shapes of the integrals they hold (then by id)
    held: dict[tuple[str, int], list[tuple[int, str]]] = {}
    for kind, i, root, meta in zip(kinds, ids, graph.roots, metadata, strict=True):
        held.setdefault((kind, i), []).append((shape[root], meta))
    subdomains: dict[tuple[str, int], int] = {}
    for kind in dict.fromkeys(kinds):
        ranked = sorted((sorted(h), i) for (t, i), h in held.items() if t == kind)
        subdomains.update({(kind, i): c for c, (_, i) in enumerate(ranked)})
    order = sorted(
        range(len(integrals)),
        key=lambda j: (
            kinds[j], subdomains[(kinds[j], ids[j])], shape[graph.roots[j]], metadata[j], j
        ),
    )  # fmt: skip
    # the description: each integral in that order, its terminals numbered as first met
    numbers = _FirstMet()
    data: list[str] = []  # each named terminal's data, in the order met
    met_at: dict[int, int] = {}  # graph node -> its place in ``data``
    description = hashlib.blake2b(digest_size=32)
    for j in order:
        itg = integrals[j]
        head = _head(itg, numbers, subdomains[(kinds[j], ids[j])], metadata[j])
        items, named = walks[graph.roots[j]]
        refs = []
        for k in named:
            r = met_at.get(k)
            if r is None:
                r = met_at[k] = len(data)
                data.append(repr(graph.terminals[k]._ufl_signature_data_(numbers)))
            refs.append(r)
        # (marshal: the structure's integers as bytes, 15 times faster than their repr)
        description.update(marshal.dumps((repr(head), items, refs), 2))
    description.update(marshal.dumps(data, 2))
    key = description.hexdigest()
    met = list(numbers)  # (in the order numbered: each class's numbers increase)
    coefficients = tuple(c for c in met if isinstance(c, Coefficient))
    constants = tuple(c for c in met if isinstance(c, Constant))
    return Labels(key, coefficients, constants, subdomains, dict(numbers))


def _head(itg: ufl.Integral, numbers: _FirstMet, *rest: Any) -> tuple[Any, ...]:
    """An integral's data but its expression: its meshes (numbered as met), type, ``rest``."""
    extra = tuple(
        (d._ufl_signature_data_(numbers), it)
        for d, it in itg.extra_domain_integral_type_map().items()
    )
    return (itg.ufl_domain()._ufl_signature_data_(numbers), itg.integral_type(), extra, *rest)


def _labels_in_order(
    form: ufl.Form, kinds: list[str], ids: list[int], metadata: list[str], nodes: Nodes | None
) -> Labels | None:
    """:func:`labels` of a form whose integrals' order needs no shapes.

    One subdomain id per integral type and one integral per type and quadrature: the order
    is (type, quadrature), and the graph walked in that order is the description (a beam
    piece of a 3D chain's form, :func:`fenicsbeam.jit.pieces`).
    """
    integrals = form.integrals()
    subdomains = {(kind, i): 0 for kind, i in zip(kinds, ids, strict=True)}
    order = sorted(range(len(integrals)), key=lambda j: (kinds[j], metadata[j]))
    try:
        graph = _graph([integrals[j].integrand() for j in order], nodes)
    except (RecursionError, _Unhandled):
        return None
    if _store_analysis(form, list(graph.terminals.values())) is None:
        return None
    numbers = _FirstMet()
    heads = []
    for j in order:
        itg = integrals[j]
        heads.append(_head(itg, numbers, metadata[j]))
    indices: dict[Any, int] = {}
    data = []
    for k in sorted(graph.terminals):  # (in the order met)
        t = graph.terminals[k]
        if isinstance(t, MultiIndex):
            data.append(repr(compute_multiindex_hashdata(t, indices)))
        elif isinstance(t, _DATA):
            data.append(repr(t._ufl_signature_data_(numbers)))
        else:
            return None
    # (marshal, format 2 without references: the integers as bytes, 15 times faster than
    # their repr)
    description = marshal.dumps(
        ("in order", repr(heads), graph.codes, graph.operands, graph.roots, data), 2
    )
    key = hashlib.blake2b(description, digest_size=32).hexdigest()
    met = list(numbers)
    coefficients = tuple(c for c in met if isinstance(c, Coefficient))
    constants = tuple(c for c in met if isinstance(c, Constant))
    return Labels(key, coefficients, constants, subdomains, dict(numbers))


def bind(form: ufl.Form, numbering: Numbering | None) -> Binding:
    """``form``'s data in the order of a module whose form numbered its own by ``numbering``.

    ``None``: the module is ``form``'s own (UFL's order, the same ids).
    """
    found = stored(form) if numbering is not None else None
    if numbering is None or found is None:
        return Binding(tuple(form.coefficients()), tuple(form.constants()), None)
    own = {(t, c): i for (t, i), c in found.subdomains.items()}
    coefficients = tuple(found.coefficients[k] for k in numbering.coefficients)
    constants = tuple(found.constants[k] for k in numbering.constants)
    ids = {(t, m): own[(t, c)] for t, m, c in numbering.subdomains}
    return Binding(coefficients, constants, ids)


def _domains(kind: IntegralType, subdomain: Any, ids: list[int]) -> list[tuple[int, np.ndarray]]:
    """``dolfinx.fem.forms.get_integration_domains``, the same entities.

    Exterior facets are intersected with the mesh's by a mask instead of
    ``np.intersect1d``: numpy's ``np.unique`` in it imports ``numpy.ma`` at a process's
    first call (to ask whether the array is masked), a sixth of a small problem's first
    set-up (``bench_work_precision.py``'s first-run table).
    """
    if kind is not IntegralType.exterior_facet or not isinstance(subdomain, MeshTags):
        return get_integration_domains(kind, subdomain, ids)
    topology = subdomain._cpp_object.topology
    tdim = subdomain.topology.dim
    topology.create_connectivity(tdim - 1, tdim)
    topology.create_connectivity(tdim, tdim - 1)
    exterior = _cpp.mesh.exterior_facet_indices(subdomain.topology)
    out = []
    for i in ids:
        entities = subdomain.find(i)  # (sorted, as the exterior facets)
        entities = entities[np.isin(entities, exterior, assume_unique=True)]
        out.append((i, np.array(_cpp.fem.compute_integration_domains(kind, topology, entities))))
    return out


def integration_domains(
    form: ufl.Form | FormData, ufcx_form: Any, binding: Binding
) -> dict[IntegralType, list[tuple[int, np.ndarray]]]:
    """The entities of each of the module's integrals, from ``form``'s subdomain data.

    What :func:`dolfinx.fem.form` computes, with the module's subdomain ids mapped to the
    form's own (:attr:`Binding.subdomains`).
    """
    data = form_data(form).subdomain_data
    ids: dict[str, list[int]] = {key: [] for key in data}
    offsets = [ufcx_form.form_integral_offsets[i] for i in range(len(IntegralType) + 1)]
    for i in range(len(offsets) - 1):
        for j in range(offsets[i], offsets[i + 1]):
            ids.setdefault(IntegralType(i).name, []).append(ufcx_form.form_integral_ids[j])
    domains = {}
    for key, value in data.items():
        kind = _ufl_to_dolfinx_domain[key]
        if binding.subdomains is None:
            domains[kind] = _domains(kind, value[0], ids[key])
            continue
        own = {binding.subdomains[(key, m)]: m for m in ids[key]}
        found = _domains(kind, value[0], list(own))
        domains[kind] = sorted((own[i], e) for i, e in found if i in own)
    return domains
