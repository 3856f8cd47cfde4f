r"""The half-angle chain rule at the element level: FFCx kernels wrapped in C.

The planar ``"half-angle"`` problem's forms are written on :math:`y = (u_1, u_2, c, s)` per
node, its Newton unknowns are :math:`x = (u_1, u_2, \theta)`, with :math:`y_i = \phi(x_i)`
(:mod:`fenicsbeam.reduced`). The map is nodal, so the chain rule :math:`R_x = T^T R_y`,
:math:`J_x = T^T J_y T (+ D)` holds element by element: each element tensor of a form in
:math:`y` is multiplied by the element's :math:`T_e` (block diagonal, one
:math:`4\times3` block per node: identity on u, :math:`\tfrac12(-s, c)` from :math:`\theta`)
before assembly. :func:`chain_rule_forms` makes, for every form whose test or trial
function is a group's :math:`y`, a UFCx form for the same integrals on :math:`x`'s spaces
whose kernels call FFCx's and then apply :math:`T_e`, which they read from the element's
own nodal :math:`(c, s)`: the group's :math:`y` function is appended to the form's
coefficients and packed in every integral. DOLFINx then assembles :math:`x`'s residual and
Newton matrix directly (block-sparse with 3 x 3 node blocks, Dirichlet conditions on
:math:`x`), at the cost of the :math:`y` kernels. The Newton matrix's kernels also add the
diagonal term :math:`D`, from the element vectors of a residual in :math:`y` whose kernels
they call too (:func:`chain_rule_forms`' ``diagonals``).

The same slot handling serves a second, simpler library: :func:`shifted_kernels`, kernels
that read their data at offsets, for a 3D form joined from pieces compiled apart
(:func:`fenicsbeam.jit.pieces`).
"""

from __future__ import annotations

import ctypes
import functools
import os
import shutil
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mpi4py import MPI

import dolfinx
import dolfinx.fem
import numpy as np
import ufl
from dolfinx.fem import IntegralType
from dolfinx.fem.forms import form_cpp_class

from . import clib
from .canonical import Binding, Compiled, FormData, form_data, integration_domains

__all__ = ["chain_rule_forms", "diagonal_blocks", "is_mapped", "shifted_kernels"]

#: UFCx integral types in the order of ``form_integral_offsets``
_RESTRICTIONS = {0: 1, 1: 1, 2: 2, 3: 1, 4: 1}

_HELPERS = r"""
#include <stdint.h>
#include <string.h>

typedef void fb_kernel(double*, const double*, const double*, const double*, const int*,
                       const uint8_t*, void*);

/* One argument of an element tensor: restrictions, nodes per cell, block size in y and in
   x, and per restriction the offset in w of the group's nodal (u1, u2, c, s) (-1: not a
   group's argument, the identity). */
typedef struct { int R, n, bs4, bs3, off[2]; } fb_arg;

/* For each x-layout index: two y-layout indices and their weights (the rows of T^T). */
static int fb_map(const fb_arg* a, const double* w, int* idx, double* wt)
{
  int m = 0;
  for (int r = 0; r < a->R; ++r)
    for (int k = 0; k < a->n; ++k)
      for (int c = 0; c < a->bs3; ++c, ++m)
      {
        const int base = (r * a->n + k) * a->bs4;
        if (a->off[r] < 0 || c < 2)
        {
          idx[2 * m] = idx[2 * m + 1] = base + c;
          wt[2 * m] = 1.0;
          wt[2 * m + 1] = 0.0;
        }
        else
        {
          const double* q = w + a->off[r] + 4 * k;
          idx[2 * m] = base + 2;
          idx[2 * m + 1] = base + 3;
          wt[2 * m] = -0.5 * q[3];
          wt[2 * m + 1] = 0.5 * q[2];
        }
      }
  return m;
}

/* A += T_r^T A4 T_c (T_c = 1 for a vector). */
static void fb_apply(double* restrict A, const double* restrict A4, const double* restrict w,
                     const fb_arg* rows, const fb_arg* cols)
{
  int ri[256], ci[256];
  double rw[256], cw[256];
  const int m = fb_map(rows, w, ri, rw);
  int n = 1, C4 = 1;
  if (cols)
  {
    n = fb_map(cols, w, ci, cw);
    C4 = cols->R * cols->n * cols->bs4;
  }
  else
  {
    ci[0] = ci[1] = 0;
    cw[0] = 1.0;
    cw[1] = 0.0;
  }
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < n; ++j)
    {
      double v = 0.0;
      for (int a = 0; a < 2; ++a)
        for (int b = 0; b < 2; ++b)
          v += rw[2 * i + a] * cw[2 * j + b] * A4[ri[2 * i + a] * C4 + ci[2 * j + b]];
      A[i * n + j] += v;
    }
}

/* A += D (A square, in x): on each angle's diagonal entry -1/4 (c, s).(r_c, r_s), with r
   the element's residual in y and (c, s) the node's. */
static void fb_add_D(double* restrict A, const double* restrict r, const double* restrict w,
                     const fb_arg* a)
{
  const int m = a->R * a->n * a->bs3;
  int i = 0;
  for (int rr = 0; rr < a->R; ++rr)
    for (int k = 0; k < a->n; ++k)
      for (int c = 0; c < a->bs3; ++c, ++i)
        if (a->off[rr] >= 0 && c == 2)
        {
          const double* q = w + a->off[rr] + 4 * k;
          const int base = (rr * a->n + k) * a->bs4;
          A[i * m + i] += -0.25 * (q[2] * r[base + 2] + q[3] * r[base + 3]);
        }
}
"""

