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
:math:`x`), at the cost of the :math:`y` kernels; only the diagonal term :math:`D` is
assembled apart (a vector in :math:`y`).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.machinery
import importlib.util
import io
import os
import shlex
import subprocess
import sysconfig
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mpi4py import MPI

import cffi
import dolfinx.fem
import ufl

__all__ = ["chain_rule_forms", "stand_ins"]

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
"""

_WRAPPER = r"""
static fb_kernel* fb_kernel_{k};
void fb_wrap_{k}(double* restrict A, const double* restrict w, const double* restrict c,
                 const double* restrict x, const int* restrict e, const uint8_t* restrict p,
                 void* d)
{{
  static const fb_arg rows = {rows};
  {cols_decl}
  double A4[{size}];
  memset(A4, 0, sizeof(A4));
  fb_kernel_{k}(A4, w, c, x, e, p, d);
  fb_apply(A, A4, w, &rows, {cols});
}}
"""


@dataclass(frozen=True)
class _Arg:
    """An argument of a form: its y and x spaces' layout and the mapped group, if any."""

    nodes: int
    bs4: int
    bs3: int
    group: dolfinx.fem.Function | None  # the group's y function (T's data), or None


def _layout(V: Any) -> tuple[int, int]:
    return V.dofmap.dof_layout.num_dofs, V.dofmap.bs


def _replacement(arg: ufl.Argument, V3: Any) -> tuple[ufl.Argument, ufl.core.expr.Expr]:
    """The x-space argument standing for ``arg`` and (u1, u2, theta, theta) of it."""
    new = ufl.Argument(V3, arg.number(), arg.part())
    return new, ufl.as_vector([new[0], new[1], new[2], new[2]])


def _stand_in(form: ufl.Form, mapping: dict[Any, Any], extra: list[Any]) -> ufl.Form:
    """``form`` on the x arguments, with all its coefficients and constants and ``extra``.

    It is never compiled (its UFCx form is the wrapped one): DOLFINx reads its arguments,
    coefficients, constants and subdomains. ``ufl.replace`` expands the derivatives, which
    may drop a coefficient or constant the compiled kernels still count on: a term that is
    zero (never evaluated) keeps each in the form.
    """
    new = ufl.replace(form, mapping)
    wanted = [*form.coefficients(), *extra, *form.constants()]
    have = [*new.coefficients(), *new.constants()]
    missing = [f for f in wanted if all(f is not c for c in have)]
    if missing:
        itg = new.integrals()[0]
        measure = ufl.Measure(
            itg.integral_type(), domain=itg.ufl_domain(), subdomain_id=itg.subdomain_id(),
            metadata=itg.metadata(), subdomain_data=itg.subdomain_data(),
        )  # fmt: skip
        interior = itg.integral_type() == "interior_facet"
        term: Any = 1
        for a in new.arguments():
            term = term * (a("+") if interior else a)[(0,) * len(a.ufl_shape)]
        for f in missing:
            value = f("+") if interior and not isinstance(f, ufl.Constant) else f
            value = value[(0,) * len(f.ufl_shape)] if f.ufl_shape else value
            term = term * value - term * value
        new = new + term * measure
    return new


def _compile(source: str, decl: str, comm: MPI.Comm, root: Path) -> Any:
    """The wrappers' C module: compiled once (rank 0 first), cached by its source."""
    name = "fenicsbeam_nodal_" + hashlib.sha256(source.encode()).hexdigest()[:24]
    folder = root / hashlib.sha256(name.encode()).hexdigest()[:2]
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    target = folder / f"{name}{suffix}"
    error = ""
    if comm.rank == 0 and not target.exists():
        folder.mkdir(parents=True, exist_ok=True)
        builder = cffi.FFI()
        builder.set_source(name, source)
        builder.cdef(decl)
        c_file = folder / f"{name}.{os.getpid()}.c"
        with contextlib.redirect_stdout(io.StringIO()):  # ("generating ...")
            builder.emit_c_code(str(c_file))
        compiler = shlex.split(sysconfig.get_config_var("CC") or "cc")
        partial = folder / f"{name}.{os.getpid()}{suffix}"
        command = [
            *compiler, "-shared", "-fPIC", "-O2", "-std=c17",
            f"-I{sysconfig.get_paths()['include']}", str(c_file), "-o", str(partial),
        ]  # fmt: skip
        run = subprocess.run(command, capture_output=True)
        c_file.unlink(missing_ok=True)
        if run.returncode != 0:
            error = f"JIT: the C compiler failed ({shlex.join(command)}):\n" + run.stderr.decode()
        else:
            os.replace(partial, target)  # atomic: another process sees all or nothing
    error = comm.bcast(error, root=0)
    if error:
        raise RuntimeError(error)
    finder = importlib.machinery.FileFinder(
        str(folder), (importlib.machinery.ExtensionFileLoader, [suffix])
    )
    finder.invalidate_caches()
    spec = finder.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"JIT: {target} was not built")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Wrapped:
    """The wrapped UFCx forms and what must stay alive while they are used."""

    def __init__(self) -> None:
        self.keep: list[Any] = []
        self.forms: dict[int, tuple[Any, Any, Any]] = {}


