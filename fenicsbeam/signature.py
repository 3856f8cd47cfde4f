"""UFL's forms and their signatures (the JIT cache's keys), the same objects, in fewer passes.

A set-up spent a third of its time or more on :meth:`ufl.Form.signature`: a chain's dozen
forms cost 30-50 ms of its 70-90 ms. (On a warm cache the index of :func:`structure_key` now
spares the signatures; a module not yet compiled still needs them.) UFL walks each form's
expression five times for it: to list the arguments and coefficients, to number the counted
terminals, to number the free indices, and to hash every node, on top of the walk that
listed the constants when the form was made. :func:`sign` walks it twice (the terminals in
UFL's order, then the hashes) and stores on the form what UFL would have computed: its
arguments, coefficients and geometric quantities, its terminal numbering and its signature,
the same values to the last character (``tests/unit/test_signature.py`` compares them on
every form of the demos' scenes). FFCx names a module by the signatures, so a module
compiled by FFCx is the one found here and the reverse.

Exactness needs UFL's order of traversal: free indices are numbered in the order a
pre-order walk of each integrand first meets them, with the nodes deduplicated by
structural equality, which this keeps. A node's hash is a function of its structure and the
terminals' data only, so the hashes are memoised by ``id`` (a node met twice, or two equal
nodes, hash the same). :func:`sign` does nothing (UFL computes the signature when asked)
where the UFL functions it follows are not the ones it was written against, compared by
the hash of their modules' files (:func:`fast`), or where a form holds what it does not
handle (base form operators).

UFL also walks a form's whole expression when it makes it, to list its constants. A
problem's forms are made in pieces (each term a form, summed by block, differentiated), so
each big expression was walked two or three times before it was signed: 9-16 % of a warm
set-up (``benchmarks/bench_setup.py``; the README's "Speed").
:func:`make_form` and :func:`integrate` make forms that list their constants when asked
instead (:class:`LazyForm`), and :func:`sign` lists them from the terminals it walks anyway.
They make plain :class:`ufl.Form` objects where :func:`fast` is false.
"""

from __future__ import annotations

import functools
import hashlib
import marshal
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import ufl
import ufl.algorithms.analysis
import ufl.algorithms.signature
import ufl.corealg.traversal
import ufl.form
from ufl.algorithms.domain_analysis import canonicalize_metadata
from ufl.algorithms.signature import compute_multiindex_hashdata
from ufl.argument import BaseArgument
from ufl.classes import (
    Argument,
    Coefficient,
    Constant,
    ConstantValue,
    GeometricQuantity,
    Label,
    Mesh,
    MultiIndex,
)
from ufl.coefficient import BaseCoefficient
from ufl.core.base_form_operator import BaseFormOperator
from ufl.utils.counted import Counted

__all__ = ["LazyForm", "Nodes", "fast", "integrate", "make_form", "sign", "structure_key"]

#: Terminals whose signature data is their own ``_ufl_signature_data_`` (UFL's list).
_DATA = (ConstantValue, Coefficient, Constant, Argument, GeometricQuantity, Label)


def _followed_source() -> str:
    """SHA-256 of the UFL modules whose functions :func:`sign` reproduces.

    (Whole files: ``inspect.getsource`` of the dozen functions takes 14 ms, reading the
    files 0.1 ms; a change anywhere in them switches the fast path off.)
    """
    followed: list[Any] = [
        ufl.algorithms.signature,  # compute_{multiindex,terminal,expression,form}_hashdata
        ufl.algorithms.analysis,  # extract_type, extract_terminals_with_domain
        ufl.corealg.traversal,  # unique_pre_traversal
        ufl.form,  # Form: _analyze_form_arguments, _analyze_domains, terminal_numbering, ...
    ]
    digest = hashlib.sha256()
    try:
        for module in followed:
            digest.update(Path(module.__file__).read_bytes())
    except (OSError, TypeError):  # (no sources installed: follow nothing)
        return ""
    return digest.hexdigest()