#: Wrappers per library (a copy of the library is loaded when a process needs more).
SLOTS = 256

_SLOT_CODE = r"""
#define FB_SLOTS SLOTS_
static fb_kernel* fb_kernels[FB_SLOTS];
static fb_kernel* fb_diagonals[FB_SLOTS];
static fb_arg fb_rows[FB_SLOTS], fb_cols[FB_SLOTS];
static int fb_rank[FB_SLOTS], fb_size[FB_SLOTS], fb_dw[FB_SLOTS], fb_dc[FB_SLOTS];

/* Slot k: the kernel in y (0: none), and for a square form the kernel of the residual in y
   whose (c, s) rows give D (0: none), which reads its data at w + dw, c + dc. */
void fb_set(int k, uintptr_t kernel, int rank, const int* rows, const int* cols,
            uintptr_t diagonal, int dw, int dc)
{
  fb_kernels[k] = (fb_kernel*)kernel;
  fb_diagonals[k] = (fb_kernel*)diagonal;
  fb_dw[k] = dw;
  fb_dc[k] = dc;
  fb_rank[k] = rank;
  fb_rows[k] = (fb_arg){rows[0], rows[1], rows[2], rows[3], {rows[4], rows[5]}};
  fb_size[k] = rows[0] * rows[1] * rows[2];
  if (rank == 2)
  {
    fb_cols[k] = (fb_arg){cols[0], cols[1], cols[2], cols[3], {cols[4], cols[5]}};
    fb_size[k] *= cols[0] * cols[1] * cols[2];
  }
}

static void fb_run(int k, double* restrict A, const double* restrict w,
                   const double* restrict c, const double* restrict x,
                   const int* restrict e, const uint8_t* restrict p, void* d)
{
  double A4[4096];
  if (fb_kernels[k])
  {
    memset(A4, 0, sizeof(double) * fb_size[k]);
    fb_kernels[k](A4, w, c, x, e, p, d);
    fb_apply(A, A4, w, &fb_rows[k], fb_rank[k] == 2 ? &fb_cols[k] : NULL);
  }
  if (fb_diagonals[k])
  {
    const fb_arg* a = &fb_rows[k];
    memset(A4, 0, sizeof(double) * a->R * a->n * a->bs4);
    fb_diagonals[k](A4, w + fb_dw[k], c + fb_dc[k], x, e, p, d);
    fb_add_D(A, A4, w, a);
  }
}

#define FB_WRAP(k)                                                                    \
  static void fb_wrap_##k(double* restrict A, const double* restrict w,              \
                          const double* restrict c, const double* restrict x,        \
                          const int* restrict e, const uint8_t* restrict p, void* d) \
  {                                                                                  \
    fb_run(k, A, w, c, x, e, p, d);                                                  \
  }
"""