@dataclass
class _Plan:
    """One form in y and its stand-in in x.

    Its coefficients in UFCx order with the groups' y appended: their positions in the
    stand-in's coefficients and their offsets in the packed data.
    """

    ufcx_form: Any
    module: Any
    stand: ufl.Form
    specs: list[_Arg]
    extra: list[Any]
    n: int  # the compiled form's own coefficients
    positions: list[int]
    offsets: list[int]

    def integrals(self) -> list[tuple[int, int]]:
        """(index, UFCx integral type) of each integral, in UFCx order."""
        offsets = self.ufcx_form.form_integral_offsets
        return [
            (j, t) for t in range(len(_RESTRICTIONS)) for j in range(offsets[t], offsets[t + 1])
        ]

    def spec(self, s: _Arg, integral_type: int) -> str:
        """The C initialiser of ``fb_arg`` for an argument in one integral."""
        R = _RESTRICTIONS[integral_type]
        off = [-1, -1]
        if s.group is not None:  # the appended copy: packed in every integral
            k = self.n + next(i for i, c in enumerate(self.extra) if c is s.group)
            o = self.offsets
            off = [o[k], -1] if R == 1 else [2 * o[k], o[k] + o[k + 1]]
        return f"{{{R}, {s.nodes}, {s.bs4}, {s.bs3}, {{{off[0]}, {off[1]}}}}}"


def _plan(
    form_y: ufl.Form, stand: ufl.Form, compiled: dict[int, tuple[Any, Any]],
    x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function],
) -> _Plan:  # fmt: skip
    ufcx_form, module = compiled[id(form_y)]
    specs = []
    for a4, a3 in zip(form_y.arguments(), stand.arguments(), strict=True):
        V4 = a4.ufl_function_space()
        nodes, bs4 = _layout(V4)
        _, bs3 = _layout(a3.ufl_function_space())
        mapped = [fy for fx, fy in zip(x, y, strict=True) if fx is not fy]
        group = next((f for f in mapped if f.function_space is V4), None)
        specs.append(_Arg(nodes, bs4, bs3, group))
    extra: list[Any] = []
    for s in specs:
        if s.group is not None and all(s.group is not f for f in extra):
            extra.append(s.group)
    n = ufcx_form.num_coefficients
    own = form_y.coefficients()
    coefficients = [own[ufcx_form.original_coefficient_positions[i]] for i in range(n)] + extra
    stand_coefficients = stand.coefficients()
    positions = [
        next(k for k, c in enumerate(stand_coefficients) if c is f) for f in coefficients
    ]
    sizes = [_layout(f.function_space)[0] * _layout(f.function_space)[1] for f in coefficients]
    offsets = [sum(sizes[:k]) for k in range(len(sizes) + 1)]
    return _Plan(ufcx_form, module, stand, specs, extra, n, positions, offsets)


def _ufcx_form(plan: _Plan, pointers: list[int], keep: list[Any]) -> Any:
    """A UFCx form like the plan's, on x's spaces, with the wrapped kernels ``pointers``."""
    old, ffi = plan.ufcx_form, plan.module.ffi
    new = ffi.new("ufcx_form*")
    shared = ("signature", "rank", "num_constants", "constant_ranks", "constant_shapes",
              "constant_name_map", "form_integral_ids", "form_integral_offsets")  # fmt: skip
    for field in shared:
        setattr(new, field, getattr(old, field))
    m = plan.n + len(plan.extra)
    new.num_coefficients = m
    positions = ffi.new("int[]", plan.positions)
    names = [ffi.new("char[]", f"w{i}".encode()) for i in range(m)]
    name_map = ffi.new("char*[]", names)
    hashes = ffi.new("uint64_t[]", max(1, old.rank))  # 0: DOLFINx checks no element
    integrals = ffi.new("ufcx_integral*[]", len(pointers))
    keep += [new, positions, names, name_map, hashes, integrals]
    for j, pointer in enumerate(pointers):
        was = old.form_integrals[j]
        itg = ffi.new("ufcx_integral*")
        enabled = ffi.new(
            "bool[]", [bool(was.enabled_coefficients[i]) for i in range(plan.n)]
            + [True] * len(plan.extra),
        )  # fmt: skip
        itg.enabled_coefficients = enabled
        itg.tabulate_tensor_float64 = ffi.cast("ufcx_tabulate_tensor_float64*", pointer)
        itg.needs_facet_permutations = was.needs_facet_permutations
        itg.coordinate_element_hash = was.coordinate_element_hash
        itg.domain = was.domain
        integrals[j] = itg
        keep += [itg, enabled]
    new.original_coefficient_positions = positions
    new.coefficient_name_map = ffi.cast("const char**", name_map)
    new.finite_element_hashes = hashes
    new.form_integrals = integrals
    return new[0]


