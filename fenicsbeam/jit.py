"""Compiling a problem's forms: a few FFCx modules, generated and compiled side by side.

A chain's residual and Jacobian are a dozen forms, and a cold start is mostly their JIT: FFCx's
code generation (Python) and the C compiler (``-O1`` on a few MB of straight-line kernels for
the Jacobian's diagonal blocks). :func:`compile_parts` makes one module per *part* (a list of
forms), with FFCx's own naming, cache layout and file protocol (so a module compiled here is a
module FFCx finds, and the reverse). Where several parts are to be compiled, each part's code
is generated in a forked process (:func:`generators` of them at once: Python runs on one core
per process), and each part's C compiler is started, in the background, as soon as its code
is written. Forms equal up to the names of their data (a chain's two groups' blocks,
:mod:`fenicsbeam.canonical`) are compiled once; in 3D a form is compiled in pieces, its
beams' integrals apart from its joints' (:func:`pieces`), so that two groups' beams are
twins where their joints differ. :func:`forms` makes the DOLFINx forms, each with its data
in the order of the module that computes it, a form in pieces joined again.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import hashlib
import io
import os
import shlex
import signal
import subprocess
import sys
import sysconfig
import tempfile
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mpi4py import MPI

import cffi
import dolfinx
import dolfinx.fem
import dolfinx.jit
import ffcx
import ffcx.codegeneration
import ffcx.codegeneration.C.formatter
import ffcx.codegeneration.jit as ffcx_jit
import ffcx.compiler
import ffcx.naming
import numpy as np
import ufl
import ufl.corealg.dag_traverser
from dolfinx.fem import IntegralType

from . import nodal
from .canonical import (
    Compiled,
    FormData,
    Numbering,
    Split,
    bind,
    form_data,
    integration_domains,
    labels,
    stored,
)
from .signature import Nodes, make_form, sign, structure_key

__all__ = [
    "compile_parts",
    "compiled_forms",
    "create_form",
    "forms",
    "generators",
    "leaves",
    "no_dispatch_cache",
    "pieces",
]


def no_dispatch_cache() -> None:
    """Switch off the per-instance cache of ``functools.singledispatchmethod`` in UFL and FFCx.

    CPython 3.13.0 and 3.13.1 keep, for each instance a ``singledispatchmethod`` is looked
    up on, a bound function in a ``WeakKeyDictionary`` keyed by the instance; the function
    refers to the instance, so neither is ever freed (CPython issue gh-127750, the cache
    removed in 3.13.2). UFL's derivative and traversal algorithms (``DAGTraverser`` and its
    subclasses) and FFCx's C formatter are such instances, and they keep what they worked on:
    the forms' arguments and coefficients, hence the meshes, whose index maps hold MPI
    communicators. A process compiling many form sets (a test suite on an empty cache) ran
    out of MPICH's 2048 communicators. ``None`` as the cache is the code path those versions
    take when caching fails, and the behaviour of every other version. Idempotent and
    cheap (a dozen classes); run on import and at each compile or cache look-up (for
    subclasses imported since).
    """
    for method in _dispatch_methods():
        method._method_cache = None  # type: ignore[attr-defined]


def _dispatch_methods() -> list[functools.singledispatchmethod[Any]]:
    """UFL's traversers' and FFCx's formatter's ``singledispatchmethod`` objects with a cache.

    CPython 3.13.0-3.13.1's per-instance cache; none on other versions.
    """
    classes: list[type] = [ffcx.codegeneration.C.formatter.Formatter]
    todo: list[type] = [ufl.corealg.dag_traverser.DAGTraverser]
    while todo:
        cls = todo.pop()
        classes.append(cls)
        todo.extend(cls.__subclasses__())
    return [
        attr
        for cls in classes
        for attr in vars(cls).values()
        if isinstance(attr, functools.singledispatchmethod) and hasattr(attr, "_method_cache")
    ]


@contextlib.contextmanager
def _dispatch_cache() -> Iterator[None]:
    """A cache of the ``singledispatchmethod`` look-ups for one code generation, then none.

    Without a cache (:func:`no_dispatch_cache`) those versions make and wrap a function at
    every look-up of such a method, and FFCx's code generation looks one up for every node
    it visits. A plain dict here, emptied when the code is made, keeps the instances no
    longer than that.
    """
    methods = _dispatch_methods()
    for method in methods:
        method._method_cache = {}  # type: ignore[attr-defined]
    try:
        yield
    finally:
        for method in _dispatch_methods():
            method._method_cache = None  # type: ignore[attr-defined]


def leaves(nested: Any) -> list[ufl.Form]:
    """The UFL forms of a form or nested lists of forms (``None`` left out), in order."""
    if nested is None:
        return []
    if isinstance(nested, list | tuple):
        return [f for item in nested for f in leaves(item)]
    return [nested]


@dataclass
class _Build:
    """A module being compiled: its C compiler's process and what to load after."""

    name: str
    form_names: list[str]
    cache_dir: Path
    process: subprocess.Popen[bytes] | None
    command: list[str]
    link: list[str]
    errors: IO[bytes] | None = None  # the compiler's messages
    pid: int | None = None  # the forked process generating its code, until it ends
    forked: float = 0.0  # when it was forked (time.monotonic)


