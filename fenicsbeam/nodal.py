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
import dolfinx
import dolfinx.fem
import ufl
from dolfinx.fem import IntegralType
from dolfinx.fem.forms import _ufl_to_dolfinx_domain, form_cpp_class, get_integration_domains

__all__ = ["chain_rule_forms", "is_mapped"]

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
    space: Any  # the argument's space in the form on x


def _layout(V: Any) -> tuple[int, int]:
    return V.dofmap.dof_layout.num_dofs, V.dofmap.bs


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
    """The forms on x and what must stay alive while they are used."""

    def __init__(self) -> None:
        self.keep: list[Any] = []
        self.forms: dict[int, dolfinx.fem.Form] = {}


@dataclass
class _Plan:
    """One form in y, to be made on x's spaces.

    Its coefficients in UFCx order with the groups' y appended, and their offsets in the
    packed coefficient data.
    """

    form: ufl.Form
    ufcx_form: Any
    module: Any
    specs: list[_Arg]
    coefficients: list[Any]
    n: int  # the compiled form's own coefficients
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
            k = next(
                i for i in range(self.n, len(self.coefficients)) if self.coefficients[i] is s.group
            )
            o = self.offsets
            off = [o[k], -1] if R == 1 else [2 * o[k], o[k] + o[k + 1]]
        return f"{{{R}, {s.nodes}, {s.bs4}, {s.bs3}, {{{off[0]}, {off[1]}}}}}"


def _mapped_group(
    V: Any, x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function]
) -> tuple[dolfinx.fem.Function, dolfinx.fem.Function] | None:
    """(x, y) of the block whose y space is ``V``, if it has the half-angle map."""
    return next(
        ((fx, fy) for fx, fy in zip(x, y, strict=True) if fx is not fy and fy.function_space is V),
        None,
    )


def is_mapped(form: ufl.Form, x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function]) -> bool:
    """Some argument of ``form`` is a mapped group's (its form on x is the chain rule)."""
    return any(_mapped_group(a.ufl_function_space(), x, y) for a in form.arguments())


def _plan(
    form: ufl.Form, compiled: dict[int, tuple[Any, Any]],
    x: list[dolfinx.fem.Function], y: list[dolfinx.fem.Function],
) -> _Plan:  # fmt: skip
    ufcx_form, module = compiled[id(form)]
    specs = []
    for a in form.arguments():
        V4 = a.ufl_function_space()
        nodes, bs4 = _layout(V4)
        pair = _mapped_group(V4, x, y)
        if pair is None:
            specs.append(_Arg(nodes, bs4, bs4, None, V4))
        else:
            V3 = pair[0].function_space
            specs.append(_Arg(nodes, bs4, _layout(V3)[1], pair[1], V3))
    n = ufcx_form.num_coefficients
    own = form.coefficients()
    coefficients = [own[ufcx_form.original_coefficient_positions[i]] for i in range(n)]
    for s in specs:
        if s.group is not None and all(s.group is not f for f in coefficients[n:]):
            coefficients.append(s.group)
    sizes = [_layout(f.function_space)[0] * _layout(f.function_space)[1] for f in coefficients]
    offsets = [sum(sizes[:k]) for k in range(len(sizes) + 1)]
    return _Plan(form, ufcx_form, module, specs, coefficients, n, offsets)


def _ufcx_form(plan: _Plan, pointers: list[int], keep: list[Any]) -> Any:
    """A UFCx form like the plan's with the wrapped kernels ``pointers``, y appended."""
    old, ffi = plan.ufcx_form, plan.module.ffi
    new = ffi.new("ufcx_form*")
    shared = ("signature", "rank", "num_constants", "constant_ranks", "constant_shapes",
              "constant_name_map", "form_integral_ids", "form_integral_offsets")  # fmt: skip
    for field in shared:
        setattr(new, field, getattr(old, field))
    m = len(plan.coefficients)
    new.num_coefficients = m
    positions = ffi.new("int[]", list(range(m)))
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
            + [True] * (m - plan.n),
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


def _dolfinx_form(plan: _Plan, ufcx_form: Any, entity_maps: list[Any]) -> dolfinx.fem.Form:
    """The DOLFINx form on x (what :func:`dolfinx.fem.form` does, from the y form's data)."""
    form = plan.form
    (domain,) = list(form.subdomain_data().keys())
    data = form.subdomain_data()[domain]
    ids: dict[str, list[int]] = {key: [] for key in data}
    offsets = [ufcx_form.form_integral_offsets[i] for i in range(len(IntegralType) + 1)]
    for i in range(len(offsets) - 1):
        for j in range(offsets[i], offsets[i + 1]):
            ids[IntegralType(i).name].append(ufcx_form.form_integral_ids[j])
    subdomains = {
        _ufl_to_dolfinx_domain[key]: get_integration_domains(
            _ufl_to_dolfinx_domain[key], value[0], ids[key]
        )
        for key, value in data.items()
    }
    ffi = plan.module.ffi
    cpp = form_cpp_class(dolfinx.default_scalar_type)(
        [ffi.cast("uintptr_t", ffi.addressof(ufcx_form))],
        [s.space._cpp_object for s in plan.specs],
        [c._cpp_object for c in plan.coefficients],
        [c._cpp_object for c in form.constants()],
        subdomains,
        [m._cpp_object for m in entity_maps],
        domain.ufl_cargo(),
    )
    return dolfinx.fem.Form(cpp, ufcx_form, None, plan.module)


def chain_rule_forms(
    forms: list[ufl.Form],
    compiled: dict[int, tuple[Any, Any]],
    x: list[dolfinx.fem.Function],
    y: list[dolfinx.fem.Function],
    entity_maps: list[Any],
    comm: MPI.Comm,
    cache: Path,
) -> _Wrapped:
    """The forms on x of the y ``forms``: their integrals with T_e applied.

    Args:
        forms: compiled forms in y with an argument of a mapped group (:func:`is_mapped`).
        compiled: ``id`` of each form -> (UFCx form, its module).
        x: Newton's unknown functions, per block.
        y: the forms' functions, per block (``x``'s own where there is no map).
        entity_maps: those of the forms' meshes.
        comm: the communicator (the C module is compiled on rank 0 first).
        cache: the JIT cache folder.

    Returns:
        ``forms`` maps ``id`` of each y form to its DOLFINx form on x; the object must
        outlive them.
    """
    wrapped = _Wrapped()
    plans = [_plan(f, compiled, x, y) for f in forms]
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
                    k=len(jobs),
                    rows=plan.spec(plan.specs[0], t),
                    size=size,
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
        ufcx_form = _ufcx_form(plan, pointers[k : k + count], wrapped.keep)
        k += count
        wrapped.forms[id(plan.form)] = _dolfinx_form(plan, ufcx_form, entity_maps)
    return wrapped