#: Largest element tensor in y (doubles) and x-layout size per argument the C code holds.
_MAX_TENSOR, _MAX_ROWS = 4096, 128


def _library_source() -> str:
    wraps = "".join(f"FB_WRAP({k})\n" for k in range(SLOTS))
    table = ", ".join(f"fb_wrap_{k}" for k in range(SLOTS))
    return (
        _HELPERS + _SLOT_CODE.replace("SLOTS_", str(SLOTS)) + wraps
        + f"fb_kernel* const fb_wrappers[FB_SLOTS] = {{{table}}};\n"
        + "uintptr_t fb_wrapper(int k) { return (uintptr_t)fb_wrappers[k]; }\n"
    )  # fmt: skip


@dataclass(frozen=True)
class _Arg:
    """An argument of a form: its y and x spaces' layout and the mapped group, if any."""

    nodes: int
    bs4: int
    bs3: int
    group: dolfinx.fem.Function | None  # the group's y function (T's data), or None
    space: Any  # the argument's space in the form on x


def _layout(V: Any) -> tuple[int, int]:
    return V.dofmap.dof_layout.num_dofs, V.dofmap.bs


def _build(comm: MPI.Comm, root: Path, source: str, name: str) -> Path:
    """A wrappers' shared library (plain C, the same for every problem), built once.

    Collective: rank 0 compiles (:func:`fenicsbeam.clib.build_code`), and its error is every
    rank's.
    """
    error, target = "", None
    if comm.rank == 0:
        try:
            target = clib.build_code(source, root, name)
        except RuntimeError as compiler:
            error = f"JIT: {compiler}"
    error, target = comm.bcast((error, target), root=0)
    if error:
        raise RuntimeError(error)
    assert target is not None
    return target


class _Libraries:
    """The loaded copies of a wrappers' library and their free slots (per process).

    ``source``: the library's C code, of ``slots`` wrappers; ``declare`` gives a loaded copy
    its functions' types.
    """

    def __init__(
        self, source: Callable[[], str], prefix: str, slots: int,
        declare: Callable[[ctypes.CDLL], None],
    ) -> None:  # fmt: skip
        self.loaded: list[ctypes.CDLL] = []
        self.free: list[tuple[int, int]] = []  # (library, slot)
        self.source, self.prefix, self.slots, self.declare = source, prefix, slots, declare

    def acquire(self, count: int, comm: MPI.Comm, root: Path) -> list[tuple[ctypes.CDLL, int]]:
        """``count`` free slots (collective: every rank loads the same copies)."""
        target = None
        if not self.loaded or len(self.free) < count:
            target = _build(comm, root, self.source(), self.prefix)
        while len(self.free) < count:
            assert target is not None
            copy = target
            if self.loaded:  # another copy: its own static tables (dlopen shares a path)
                copy = target.with_name(f"{target.stem}.{os.getpid()}.{len(self.loaded)}.so")
                shutil.copyfile(target, copy)
            library = ctypes.CDLL(str(copy))
            self.declare(library)
            if copy != target:
                copy.unlink()  # (loaded: the file is no longer needed)
            self.free += [(len(self.loaded), k) for k in range(self.slots)]
            self.loaded.append(library)
        taken, self.free = self.free[:count], self.free[count:]
        return [(self.loaded[i], k) for i, k in taken]

    def release(self, slots: list[tuple[int, int]]) -> None:
        self.free += slots


def _declare_wrappers(library: ctypes.CDLL) -> None:
    library.fb_wrapper.restype = ctypes.c_void_p
    ints = ctypes.POINTER(ctypes.c_int)
    library.fb_set.argtypes = [
        ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ints, ints, ctypes.c_void_p, ctypes.c_int,
        ctypes.c_int,
    ]  # fmt: skip