#: The hash of UFL 2026.1.0's modules (:func:`_followed_source`).
_WRITTEN_AGAINST = "9b293968f487d1a85c2e0123f838b70ec17c568f189e87b1285a514b46295503"


@functools.cache
def fast() -> bool:
    """UFL's modules are those :func:`sign` was written against: it computes signatures."""
    return _followed_source() == _WRITTEN_AGAINST


class LazyForm(ufl.Form):
    """A :class:`ufl.Form` that lists its constants when first asked, not when it is made.

    ``Form.__init__`` without its walk of the expression (``extract_constants``); the same
    form otherwise, equal to the plain form of the same integrals. Made by
    :func:`make_form` only where :func:`fast` holds: ``ufl/form.py`` is the file this
    follows.
    """

    __slots__ = ()

    def __init__(self, integrals: list[ufl.Integral]):
        ufl.form.BaseForm.__init__(self)
        if not all(isinstance(itg, ufl.Integral) for itg in integrals):
            raise ValueError("Expecting list of integrals.")
        self._integrals = ufl.form._sorted_integrals(integrals)
        self._integration_domains = None
        self._domain_numbering = None
        self._subdomain_data = None
        self._coefficients = None
        self._coefficient_numbering = None
        self._constant_numbering = None
        self._terminal_numbering = None
        self._base_form_operators = None
        self._constants = None  # (listed by constants() or sign())
        self._hash = None
        self._signature = None
        self._cache: dict[Any, Any] = {}

    def constants(self) -> Any:
        """The constants, sorted by count (UFL's ``extract_constants``)."""
        if self._constants is None:
            self._constants = ufl.algorithms.analysis.extract_constants(self)
        return self._constants

    def equals(self, other: Any) -> bool:
        """``Form.equals``, for which a form of another class is another form."""
        if not isinstance(other, ufl.Form):
            return False
        if len(self._integrals) != len(other._integrals) or hash(self) != hash(other):
            return False
        return all(a == b for a, b in zip(self._integrals, other._integrals, strict=True))


def make_form(integrals: list[ufl.Integral]) -> ufl.Form:
    """``ufl.Form(integrals)``, without UFL's walk of the expression (:class:`LazyForm`)."""
    return LazyForm(integrals) if fast() else ufl.Form(integrals)


def integrate(integrand: ufl.core.expr.Expr, measure: ufl.Measure) -> ufl.Form:
    """``integrand * measure``, made by :func:`make_form`.

    UFL makes the form (and checks the integrand) where the measure names no domain or
    several subdomains, or is an intersection, and where the integrand is not a scalar.
    """
    subdomain_id, domain = measure.subdomain_id(), measure.ufl_domain()
    if (
        not fast() or domain is None or isinstance(subdomain_id, tuple)
        or measure.intersect_measures() or not isinstance(integrand, ufl.core.expr.Expr)
        or integrand.ufl_shape or integrand.ufl_free_indices
    ):  # fmt: skip
        return integrand * measure  # type: ignore[no-any-return]
    integral = ufl.Integral(
        integrand, measure.integral_type(), domain, subdomain_id, measure.metadata(),
        measure.subdomain_data(),
    )  # fmt: skip
    return LazyForm([integral])