def _module_name(part: list[ufl.Form], options: dict[str, Any], jit: dict[str, Any]) -> str:
    """FFCx's name of the module of ``part`` (its cache key)."""
    for form in part:
        sign(form)  # (UFL's signature, faster)
    signature = ffcx_jit._compute_option_signature(options) + ffcx_jit._compilation_signature(
        jit["cffi_extra_compile_args"], jit["cffi_debug"]
    )
    return "libffcx_forms_" + ffcx.naming.compute_signature(part, signature)


def _build(name: str, names: list[str], cache_dir: Path, jit: dict[str, Any]) -> _Build:
    """A module's compiler and linker commands (nothing started)."""
    c_file = cache_dir / f"{name}.c"
    target = cache_dir / f"{name}{sysconfig.get_config_var('EXT_SUFFIX')}"
    compiler = shlex.split(sysconfig.get_config_var("CC") or "cc")
    libraries = [f"-l{lib}" for lib in [*ffcx_jit._libraries, *(jit["cffi_libraries"] or [])]]
    objects = c_file.with_suffix(".o")
    command = [
        *compiler, "-c", "-fPIC", "-std=c17", *jit["cffi_extra_compile_args"],
        f"-I{ffcx.codegeneration.get_include_path()}", f"-I{sysconfig.get_paths()['include']}",
        str(c_file), "-o", str(objects),
    ]  # fmt: skip
    # Linked apart, without the compile flags: linking with -funsafe-math-optimizations
    # would add crtfastmath.o, which flushes subnormals to zero in the whole process.
    link = [*compiler, "-shared", str(objects), "-o", str(target), *libraries]
    return _Build(name, names, cache_dir, None, command, link)


def _generate(part: list[ufl.Form], build: _Build, options: dict[str, Any]) -> None:
    """Write the C file of ``part``: FFCx's code and CFFI's wrapper of its declarations."""
    for form in part:  # (FFCx asks for the signatures; an index hit has none)
        sign(form)
    with _dispatch_cache():
        code, _ = ffcx.compiler.compile_ufl_objects(part, namespace=build.name, options=options)
    decl = (
        ffcx_jit.UFC_HEADER_DECL.format(np.dtype(options["scalar_type"]).name)
        + ffcx_jit.UFC_INTEGRAL_DECL
        + ffcx_jit.UFC_FORM_DECL
        + "".join(f"extern ufcx_form {n};\n" for n in build.form_names)
    )
    builder = cffi.FFI()
    builder.set_source(build.name, code[1])
    builder.cdef(decl)
    with contextlib.redirect_stdout(io.StringIO()):  # ("generating ...")
        builder.emit_c_code(str(build.cache_dir / f"{build.name}.c"))