_LIBRARIES = _Libraries(_library_source, "fenicsbeam_nodal", SLOTS, _declare_wrappers)

#: Shifted kernels per library: few are needed at once (the joints' kernels of a 3D chain's
#: groups' forms), and 64 compile in 0.15 s where 256 took 0.6 s.
SHIFT_SLOTS = 64

_SHIFT_CODE = r"""
#include <stdint.h>

typedef void fb_kernel(double*, const double*, const double*, const double*, const int*,
                       const uint8_t*, void*);

/* Slot k calls its kernel with w + fb_w[k] and c + fb_c[k]: a kernel of a form made of
   several modules' integrals, which reads its own module's data (fenicsbeam.jit). */
static fb_kernel* fb_kernels[SLOTS_];
static int fb_w[SLOTS_], fb_c[SLOTS_];

void fb_set_shift(int k, uintptr_t kernel, int w, int c)
{
  fb_kernels[k] = (fb_kernel*)kernel;
  fb_w[k] = w;
  fb_c[k] = c;
}

#define FB_SHIFT(k)                                                                   \
  static void fb_shift_##k(double* A, const double* w, const double* c, const double* x, \
                           const int* e, const uint8_t* p, void* d)                   \
  {                                                                                   \
    fb_kernels[k](A, w + fb_w[k], c + fb_c[k], x, e, p, d);                           \
  }
"""


def _shift_source() -> str:
    shifts = "".join(f"FB_SHIFT({k})\n" for k in range(SHIFT_SLOTS))
    table = ", ".join(f"fb_shift_{k}" for k in range(SHIFT_SLOTS))
    return (
        _SHIFT_CODE.replace("SLOTS_", str(SHIFT_SLOTS)) + shifts
        + f"fb_kernel* const fb_shifts[{SHIFT_SLOTS}] = {{{table}}};\n"
        + "uintptr_t fb_shift(int k) { return (uintptr_t)fb_shifts[k]; }\n"
    )  # fmt: skip


def _declare_shifts(library: ctypes.CDLL) -> None:
    library.fb_shift.restype = ctypes.c_void_p
    library.fb_set_shift.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_int]


_SHIFTS = _Libraries(_shift_source, "fenicsbeam_shift", SHIFT_SLOTS, _declare_shifts)


def shifted_kernels(
    kernels: list[tuple[int, int, int]], comm: MPI.Comm, cache: Path, owner: Any
) -> list[int]:
    """Kernels that read their coefficients and constants at offsets (collective).

    ``kernels``: (kernel pointer, offset in w, offset in c) each; the pointers of wrappers
    that call each kernel with ``w + offset``, ``c + offset``, for a form whose integrals
    come from several modules, each module's data after the others' (:mod:`fenicsbeam.jit`).
    The wrappers' slots are freed with ``owner``, which must outlive the forms using them.
    """
    slots = _SHIFTS.acquire(len(kernels), comm, cache)
    numbers = [(_SHIFTS.loaded.index(lib), k) for lib, k in slots]
    weakref.finalize(owner, _SHIFTS.release, numbers)
    pointers = []
    for (kernel, w, c), (library, k) in zip(kernels, slots, strict=True):
        library.fb_set_shift(k, kernel, w, c)
        pointers.append(int(library.fb_shift(k)))
    return pointers


class _Wrapped:
    """The forms on x and what must stay alive while they are used."""

    def __init__(self) -> None:
        self.keep: list[Any] = []
        self.forms: dict[int, dolfinx.fem.Form] = {}


@dataclass
class _Diagonal:
    """The residual in y whose element vectors' (c, s) rows give a square form's D.

    Its coefficients follow the plan's from ``coefficient`` on, its constants from
    ``constant`` (doubles) on.
    """

    form: ufl.Form | FormData
    ufcx_form: Any
    module: Any
    binding: Binding
    coefficient: int
    constant: int


@dataclass(frozen=True)
class _Integral:
    """An integral of a form on x: the y form's (``j``) and the D residual's (``d``)."""

    type: int  # UFCx integral type
    id: int  # its subdomain id in the form on x
    j: int | None  # index of the y form's integral (None: D only)
    d: int | None  # index of the D residual's integral (None: no D)