def chain_rule_forms(
    forms: list[tuple[ufl.Form, ufl.Form]],
    compiled: dict[int, tuple[Any, Any]],
    x: list[dolfinx.fem.Function],
    y: list[dolfinx.fem.Function],
    comm: MPI.Comm,
    cache: Path,
) -> _Wrapped:
    """UFCx forms of x's stand-ins: the y forms' integrals with T_e applied.

    Args:
        forms: pairs (form in y, its stand-in in x from :func:`stand_ins`).
        compiled: ``id`` of each y form -> (UFCx form, its module).
        x: Newton's unknown functions, per block.
        y: the forms' functions, per block (``x``'s own where there is no map).
        comm: the communicator (the C module is compiled on rank 0 first).
        cache: the JIT cache folder.

    Returns:
        ``forms`` maps ``id`` of each stand-in to what :func:`fenicsbeam.jit.forms` hands to
        DOLFINx; the object must outlive the forms.
    """
    wrapped = _Wrapped()
    plans = [_plan(f, stand, compiled, x, y) for f, stand in forms]
    pieces: list[str] = []
    jobs: list[tuple[Any, Any]] = []  # (module, original integral), per wrapper
    for plan in plans:
        for j, t in plan.integrals():
            size = 1
            for s in plan.specs:
                size *= _RESTRICTIONS[t] * s.nodes * s.bs4
            cols = plan.spec(plan.specs[1], t) if len(plan.specs) == 2 else None
            pieces.append(
                _WRAPPER.format(
                    k=len(jobs), rows=plan.spec(plan.specs[0], t), size=size,
                    cols_decl=f"static const fb_arg cols = {cols};" if cols else "",
                    cols="&cols" if cols else "NULL",
                )  # fmt: skip
            )
            jobs.append((plan.module, plan.ufcx_form.form_integrals[j]))
    if not jobs:
        return wrapped
    setters = "".join(
        f"void fb_set_{k}(uintptr_t p) {{ fb_kernel_{k} = (fb_kernel*)p; }}\n"
        for k in range(len(jobs))
    )
    decl = "".join(
        f"void fb_wrap_{k}(double*, const double*, const double*, const double*, const int*, "
        f"const uint8_t*, void*);\nvoid fb_set_{k}(uintptr_t p);\n"
        for k in range(len(jobs))
    )
    library = _compile(_HELPERS + "".join(pieces) + setters, decl, comm, cache)
    wffi, wlib = library.ffi, library.lib
    wrapped.keep.append(library)
    pointers = []
    for k, (module, integral) in enumerate(jobs):
        original = int(module.ffi.cast("uintptr_t", integral.tabulate_tensor_float64))
        getattr(wlib, f"fb_set_{k}")(original)
        pointers.append(int(wffi.cast("uintptr_t", wffi.addressof(wlib, f"fb_wrap_{k}"))))
    k = 0
    for plan in plans:
        count = len(plan.integrals())
        form = _ufcx_form(plan, pointers[k : k + count], wrapped.keep)
        k += count
        wrapped.forms[id(plan.stand)] = (form, plan.module, (None, None))
    return wrapped


def stand_ins(
    form_y: ufl.Form, x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function]
) -> ufl.Form | None:
    """``form_y`` on x's arguments (``None``: no argument of it is a mapped group's)."""
    mapping: dict[Any, Any] = {}
    extra: list[Any] = []
    for a in form_y.arguments():
        V4 = a.ufl_function_space()
        for fx, fy in zip(x, y, strict=True):
            if fx is not fy and fy.function_space is V4:
                _, expr = _replacement(a, fx.function_space)
                mapping[a] = expr
                if all(fy is not f for f in extra):
                    extra.append(fy)
    if not mapping:
        return None
    return _stand_in(form_y, mapping, extra)