def _fork_generate(part: list[ufl.Form], build: _Build, options: dict[str, Any]) -> int | None:
    """Start a forked process writing the C file of ``part``: its pid (``None``: no fork).

    The child generates code and nothing else: no MPI, no PETSc, no garbage collection
    (a collected PETSc object would be destroyed, collectively), no exit handlers and no
    flushing of the parent's buffers (``os._exit``). It exits with 0 once the file is
    written. Python warns of forking a process with threads (BLAS's and MPI's, idle
    here): the child runs none of their code.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
    except OSError:  # (no processes left: generate here)
        return None
    if pid == 0:  # pragma: no cover (the child; it reports by its exit status)
        status = 1
        try:
            gc.disable()
            _generate(part, build, options)
            status = 0
        except BaseException:  # (the parent generates again, and raises the error)
            pass
        finally:
            os._exit(status)
    return pid


def generators() -> int:
    """How many forked processes may generate code at once (0: all in this process).

    ``$FENICSBEAM_JIT_PROCESSES`` (a whole number, 0 or 1 for none). Without it, the cores
    (``os.cpu_count()``) where ``os.fork`` exists and this is MPI's only process, else none:
    a fork next to an MPI transport that registers memory for RDMA (InfiniBand's verbs
    without copy-on-fork) can corrupt the parent's transfers, so under ``mpiexec`` it is
    asked for, not assumed. FFCx's code generation is Python, one part after the other;
    forked, the parts' generations run side by side, with the C compilers.
    """
    value = os.environ.get("FENICSBEAM_JIT_PROCESSES")
    if value is None:
        cores = os.cpu_count() or 1
        alone = MPI.COMM_WORLD.size == 1
        return cores if cores > 1 and alone and hasattr(os, "fork") else 0
    try:
        count = int(value)
    except ValueError:
        count = -1
    if count < 0:
        raise ValueError(
            f"FENICSBEAM_JIT_PROCESSES must be a whole number of processes (0 or 1: code "
            f"generation in this process), not {value!r}"
        )
    if count > 1 and not hasattr(os, "fork"):
        return 0
    return count if count > 1 else 0


def _launch(build: _Build) -> _Build:
    """Start the C compiler of a generated module in the background.

    Its messages go to a file, read when it ends (a pipe could fill while the compiler is
    only polled, and stop it).
    """
    build.errors = tempfile.TemporaryFile()
    build.process = subprocess.Popen(build.command, stdout=subprocess.DEVNULL, stderr=build.errors)
    return build


def _finish(build: _Build) -> tuple[list[Any], Any]:
    """Wait for a compiler, mark the module ready (FFCx's protocol) and load it."""
    assert build.process is not None and build.errors is not None
    build.process.wait()
    build.errors.seek(0)
    error = build.errors.read()
    build.errors.close()
    c_file = build.cache_dir / f"{build.name}.c"
    failed, command = build.process.returncode != 0, build.command
    if not failed:
        command = build.link
        linked = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        failed, error = linked.returncode != 0, linked.stderr
    c_file.with_suffix(".o").unlink(missing_ok=True)
    if failed:
        os.replace(c_file, c_file.with_suffix(".c.failed"))  # the next run compiles again
        raise RuntimeError(
            f"JIT: the C compiler failed on {c_file.name} ({shlex.join(command)}):\n"
            + error.decode(errors="replace")
        )
    with open(c_file.with_suffix(".c.cached"), "x") as ready:
        ready.write(shlex.join(build.command) + "\n" + shlex.join(build.link) + "\n")
    return ffcx_jit._load_objects(build.cache_dir, build.name, build.form_names)


def _module_names(
    part: list[ufl.Form], options: dict[str, Any], jit: dict[str, Any]
) -> tuple[str, list[str], list[Numbering | None], Path]:
    """A part's module name, its forms' names and numberings, and its folder of the cache.

    Looked up first in the cache's index of keys (:func:`_index_entry`), which spares the
    forms' signatures; found by the signatures, and entered in the index, where the entry
    is missing or names a module no longer in the cache. A form's
    numbering (:class:`.canonical.Numbering`, ``None`` for a form without labels) is how the
    module's own form numbered its data: the module may have been made from another form
    equal to this one up to the names of its data.
    """
    entry = _index_entry(part, options, jit)
    found = _read_index(entry, len(part)) if entry is not None else None
    if found is not None and not (_folder(jit, found[0]) / f"{found[0]}.c.cached").exists():
        # (its module is gone: compiled here again, it would be this part's forms' own,
        # whose numbering may not be the entry's, made from a twin)
        found = None
    if found is not None:
        name, names, numberings = found
    else:
        name = _module_name(part, options, jit)
        names = [ffcx.naming.form_name(f, i, name) for i, f in enumerate(part)]
        numberings = [_numbering(f) for f in part]
        if entry is not None:
            _write_index(entry, name, names, numberings)
    return name, names, numberings, _folder(jit, name)


def _folder(jit: dict[str, Any], name: str) -> Path:
    """A module's folder of the cache.

    256 folders by module: one folder of thousands costs milliseconds per look-up.
    """
    return Path(jit["cache_dir"]) / hashlib.sha256(name.encode()).hexdigest()[:2]


def _numbering(form: ufl.Form) -> Numbering | None:
    """How ``form`` numbers its data in canonical numbers (``None``: no labels made)."""
    found = stored(form)
    return found.numbering(form) if found is not None else None


def _key(form: ufl.Form) -> str | None:
    """A form's key in the index: its labels' (names aside) where made, else its structure key."""
    found = stored(form)
    if found is not None:
        return "labels " + found.key
    key = structure_key(form)
    return None if key is None else "structure " + key


def _index_entry(part: list[ufl.Form], options: dict[str, Any], jit: dict[str, Any]) -> Path | None:
    """The file of the cache's index that names a part's module, ``None`` without a key.

    Its name is a digest of the forms' keys (:func:`_key`: their labels, which hold all their
    signatures are made of but the names of their data, or their structure keys) and of what
    else FFCx names the module by (its options, the compiler's, FFCx's version and code
    generation), and UFL's version.
    """
    keys = [_key(form) for form in part]
    if any(k is None for k in keys):
        return None
    text = ";".join(
        [
            "index 3", *map(str, keys), ffcx_jit._compute_option_signature(options),
            ffcx_jit._compilation_signature(jit["cffi_extra_compile_args"], jit["cffi_debug"]),
            str(ffcx.__version__), ffcx.codegeneration.get_signature(), str(ufl.__version__),
        ]
    )  # fmt: skip
    digest = hashlib.blake2b(text.encode("utf-8"), digest_size=32).hexdigest()
    return Path(jit["cache_dir"]) / "index" / digest[:2] / digest


def _read_index(entry: Path, forms: int) -> tuple[str, list[str], list[Numbering | None]] | None:
    """(module, form names, numberings) from an index file, ``None`` where not well formed."""
    try:
        lines = entry.read_text().splitlines()
    except (OSError, UnicodeError):
        return None
    if len(lines) != forms + 1 or not lines[0].startswith("libffcx_forms_"):
        return None
    names: list[str] = []
    numberings: list[Numbering | None] = []
    for line in lines[1:]:
        name, _, rest = line.partition(" ")
        if not (name.startswith("form_") and name.isidentifier()):
            return None
        numbering = Numbering.parse(rest) if rest else None
        if rest and numbering is None:
            return None
        names.append(name)
        numberings.append(numbering)
    return lines[0], names, numberings


def _write_index(
    entry: Path, name: str, names: list[str], numberings: list[Numbering | None]
) -> None:
    """Enter a part's module in the index (atomically; a cache not writable is left alone)."""
    lines = [
        n if numbering is None else f"{n} {numbering.text()}"
        for n, numbering in zip(names, numberings, strict=True)
    ]
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=entry.parent, delete=False) as scratch:
            scratch.write("\n".join([name, *lines]) + "\n")
        os.replace(scratch.name, entry)
    except OSError:
        pass