@dataclass
class _Plan:
    """One form in y, to be made on x's spaces.

    Its coefficients in UFCx order with the groups' y appended (and a square form's D
    residual's after them), their offsets in the packed coefficient data, and its
    constants (the D residual's after them).
    """

    form: ufl.Form | FormData
    ufcx_form: Any
    module: Any
    specs: list[_Arg]
    coefficients: list[Any]
    n: int  # the compiled form's own coefficients
    offsets: list[int]
    binding: Binding  # the form's data in the module's order
    constants: list[Any]
    diagonal: _Diagonal | None

    @functools.cached_property
    def integrals(self) -> list[_Integral]:
        """The integrals of the form on x, by type then id: the y form's and the D residual's.

        The D residual's integrals are paired with the form's of the same type and (own)
        subdomain id; one the form lacks gets an id after the form's of its type (-1, all
        entities, stays first).
        """
        form = _ids(self.ufcx_form, self.binding)
        if self.diagonal is None:
            return [_Integral(t, m, j, None) for t, m, j, _ in form]
        D = self.diagonal
        paired = {(t, own): j for t, _, j, own in form}
        extra: dict[int, list[tuple[int, int]]] = {}  # type -> (own id, D's index)
        matched: dict[int, int] = {}  # the form's index -> D's
        for t, _, d, own in _ids(D.ufcx_form, D.binding):
            if (t, own) in paired:
                matched[paired[(t, own)]] = d
            else:
                extra.setdefault(t, []).append((own, d))
        out = []
        for t in range(len(_RESTRICTIONS)):
            mine = [(m, j) for tt, m, j, _ in form if tt == t]
            more = sorted(extra.get(t, []))
            if more and more[0][0] == -1:  # (all entities: first)
                out.append(_Integral(t, -1, None, more.pop(0)[1]))
            out += [_Integral(t, m, j, matched.get(j)) for m, j in mine]
            top = max([m for m, _ in mine], default=-1)
            out += [_Integral(t, top + 1 + i, None, d) for i, (_, d) in enumerate(more)]
        return out

    def spec(self, s: _Arg, integral_type: int) -> tuple[int, int, int, int, int, int]:
        """``fb_arg`` of an argument in one integral: R, nodes, bs in y and x, offsets."""
        R = _RESTRICTIONS[integral_type]
        off = [-1, -1]
        if s.group is not None:  # the appended copy: packed in every integral
            k = next(
                i for i in range(self.n, len(self.coefficients)) if self.coefficients[i] is s.group
            )
            o = self.offsets
            off = [o[k], -1] if R == 1 else [2 * o[k], o[k] + o[k + 1]]
        return (R, s.nodes, s.bs4, s.bs3, off[0], off[1])


def _ids(ufcx_form: Any, binding: Binding) -> list[tuple[int, int, int, int]]:
    """(type, id, index, the form's own id) of each integral of a module's form."""
    offsets = ufcx_form.form_integral_offsets
    out = []
    for t in range(len(_RESTRICTIONS)):
        name = IntegralType(t).name
        for j in range(offsets[t], offsets[t + 1]):
            m = ufcx_form.form_integral_ids[j]
            own = m if binding.subdomains is None else binding.subdomains.get((name, m), m)
            out.append((t, m, j, own))
    return out


def _mapped_group(
    V: Any, x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function]
) -> tuple[dolfinx.fem.Function, dolfinx.fem.Function] | None:
    """(x, y) of the block whose y space is ``V``, if it has the half-angle map."""
    return next(
        ((fx, fy) for fx, fy in zip(x, y, strict=True) if fx is not fy and fy.function_space is V),
        None,
    )


def is_mapped(
    form: ufl.Form | FormData, x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function]
) -> bool:
    """Some argument of ``form`` is a mapped group's (its form on x is the chain rule)."""
    return any(_mapped_group(V, x, y) for V in form_data(form).spaces)