def sign(form: Any) -> None:
    """Compute and store UFL's signature of the :class:`ufl.Form` ``form``.

    What UFL computes on the way goes into the form's own caches too. A no-op where the
    form has its signature already, or where :func:`fast` is false, or the form holds base
    form operators: UFL then computes it when asked.
    """
    if form._signature is not None or not fast():
        return
    analysed = _analyse(form)
    if analysed is None:
        return
    terminal_digest, integral_data = analysed
    # 3. Each node's hash from its operands' (compute_expression_hashdata), post-order
    sha = hashlib.sha512
    digest: dict[int, bytes] = {}
    hashdata = []
    for itg, rest in zip(form.integrals(), integral_data, strict=True):
        root = itg.integrand()
        stack = [root]
        while stack:
            e = stack[-1]
            key = id(e)
            if key in digest:
                stack.pop()
            elif e._ufl_is_terminal_:
                digest[key] = terminal_digest[e]
                stack.pop()
            else:
                ops = e.ufl_operands
                pending = [op for op in ops if id(op) not in digest]
                if pending:
                    stack.extend(pending)
                    continue
                node = [e._ufl_typecode_, *[digest[id(op)] for op in ops]]
                digest[key] = sha(str(node).encode("utf-8")).digest()
                stack.pop()
        hashdata.append((digest[id(root)], *rest))
    form._signature = hashlib.sha512(str(hashdata).encode("utf-8")).hexdigest()


@dataclass
class _Graph:
    """A form's expressions as one graph of distinct nodes (by UFL's equality), in post-order.

    Node ``k``: its type code (-1 for a terminal), its operands' nodes; the terminals by node;
    each integrand's root node, in the order the integrands were given.
    """

    codes: list[int]
    operands: list[tuple[int, ...]]
    terminals: dict[int, Any]
    roots: list[int]


class Nodes:
    """The distinct nodes of many forms' expressions (by UFL's equality), each walked once.

    A problem's forms share most of their nodes: a Newton block holds its residual's
    expression under the derivative, a chain's blocks hold their groups' energies (Lee's
    frame's graphs of labels hold more than twice as many nodes as are distinct:
    ``tests/unit/test_canonical.py``). With one ``Nodes``
    for them all, :func:`structure_key` and :func:`.canonical.labels` walk UFL's objects
    once per distinct node, and number each form's graph but the first over integers. It
    keeps the integrands it walked, so their ids stay theirs while it lives.
    """

    def __init__(self) -> None:
        self._met: dict[int, int] = {}  # a node's number by its id
        #: a terminal's number by UFL's equality, an operator's by its type and operands
        self._place: dict[Any, int] = {}
        self._codes: list[int] = []
        self._operands: list[tuple[int, ...]] = []
        self._terminals: dict[int, Any] = {}
        self._kept: list[Any] = []

    def _visit(self, e: Any) -> int:
        k = self._met.get(id(e))
        if k is not None:
            return k
        if e._ufl_is_terminal_:
            k = self._place.get(e)
            if k is None:
                k = self._place[e] = len(self._codes)
                self._codes.append(-1)
                self._operands.append(())
                self._terminals[k] = e
        elif isinstance(e, BaseFormOperator):
            raise _Unhandled
        else:
            code, children = e._ufl_typecode_, tuple([self._visit(op) for op in e.ufl_operands])
            k = self._place.get((code, children))
            if k is None:
                k = self._place[code, children] = len(self._codes)
                self._codes.append(code)
                self._operands.append(children)
        self._met[id(e)] = k
        return k

    def graph(self, integrands: list[Any]) -> _Graph:
        """The graph of ``integrands``, numbered as a walk of them alone numbers it.

        Their distinct nodes in post-order, as first met. The first graph of a ``Nodes`` is
        its walk's; a later one is renumbered from the nodes walked, as integers.
        """
        fresh = not self._codes
        shared = [self._visit(e) for e in integrands]
        self._kept.extend(integrands)
        codes, operands, terminals = self._codes, self._operands, self._terminals
        if fresh:  # (the first graph walked is numbered as its walk met it)
            return _Graph(list(codes), list(operands), dict(terminals), shared)
        local: dict[int, int] = {}
        graph = _Graph([], [], {}, [])

        def walk(g: int) -> int:
            k = local.get(g)
            if k is not None:
                return k
            children = tuple([walk(c) for c in operands[g]])
            k = local[g] = len(graph.codes)
            graph.codes.append(codes[g])
            graph.operands.append(children)
            if codes[g] == -1:
                graph.terminals[k] = terminals[g]
            return k

        graph.roots = [walk(g) for g in shared]
        return graph