def _options(jit: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """FFCx's options and the JIT's, completed with their defaults."""
    no_dispatch_cache()
    options = ffcx.get_options({"scalar_type": dolfinx.default_scalar_type})
    return options, dolfinx.jit.get_options(jit)


def _cached(
    parts: list[list[ufl.Form]], jit: dict[str, Any]
) -> list[tuple[str, list[str], list[Numbering | None], Path]] | None:
    """Each part's module, form names, numberings and folder, if all are compiled already.

    ``None`` if one is not. Looks only (``get_cached_module`` would claim a missing module
    for this process to compile): a module is there when FFCx's ready file (``.c.cached``)
    is.
    """
    options, jit = _options(jit)
    found = [_module_names(part, options, jit) for part in parts]
    return found if all((d / f"{name}.c.cached").exists() for name, _, _, d in found) else None


_Job = tuple[int, list[ufl.Form], _Build]  # a part to compile: its place, forms, module


def _compile_parts(parts: list[list[ufl.Form]], jit: dict[str, Any], forks: int = 0) -> list[Any]:
    """Each part's compiled forms, module and numberings (on one process).

    The parts not in the cache are generated, in up to ``forks`` forked processes at once
    (:func:`_compile_forked`; with none, or one part, here: :func:`_compile_here`), and
    compiled. On an error (Ctrl-C too) the processes started are stopped and the modules
    not made are set aside (``.c.failed``: the next run compiles them).
    """
    options, jit = _options(jit)
    done: dict[int, tuple[list[Any], Any]] = {}
    jobs: list[_Job] = []  # (this process claimed their modules: their C files are ours)
    numberings: list[list[Numbering | None]] = []
    try:
        for k, part in enumerate(parts):
            name, names, numbering, cache_dir = _module_names(part, options, jit)
            numberings.append(numbering)
            objects, module = ffcx_jit.get_cached_module(name, names, cache_dir, jit["timeout"])
            if objects is not None:
                done[k] = (objects, module)
                continue
            jobs.append((k, part, _build(name, names, cache_dir, jit)))
        if forks and len(jobs) > 1:
            done.update(_compile_forked(jobs, forks, options, jit))
        else:
            done.update(_compile_here(jobs, options))
    finally:
        for _, _, build in jobs:
            if build.pid is not None:
                with contextlib.suppress(OSError):
                    os.kill(build.pid, signal.SIGKILL)
                    os.waitpid(build.pid, 0)
            if build.process is not None and build.process.poll() is None:
                build.process.kill()
                build.process.wait()
            if build.errors is not None:
                build.errors.close()
            c_file = build.cache_dir / f"{build.name}.c"
            if c_file.exists() and not c_file.with_suffix(".c.cached").exists():
                os.replace(c_file, c_file.with_suffix(".c.failed"))  # (a C file left is a lock)
            c_file.with_suffix(".o").unlink(missing_ok=True)
    return [(*done[k], numberings[k]) for k in range(len(parts))]


def _compile_here(jobs: list[_Job], options: dict[str, Any]) -> dict[int, tuple[list[Any], Any]]:
    """The parts' forms and modules, their code generated here, one after the other.

    The C compilers of the parts before run meanwhile, up to ``os.cpu_count()`` of them.
    """
    workers = max(1, os.cpu_count() or 1)
    done: dict[int, tuple[list[Any], Any]] = {}
    running: list[tuple[int, _Build]] = []
    for k, part, build in jobs:
        _generate(part, build, options)
        while len(running) >= workers:
            j, oldest = running.pop(0)
            done[j] = _finish(oldest)
        running.append((k, _launch(build)))
    while running:
        j, build = running.pop(0)
        done[j] = _finish(build)
    return done


def _compile_forked(
    jobs: list[_Job], forks: int, options: dict[str, Any], jit: dict[str, Any]
) -> dict[int, tuple[list[Any], Any]]:
    """The parts' forms and modules, their code generated in forked processes.

    Up to ``forks`` processes at once, each part's C compiler started as its code is
    written. Polled every 2 ms. A part whose process failed, died, or still runs after the JIT's
    ``timeout`` (killed) is generated here, which raises the error if there is one.
    """
    done: dict[int, tuple[list[Any], Any]] = {}
    todo = list(jobs)
    generating: list[_Job] = []
    running: list[tuple[int, _Build]] = []
    while todo or generating or running:
        busy = False
        while todo and len(generating) < forks:
            k, part, build = todo.pop(0)
            build.pid, build.forked = _fork_generate(part, build, options), time.monotonic()
            if build.pid is None:  # (no fork: here)
                _generate(part, build, options)
                running.append((k, _launch(build)))
            else:
                generating.append((k, part, build))
            busy = True
        for job in list(generating):
            k, part, build = job
            assert build.pid is not None
            pid, status = os.waitpid(build.pid, os.WNOHANG)
            if pid == 0 and time.monotonic() - build.forked > jit["timeout"]:
                os.kill(build.pid, signal.SIGKILL)  # (stuck: generated here instead)
                pid, status = os.waitpid(build.pid, 0)
            if pid == 0:
                continue
            build.pid = None
            generating.remove(job)
            if not os.WIFEXITED(status) or os.WEXITSTATUS(status) != 0:
                _generate(part, build, options)
            running.append((k, _launch(build)))
            busy = True
        for j, build in list(running):
            if build.process is not None and build.process.poll() is not None:
                running.remove((j, build))
                done[j] = _finish(build)
                busy = True
        if not busy:
            time.sleep(0.002)
    return done


def compile_parts(comm: MPI.Comm, parts: list[list[ufl.Form]], jit: dict[str, Any]) -> list[Any]:
    """Each part (a list of UFL forms) as one module: per part, (ufcx forms, module, numberings).

    The numberings are :func:`_module_names`'. Collective on ``comm``. With every module in
    the cache, each rank loads them at once; else rank 0 compiles, the others then load
    from the cache (DOLFINx's way: its look-up alone, UFL's signatures, once took rank 0 as
    long as the rest of a chain's set-up, while the others waited). Forked code generation:
    :func:`generators`, read first (its error, on every rank, before any collective call).
    """
    forks = generators()
    if comm.size > 1:
        cached = _cached(parts, jit)
        if comm.allreduce(cached is not None, op=MPI.LAND):
            loaded: list[Any] | None = None
            try:  # (a module that fails to load here fails on rank 0 below, for all to see)
                assert cached is not None
                loaded = [
                    (*ffcx_jit._load_objects(d, name, names), numbering)
                    for name, names, numbering, d in cached
                ]
            except Exception:
                loaded = None
            if comm.allreduce(loaded is not None, op=MPI.LAND):
                return loaded  # type: ignore[return-value]
    return _on_rank_0_first(comm, parts, jit, forks)


def _on_rank_0_first(
    comm: MPI.Comm, parts: list[list[ufl.Form]], jit: dict[str, Any], forks: int = 0
) -> Any:
    """``_compile_parts`` on rank 0, then on the others (DOLFINx's ``mpi_jit_decorator``).

    The others wait in a barrier they poll, asleep in between: in a blocking collective
    MPICH spins, and a waiting rank took a core from rank 0's C compilers (a cold report
    chain on 2 ranks took 11.0 s, now 7.6 s).
    """
    if comm.size == 1:
        return _compile_parts(parts, jit, forks)
    compiled: Any = None
    failure: BaseException | None = None
    if comm.rank == 0:
        try:
            compiled = _compile_parts(parts, jit, forks)
        except Exception as e:  # (raised below, once the others know)
            failure = e
    request = comm.Ibarrier()
    while not request.Test():
        time.sleep(0.005)
    if comm.bcast(failure is not None, root=0):
        if failure is not None:
            raise failure
        raise RuntimeError("JIT compilation failed on rank 0")
    return compiled if comm.rank == 0 else _compile_parts(parts, jit)


#: Integral types compiled apart from the others in a split form (:func:`pieces`): the
#: joints' (interior facets), which differ between a chain's two groups where the beams'
#: integrals (cells, ends) do not.
_APART = ("interior_facet",)


#: The most coefficients a joined form may have: DOLFINx 0.11 takes each integral's
#: coefficients as indices of type int8.
_MOST_COEFFICIENTS = 127


def pieces(form: ufl.Form, nodes: Nodes | None = None) -> list[ufl.Form]:
    """A form in pieces: its beams' integrals (cells, ends), then its joints' (interior facets).

    ``[form]`` where it has only one kind, a subdomain id that is not a number, a piece
    without labels, or more coefficients than a joined form takes.
    """
    integrals = form.integrals()
    beams = [itg for itg in integrals if itg.integral_type() not in _APART]
    joints = [itg for itg in integrals if itg.integral_type() in _APART]
    ids = [itg.subdomain_id() for itg in integrals]
    if not beams or not joints or not all(type(i) is int for i in ids):
        return [form]
    split = [make_form(beams), make_form(joints)]
    if any(labels(p, nodes) is None for p in split):  # (labels also list the coefficients)
        return [form]
    if sum(len(p.coefficients()) for p in split) > _MOST_COEFFICIENTS:
        return [form]
    return split


def compiled_forms(
    parts: list[list[ufl.Form]], jit: dict[str, Any], comm: MPI.Comm, twins: bool = True,
    split: bool = False,
) -> dict[int, Compiled | Split]:  # fmt: skip
    """``id`` of each form of ``parts`` -> its compiled code (collective).

    With ``twins``, forms equal up to the names of their data (the same
    :func:`.canonical.labels` key) are compiled once, as the first of them, in its part; a
    part left with none is not compiled. Without, no labels are made (a problem of one group
    has no twins: its forms are keyed by their structure keys; ``bench_setup.py``'s keys
    phase of Lee's frame took 28 ms with those, 36-37 ms with labels, each form walked
    alone). With ``split`` too, each form is compiled in :func:`pieces` (a
    :class:`.canonical.Split`), so that two groups' beams' integrals are twins where their
    joints differ. The labels or keys of all the forms and pieces share one
    :class:`.signature.Nodes`: UFL's objects are walked once per distinct node (Lee's
    frame's labels: 28 ms).
    """
    split_into: dict[int, list[ufl.Form]] = {}
    nodes = Nodes()  # (the forms' shared nodes walked once)
    if twins and split:
        parts = [
            [p for f in part for p in split_into.setdefault(id(f), pieces(f, nodes))]
            for part in parts
        ]
    first: dict[str, ufl.Form] = {}
    copies: list[tuple[ufl.Form, ufl.Form]] = []  # (form, its twin compiled for it)
    unique = []
    for part in parts:
        kept = []
        for form in part:
            found = labels(form, nodes) if twins else None
            if not twins:
                structure_key(form, nodes)  # (the index's key, kept on the form)
            if found is None:
                kept.append(form)
            elif found.key in first:
                copies.append((form, first[found.key]))
            else:
                first[found.key] = form
                kept.append(form)
        if kept:
            unique.append(kept)
    compiled: dict[int, Compiled | Split] = {}
    numbering: dict[int, Numbering | None] = {}
    for part, (objects, module, numberings) in zip(
        unique, compile_parts(comm, unique, jit), strict=True
    ):
        for f, obj, n in zip(part, objects, numberings, strict=True):
            compiled[id(f)] = Compiled(obj, module, bind(f, n))
            numbering[id(f)] = n
    for form, source in copies:
        ufcx_form, module, _ = compiled[id(source)]  # type: ignore[misc]
        compiled[id(form)] = Compiled(ufcx_form, module, bind(form, numbering[id(source)]))
    for key, split_form in split_into.items():
        if len(split_form) > 1:
            compiled[key] = Split([(p, compiled[id(p)]) for p in split_form])  # type: ignore[misc]
    return compiled


def create_form(
    form: ufl.Form | FormData, code: Compiled | Split, entity_maps: list[Any], cache: Path
) -> dolfinx.fem.Form:
    """The DOLFINx form of ``form`` (or of its :class:`.canonical.FormData`) from its code.

    What :func:`dolfinx.fem.form` does with a module of the form's own, here with the form's
    data in the module's order (:class:`.canonical.Compiled`); a split form (:func:`pieces`)
    is one DOLFINx form with the integrals of its pieces' modules (:func:`_joined_form`;
    ``cache``: the JIT cache's folder, where the wrappers' library is).
    """
    if isinstance(code, Split):
        return _joined_form(code, entity_maps, cache)
    data = form_data(form)
    ufcx_form, module, binding = code
    coefficients = [
        binding.coefficients[ufcx_form.original_coefficient_positions[i]]._cpp_object
        for i in range(ufcx_form.num_coefficients)
    ]
    cpp = dolfinx.fem.forms.form_cpp_class(dolfinx.default_scalar_type)(
        [module.ffi.cast("uintptr_t", module.ffi.addressof(ufcx_form))],
        [V._cpp_object for V in data.spaces],
        coefficients,
        [c._cpp_object for c in binding.constants],
        integration_domains(data, ufcx_form, binding),
        [m._cpp_object for m in entity_maps],
        data.mesh,
    )
    return dolfinx.fem.Form(cpp, ufcx_form, None, module)


def _joined_form(split: Split, entity_maps: list[Any], cache: Path) -> dolfinx.fem.Form:
    """One DOLFINx form with the integrals of a split form's pieces' modules (collective).

    Its coefficients and constants are each piece's, in the piece's module's order, one
    piece after the other (a function may appear twice). A kernel reads its own module's
    data from the start of ``w`` and ``c``: those of the pieces after the first are wrapped
    to read them at their piece's offsets (:func:`.nodal.shifted_kernels`; an interior
    facet's ``w`` holds each coefficient twice, for its two sides). The mesh and the
    arguments are the first piece's (the pieces carry UFL's analysis: the whole form is not
    walked again).
    """
    lead = form_data(split.pieces[0][0])
    coefficients: list[Any] = []
    constants: list[Any] = []
    planned = []  # (type, id, kernel, w offset, c offset, entities, first coefficient, active)
    permutations = False
    w = c = 0  # (the offsets of the piece's data)
    for piece, (ufcx_form, module, binding) in split.pieces:
        first = len(coefficients)
        own = [
            binding.coefficients[ufcx_form.original_coefficient_positions[i]]
            for i in range(ufcx_form.num_coefficients)
        ]
        domains = integration_domains(piece, ufcx_form, binding)
        offsets = ufcx_form.form_integral_offsets
        for t in range(len(IntegralType)):
            kind = IntegralType(t)
            for j in range(offsets[t], offsets[t + 1]):
                itg, i = ufcx_form.form_integrals[j], ufcx_form.form_integral_ids[j]
                (entities,) = [e for k, e in domains.get(kind, []) if k == i]
                kernel = int(module.ffi.cast("uintptr_t", itg.tabulate_tensor_float64))
                active = [bool(itg.enabled_coefficients[k]) for k in range(len(own))]
                sides = 2 if kind == IntegralType.interior_facet else 1
                planned.append((kind, i, kernel, sides * w, c, entities, first, active))
                permutations |= bool(itg.needs_facet_permutations)
        coefficients += own
        constants += binding.constants
        w += sum(f.function_space.element.space_dimension for f in own)
        c += sum(int(np.prod(k.ufl_shape)) for k in binding.constants)
    keep = _Keep([module for _, (_, module, _) in split.pieces])
    shifted = [(kernel, dw, dc) for _, _, kernel, dw, dc, *_ in planned if dw or dc]
    comm = lead.mesh.comm
    pointers = iter(nodal.shifted_kernels(shifted, comm, cache, keep) if shifted else [])
    integrals: dict[Any, list[Any]] = {}
    for kind, i, kernel, dw, dc, entities, first, active in planned:
        at = first + np.flatnonzero(active)  # (the active coefficients' indices, as int8)
        pointer = next(pointers) if dw or dc else kernel
        integrals.setdefault(kind, []).append(
            (i, pointer, np.asarray(entities), at.astype(np.int8))
        )
    for kind, listed in integrals.items():
        if len({i for i, *_ in listed}) != len(listed):  # (pieces hold distinct types)
            raise RuntimeError(f"JIT: two pieces of a form integrate {kind.name} {listed[0][0]}")
    cpp = dolfinx.fem.forms.form_cpp_class(dolfinx.default_scalar_type)(
        [V._cpp_object for V in lead.spaces],
        {kind: sorted(listed, key=lambda x: x[0]) for kind, listed in integrals.items()},
        [f._cpp_object for f in coefficients],
        [k._cpp_object for k in constants],
        permutations,
        [m._cpp_object for m in entity_maps],
        lead.mesh,
    )
    joined = dolfinx.fem.Form(cpp, None, None, keep.modules)
    joined._fenicsbeam_keep = keep  # type: ignore[attr-defined]
    return joined


class _Keep:
    """What a joined form's kernels live in: its pieces' modules and wrappers' slots."""

    def __init__(self, modules: list[Any]) -> None:
        self.modules = modules


def forms(
    nested: Any, parts: list[list[ufl.Form]], jit: dict[str, Any], maps: list[Any],
    comm: MPI.Comm, compiled: dict[int, Compiled | Split] | None = None,
) -> Any:  # fmt: skip
    """The DOLFINx forms of the nested lists of forms ``nested``, compiled in ``parts``.

    Every form of ``nested`` must be in exactly one part, or in ``compiled`` (forms compiled
    already, as :func:`compiled_forms` returns them). Any other leaf (``None`` stays) is
    :func:`dolfinx.fem.form`'s.
    """
    compiled = dict(compiled or {})
    if parts:
        compiled.update(compiled_forms(parts, jit, comm))
    # (the JIT's folder, where the shift wrappers' library is; _options costs 0.15 ms)
    cache = Path(jit["cache_dir"] if "cache_dir" in jit else _options(jit)[1]["cache_dir"])

    def create(f: Any) -> Any:
        if isinstance(f, list | tuple):
            return [create(g) for g in f]
        if isinstance(f, ufl.Form) and id(f) in compiled:
            return create_form(f, compiled[id(f)], maps, cache)
        return dolfinx.fem.form(f, entity_maps=maps) if f is not None else None

    return create(nested)


no_dispatch_cache()

if sys.platform.startswith("win32"):  # pragma: no cover
    raise ImportError("fenicsbeam.jit: the parallel JIT drives a Unix C compiler")