def diagonal_blocks(J: Any, F_D: Any) -> list[tuple[Any, Any]]:
    """(Newton-matrix block, the residual in y giving its D) of each block's diagonal.

    ``J``: one form or blocks (nested lists), ``F_D``: one residual or one per block (their
    forms, form data or anything in their place).
    """
    if not isinstance(J, list):
        return [(J, F_D)]
    return [(J[i][i], F_D[i]) for i in range(len(J))]


def _own_coefficients(ufcx_form: Any, binding: Binding) -> list[Any]:
    """A module's form's coefficients, in UFCx order."""
    positions = ufcx_form.original_coefficient_positions
    return [binding.coefficients[positions[i]] for i in range(ufcx_form.num_coefficients)]


def _plan(
    form: ufl.Form | FormData, compiled: dict[int, Compiled],
    x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function],
    diagonal: ufl.Form | FormData | None = None,
) -> _Plan:  # fmt: skip
    ufcx_form, module, binding = compiled[id(form)]
    specs = []
    for V4 in form_data(form).spaces:
        nodes, bs4 = _layout(V4)
        pair = _mapped_group(V4, x, y)
        if pair is None:
            specs.append(_Arg(nodes, bs4, bs4, None, V4))
        else:
            V3 = pair[0].function_space
            specs.append(_Arg(nodes, bs4, _layout(V3)[1], pair[1], V3))
    n = ufcx_form.num_coefficients
    coefficients = _own_coefficients(ufcx_form, binding)
    for s in specs:
        if s.group is not None and all(s.group is not f for f in coefficients[n:]):
            coefficients.append(s.group)
    constants = list(binding.constants)
    D = None
    if diagonal is not None:
        d_ufcx, d_module, d_binding = compiled[id(diagonal)]
        first = sum(c.value.size for c in constants)
        D = _Diagonal(diagonal, d_ufcx, d_module, d_binding, len(coefficients), first)
        coefficients += _own_coefficients(d_ufcx, d_binding)
        constants += d_binding.constants
    sizes = [_layout(f.function_space)[0] * _layout(f.function_space)[1] for f in coefficients]
    offsets = [sum(sizes[:k]) for k in range(len(sizes) + 1)]
    return _Plan(form, ufcx_form, module, specs, coefficients, n, offsets, binding, constants, D)