def structure_key(form: Any, nodes: Nodes | None = None) -> str | None:
    """A digest of what UFL's signature of ``form`` is made of, without UFL's hashing.

    One walk of the integrands lists their distinct nodes in post-order, each as its type
    and the places of its operands, and each terminal as UFL's data of it (the data UFL's
    digest of it is made from), the counted terminals numbered as UFL numbers them and the
    free indices as this walk first meets them (a consistent renaming, as UFL's own
    numbering is). With the rest of each integral's data, that is what the signature
    hashes; it is serialised by ``marshal`` and hashed once (BLAKE2b), in a fraction of the
    time of the signature's walks and node-by-node SHA-512 (``benchmarks/bench_setup.py``).

    Nodes are told apart as UFL's equality tells them apart, as its signature's cache of
    hashes does (``compute_expression_hashdata``): terminals by that equality, operators by
    their type and their operands' places (:class:`Nodes`). So the key does not depend on
    how the expression shares its nodes (which UFL's caches of small objects, and the
    garbage collector, decide). Two forms with the same key have the same signature. The walk
    stores on the form what :func:`sign` would (constants, arguments, coefficients,
    terminal numbering), and the key. With ``nodes``, the forms it walks share UFL's nodes
    walked once (:class:`Nodes`). ``None`` where :func:`sign` would do nothing, or the
    expression is deeper than Python's recursion.
    """
    found = form._cache.get(_KEY, False)
    if found is False:
        found = form._cache[_KEY] = _structure_key(form, nodes)
    return found  # type: ignore[no-any-return]


#: Where a form stores its :func:`structure_key` (``Form._cache``).
_KEY = "fenicsbeam.signature.structure_key"


def _structure_key(form: Any, nodes: Nodes | None) -> str | None:
    if not fast():
        return None
    try:
        graph = (Nodes() if nodes is None else nodes).graph(
            [itg.integrand() for itg in form.integrals()]
        )
    except (RecursionError, _Unhandled):
        return None
    terminals = list(graph.terminals.values())  # (in the order met)
    renumbering = _store_analysis(form, terminals)
    if renumbering is None:
        return None
    data = []
    indices: dict[Any, int] = {}
    for e in terminals:  # (in the order met: the free indices numbered so)
        if isinstance(e, MultiIndex):
            data.append(repr(compute_multiindex_hashdata(e, indices)))
        elif isinstance(e, _DATA):
            data.append(repr(e._ufl_signature_data_(renumbering)))
        else:  # (UFL raises on it)
            return None
    # (marshal, format 2 without references: the graph's integers as bytes)
    description = marshal.dumps(
        (
            graph.codes, graph.operands, graph.roots, data,
            repr(_integral_data(form, renumbering)),
        ),
        2,
    )  # fmt: skip
    return hashlib.blake2b(description, digest_size=32).hexdigest()


class _Unhandled(Exception):
    """A node that :func:`structure_key` and :func:`.canonical.labels` do not describe.

    Base form operators, unknown terminals.
    """