def _ufcx_form(plan: _Plan, pointers: list[int], keep: list[Any]) -> Any:
    """A UFCx form like the plan's with the wrapped kernels ``pointers``, y appended.

    With a D residual: its integrals that the plan's form lacks added, its coefficients and
    constants appended.
    """
    old, ffi = plan.ufcx_form, plan.module.ffi
    new = ffi.new("ufcx_form*")
    for field in ("signature", "rank"):
        setattr(new, field, getattr(old, field))
    D = plan.diagonal
    integrals_x = plan.integrals
    if D is None:
        for field in ("num_constants", "constant_ranks", "constant_shapes", "constant_name_map",
                      "form_integral_ids", "form_integral_offsets"):  # fmt: skip
            setattr(new, field, getattr(old, field))
    else:
        forms = (old, D.ufcx_form)
        ranks = [f.constant_ranks[i] for f in forms for i in range(f.num_constants)]
        shapes = [f.constant_shapes[i] for f in forms for i in range(f.num_constants)]
        cnames = [f.constant_name_map[i] for f in forms for i in range(f.num_constants)]
        counts = [sum(1 for i in integrals_x if i.type == t) for t in range(len(_RESTRICTIONS))]
        arrays = [
            ffi.new("int[]", ranks or [0]),
            ffi.new("int*[]", shapes or [ffi.NULL]),
            ffi.new("char*[]", cnames or [ffi.NULL]),
            ffi.new("int[]", [i.id for i in integrals_x] or [0]),
            ffi.new("int[]", [sum(counts[:t]) for t in range(len(counts) + 1)]),
        ]
        keep += arrays
        new.num_constants = len(ranks)
        new.constant_ranks = arrays[0]
        new.form_integral_ids, new.form_integral_offsets = arrays[3:]
        new.constant_shapes = ffi.cast("const int**", arrays[1])
        new.constant_name_map = ffi.cast("const char**", arrays[2])
    m = len(plan.coefficients)
    new.num_coefficients = m
    positions = ffi.new("int[]", list(range(m)))
    names = [ffi.new("char[]", f"w{i}".encode()) for i in range(m)]
    name_map = ffi.new("char*[]", names)
    hashes = ffi.new("uint64_t[]", max(1, old.rank))  # 0: DOLFINx checks no element
    integrals = ffi.new("ufcx_integral*[]", len(pointers))
    keep += [new, positions, names, name_map, hashes, integrals]
    for k, (integral, pointer) in enumerate(zip(integrals_x, pointers, strict=True)):
        j, d = integral.j, integral.d
        was = old.form_integrals[j] if j is not None else D.ufcx_form.form_integrals[d]  # type: ignore[union-attr]
        # the form's own as its integral has them, then y, then the D residual's as its
        # integral has them (DOLFINx packs no coefficient of another mesh in a cell integral)
        own = [j is not None and bool(was.enabled_coefficients[i]) for i in range(plan.n)]
        first = m if D is None else D.coefficient
        theirs = []
        if D is not None:
            flags = D.ufcx_form.form_integrals[d].enabled_coefficients if d is not None else None
            theirs = [
                flags is not None and bool(flags[i]) for i in range(D.ufcx_form.num_coefficients)
            ]
        enabled = ffi.new("bool[]", own + [True] * (first - plan.n) + theirs)
        itg = ffi.new("ufcx_integral*")
        itg.enabled_coefficients = enabled
        itg.tabulate_tensor_float64 = ffi.cast("ufcx_tabulate_tensor_float64*", pointer)
        permutations = bool(was.needs_facet_permutations)
        if d is not None:
            assert D is not None
            permutations |= bool(D.ufcx_form.form_integrals[d].needs_facet_permutations)
        itg.needs_facet_permutations = permutations
        itg.coordinate_element_hash = was.coordinate_element_hash
        itg.domain = was.domain
        integrals[k] = itg
        keep += [itg, enabled]
    new.original_coefficient_positions = positions
    new.coefficient_name_map = ffi.cast("const char**", name_map)
    new.finite_element_hashes = hashes
    new.form_integrals = integrals
    return new[0]


def _domains(plan: _Plan) -> dict[Any, list[tuple[int, Any]]]:
    """The entities of each integral of the form on x (the D residual's under their new ids)."""
    domains = integration_domains(form_data(plan.form), plan.ufcx_form, plan.binding)
    D = plan.diagonal
    if D is None:
        return domains
    # the D residual's integrals the form lacks: their entities, under their ids on x
    theirs = integration_domains(form_data(D.form), D.ufcx_form, D.binding)
    module_id = {j: m for _, m, j, _ in _ids(D.ufcx_form, D.binding)}
    for integral in plan.integrals:
        if integral.j is not None or integral.d is None or integral.id == -1:
            continue  # (-1: DOLFINx finds all entities)
        kind = IntegralType(integral.type)
        entities = dict(theirs.get(kind, []))[module_id[integral.d]]
        found = [*domains.get(kind, []), (integral.id, entities)]
        domains[kind] = sorted(found, key=lambda pair: pair[0])
    return domains


def _dolfinx_form(plan: _Plan, ufcx_form: Any, entity_maps: list[Any]) -> dolfinx.fem.Form:
    """The DOLFINx form on x (what :func:`dolfinx.fem.form` does, from the y form's data)."""
    ffi = plan.module.ffi
    cpp = form_cpp_class(dolfinx.default_scalar_type)(
        [ffi.cast("uintptr_t", ffi.addressof(ufcx_form))],
        [s.space._cpp_object for s in plan.specs],
        [c._cpp_object for c in plan.coefficients],
        [c._cpp_object for c in plan.constants],
        _domains(plan),
        [m._cpp_object for m in entity_maps],
        form_data(plan.form).mesh,
    )
    return dolfinx.fem.Form(cpp, ufcx_form, None, plan.module)


def chain_rule_forms(
    forms: Sequence[ufl.Form | FormData],
    compiled: dict[int, Compiled],
    x: list[dolfinx.fem.Function],
    y: list[dolfinx.fem.Function],
    entity_maps: list[Any],
    comm: MPI.Comm,
    cache: Path,
    diagonals: dict[int, ufl.Form | FormData] | None = None,
) -> _Wrapped:
    r"""The forms on x of the y ``forms``: their integrals with T_e applied.

    A square form in ``diagonals`` (the Newton matrix's block of a mapped group) also gets
    D, the nodal map's second-derivative term, element by element: its kernels add
    :math:`-\tfrac14 (c_i, s_i)\cdot(r_c, r_s)_i` to each angle's diagonal entry, with
    :math:`r` the element vector of the given residual in y (linear in it, so the element
    sums are D). The residual's integrals that the form lacks are added to it.

    Args:
        forms: compiled forms in y with an argument of a mapped group (:func:`is_mapped`),
            or their :class:`.canonical.FormData` (a recipe's, :mod:`fenicsbeam.recipe`).
        compiled: ``id`` of each form -> its compiled code (UFCx form, module, binding).
        x: Newton's unknown functions, per block.
        y: the forms' functions, per block (``x``'s own where there is no map).
        entity_maps: those of the forms' meshes.
        comm: the communicator (the C module is compiled on rank 0 first).
        cache: the JIT cache folder.
        diagonals: ``id`` of a square form -> the residual in y giving its D (its compiled
            code in ``compiled``).

    Returns:
        ``forms`` maps ``id`` of each y form to its DOLFINx form on x; the object must
        outlive them.
    """
    wrapped = _Wrapped()
    diagonals = diagonals or {}
    plans = [_plan(f, compiled, x, y, diagonals.get(id(f))) for f in forms]
    jobs = [(plan, integral) for plan in plans for integral in plan.integrals]
    if not jobs:
        return wrapped
    slots = _LIBRARIES.acquire(len(jobs), comm, cache)
    numbers = [(_LIBRARIES.loaded.index(lib), k) for lib, k in slots]
    weakref.finalize(wrapped, _LIBRARIES.release, numbers)
    pointers = []
    for (plan, integral), (library, k) in zip(jobs, slots, strict=True):
        specs = [plan.spec(s, integral.type) for s in plan.specs]
        size = int(np.prod([s[0] * s[1] * s[2] for s in specs]))
        if size > _MAX_TENSOR or any(s[0] * s[1] * s[3] > _MAX_ROWS for s in specs):
            raise ValueError(f"half-angle: an element tensor of {size} entries is too large")
        rows = (ctypes.c_int * 6)(*specs[0])
        cols = (ctypes.c_int * 6)(*(specs[1] if len(specs) == 2 else [0] * 6))
        kernel = diagonal = dw = dc = 0
        if integral.j is not None:
            kernel = _pointer(plan.module, plan.ufcx_form.form_integrals[integral.j])
        D = plan.diagonal
        if integral.d is not None:
            assert D is not None
            diagonal = _pointer(D.module, D.ufcx_form.form_integrals[integral.d])
            wrapped.keep.append(D.module)  # (its kernels are called by the wrappers)
            # (interior facets: each coefficient's two restrictions side by side)
            dw = _RESTRICTIONS[integral.type] * plan.offsets[D.coefficient]
            dc = D.constant
        library.fb_set(k, kernel, len(specs), rows, cols, diagonal, dw, dc)
        pointers.append(int(library.fb_wrapper(k)))
        wrapped.keep.append(library)
    k = 0
    for plan in plans:
        count = len(plan.integrals)
        ufcx_form = _ufcx_form(plan, pointers[k : k + count], wrapped.keep)
        k += count
        wrapped.forms[id(plan.form)] = _dolfinx_form(plan, ufcx_form, entity_maps)
    return wrapped


def _pointer(module: Any, integral: Any) -> int:
    """The address of a UFCx integral's float64 kernel."""
    return int(module.ffi.cast("uintptr_t", integral.tabulate_tensor_float64))