def _analyse(form: Any) -> tuple[dict[Any, bytes], list[tuple[Any, ...]]] | None:
    """What :func:`sign` hashes the expressions with.

    UFL's digest of each terminal's data (indices numbered as a pre-order walk first meets
    them) and each integral's data but its expression's hash; stores the form's analysis
    (:func:`_store_analysis`). ``None`` where UFL would raise or the form holds base form
    operators.
    """
    integrals = form.integrals()
    # 1. The unique terminals of each integrand in UFL's pre-order (compute_terminal_hashdata)
    terminals: list[Any] = []
    for itg in integrals:
        root = itg.integrand()
        visited = {root}
        lifo = [root]
        while lifo:
            e = lifo.pop()
            if e._ufl_is_terminal_:
                terminals.append(e)
                continue
            if isinstance(e, BaseFormOperator):
                return None
            for op in e.ufl_operands:
                if op not in visited:
                    visited.add(op)
                    lifo.append(op)
    renumbering = _store_analysis(form, list(dict.fromkeys(terminals)))
    if renumbering is None:
        return None
    # 2. The terminals' data, indices numbered as first met
    data: dict[Any, Any] = {}
    indices: dict[Any, int] = {}
    for t in terminals:
        if t in data:
            continue
        if isinstance(t, MultiIndex):
            data[t] = compute_multiindex_hashdata(t, indices)
        elif isinstance(t, _DATA):
            data[t] = t._ufl_signature_data_(renumbering)
        else:  # (UFL raises on it: let it)
            return None
    sha = hashlib.sha512
    terminal_digest = {t: sha(str([d]).encode("utf-8")).digest() for t, d in data.items()}
    return terminal_digest, _integral_data(form, renumbering)


def _store_analysis(form: Any, unique: list[Any]) -> dict[Any, int] | None:
    """Store the form's constants, arguments, coefficients and terminal numbering as UFL would.

    From its distinct terminals, in any order; returns the renumbering of the terminals'
    data, ``None`` where UFL would raise.
    """
    if form._constants is None:  # (a LazyForm's, as extract_constants lists them)
        form._constants = _by_count([t for t in unique if isinstance(t, Constant)])
    if form._arguments is None or form._coefficients is None:
        if not _analyse_arguments(form, unique):
            return None
    if form._terminal_numbering is None:
        by_class: dict[type, list[Any]] = {}
        for t in unique:
            if isinstance(t, Counted):
                by_class.setdefault(t._counted_class, []).append(t)
        form._terminal_numbering = {
            e: i for group in by_class.values() for i, e in enumerate(_by_count(group))
        }
    renumbering = dict(form.domain_numbering())
    renumbering.update(form._terminal_numbering)
    return renumbering


def _integral_data(form: Any, renumbering: dict[Any, int]) -> list[tuple[Any, ...]]:
    """Each integral's data in its signature, but its expression's hash."""
    return [
        (
            itg.ufl_domain()._ufl_signature_data_(renumbering),
            itg.integral_type(),
            tuple(
                (d._ufl_signature_data_(renumbering), it)
                for d, it in itg.extra_domain_integral_type_map().items()
            ),
            itg.subdomain_id(),
            canonicalize_metadata(itg.metadata()),
        )
        for itg in form.integrals()
    ]


def _by_count(items: list[Any]) -> list[Any]:
    return sorted(items, key=lambda x: x.count())


def _analyse_arguments(form: Any, unique: list[Any]) -> bool:
    """``Form._analyze_form_arguments`` from the terminals; false where UFL would raise."""
    arguments = [t for t in unique if isinstance(t, BaseArgument)]
    coefficients = [t for t in unique if isinstance(t, BaseCoefficient)]
    quantities = [t for t in unique if isinstance(t, GeometricQuantity)]
    numbers = {f: (f.number(), f.part()) for f in arguments}
    counts = {f: f.count() for f in coefficients}
    if len(numbers) != len(set(numbers.values())) or len(counts) != len(set(counts.values())):
        return False
    if not all(isinstance(g._domain, Mesh) for g in quantities):
        return False
    kinds: dict[Any, tuple[str, int]] = {}
    for g in quantities:
        kind: Any = type(g)  # (its UFL name)
        kinds[g] = (kind.name, g._domain._ufl_id)
    if len(kinds) != len(set(kinds.values())):
        return False
    form._arguments = tuple(sorted(set(arguments), key=lambda x: x.number()))
    form._coefficients = tuple(_by_count(list(set(coefficients))))
    form._geometric_quantities = sorted(quantities, key=kinds.__getitem__)
    return True
