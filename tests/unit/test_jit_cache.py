"""Every number of a scene is data: a second scene of the same kinds compiles no new form."""

from mpi4py import MPI

import numpy as np
import pytest

from fenicsbeam.scene import parse_scene
from fenicsbeam.solver import KERNEL_FLAGS, solve, vector_flags

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="one JIT cache per test")


def chain(
    length: float, elements: int, stiffness: float, force: float, EI: float, out_of_plane=0.1
):
    """Two beams on a revolute spring, clamped, tip force and moment, distributed weight;
    planar (the planar formulation) when ``out_of_plane`` is 0."""
    section = {"EA": 1e3 * EI, "GA": 1e3 * EI, "GJ": EI, "EI": EI}
    return parse_scene({
        "solver": {"degree": 2, "steps": 2},
        "beam": [
            {"name": "a", "elements": elements, "start": [0, 0, 0], "end": [length, 0, 0],
             "force_per_length": [0, -0.1 * force, 0], **section},
            {"name": "b", "elements": elements + 1, "start": [length, 0, 0],
             "end": [length, length, 0], **section},
        ],
        "joint": [{"kind": "revolute", "parent": "a", "child": "b", "axis": [0, 0, 1],
                   "stiffness": stiffness}],
        "support": [{"beam": "a", "at": "start", "kind": "clamp"}],
        "load": [{"beam": "b", "at": "end", "force": [force, 0, out_of_plane * force],
                  "moment": [0, 0, 0.1 * force]}],
    })  # fmt: skip


@pytest.mark.parametrize("out_of_plane", [0.1, 0.0], ids=["3d", "planar"])
def test_other_numbers_recompile_nothing(tmp_path, monkeypatch, out_of_plane):
    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    _, report = solve(chain(1.0, 4, 2.0, 0.5, 1.0, out_of_plane))
    assert report.converged
    compiled = sorted(str(p) for p in tmp_path.rglob("*"))
    assert any(name.endswith(".so") for name in compiled)
    _, report = solve(chain(250.0, 7, 3e4, 40.0, 2e5, 2 * out_of_plane))
    assert report.converged
    assert sorted(str(p) for p in tmp_path.rglob("*")) == compiled


def test_kernels_leave_subnormals_alone(tmp_path, monkeypatch):
    """The kernels are compiled with -funsafe-math-optimizations but linked without it: a
    shared object linked with it carries crtfastmath.o, which on loading flushes subnormal
    numbers to zero in the whole process (hypothesis, numpy, everything)."""
    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    _, report = solve(chain(1.7, 3, 2.0, 0.5, 1.0, 0.0))  # a fresh cache: compiled here
    assert report.converged
    assert any(p.suffix == ".so" for p in tmp_path.rglob("*"))
    tiny = np.float64(1e-310)  # subnormal
    assert tiny * np.float64(1.0) > 0.0


def test_a_failed_compile_says_why_and_the_next_run_compiles(tmp_path, monkeypatch):
    """A C compiler that fails: the error names the module and the command; the C file is set
    aside (``.c.failed``, FFCx's convention) so that the next run compiles it afresh."""
    import sysconfig

    import fenicsbeam.jit

    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    real = sysconfig.get_config_var

    def broken(name: str):
        return "false" if name == "CC" else real(name)  # a "compiler" that always fails

    monkeypatch.setattr(fenicsbeam.jit.sysconfig, "get_config_var", broken)
    with pytest.raises(RuntimeError, match=r"JIT: the C compiler failed on libffcx_forms_\w+\.c"):
        solve(chain(1.3, 3, 2.0, 0.5, 1.0, 0.0))
    assert any(p.name.endswith(".c.failed") for p in tmp_path.rglob("*"))
    monkeypatch.setattr(fenicsbeam.jit.sysconfig, "get_config_var", real)
    _, report = solve(chain(1.3, 3, 2.0, 0.5, 1.0, 0.0))
    assert report.converged


def _c_files(cache) -> dict[str, str]:
    """The cache's C files, but for what depends on the process's history: FFCx names the
    Jacobian's symbols by the mesh's UFL id (a counter), and lists a block's outputs in a
    comment in the order of a set."""
    import re

    def code(text: str) -> str:
        lines = [line for line in text.splitlines() if not line.startswith("// Outputs:")]
        return re.sub(r"\bJ\d+_c", "J_c", "\n".join(lines))

    return {p.name: code(p.read_text()) for p in cache.rglob("*.c")}


def test_forked_code_generation_writes_the_same_modules(tmp_path, monkeypatch):
    """The parts' code generated in forked processes (``$FENICSBEAM_JIT_PROCESSES``) is the
    code generated here, module for module, and the answers are the same to the last bit."""
    tips = []
    for processes in ["0", "2"]:
        cache = tmp_path / processes
        monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(cache))
        monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", processes)
        problem, report = solve(chain(1.1, 3, 2.0, 0.5, 1.0))
        assert report.converged
        tips.append(problem.end_state("b", "end")[0])
    serial, forked = _c_files(tmp_path / "0"), _c_files(tmp_path / "2")
    assert len(serial) >= 3  # (the groups' diagonal blocks, the residuals, the rest)
    assert forked == serial
    assert np.array_equal(tips[0], tips[1])
    assert not list(tmp_path.rglob("*.c.failed"))


def test_a_forked_generation_that_dies_is_done_again_here(tmp_path, monkeypatch):
    """A forked code generation that ends without its file (killed, out of memory) is
    generated again in this process, and the scene is solved."""
    import os

    import fenicsbeam.jit

    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", "2")
    here = os.getpid()
    real = fenicsbeam.jit._generate
    calls = []

    def dies_when_forked(*args, **kwargs):
        if os.getpid() != here:
            os._exit(3)  # (the child, without its file)
        calls.append(args[1].name)
        return real(*args, **kwargs)

    monkeypatch.setattr(fenicsbeam.jit, "_generate", dies_when_forked)
    _, report = solve(chain(1.2, 3, 2.0, 0.5, 1.0))
    assert report.converged
    modules = {p.name.removesuffix(".c.cached") for p in tmp_path.rglob("*.c.cached")}
    assert len(modules) >= 3 and sorted(calls) == sorted(modules)
    assert not list(tmp_path.rglob("*.c.failed"))


def test_a_failed_code_generation_says_why_and_frees_its_modules(tmp_path, monkeypatch):
    """Code generation that raises (forked, then here): the error is FFCx's, raised here;
    no module is left claimed (no C file without its ready file), and the next run
    compiles."""
    import ffcx.compiler

    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", "2")
    real = ffcx.compiler.compile_ufl_objects

    def broken(*args, **kwargs):
        raise RuntimeError("no code today")

    monkeypatch.setattr(ffcx.compiler, "compile_ufl_objects", broken)
    with pytest.raises(RuntimeError, match="no code today"):
        solve(chain(1.4, 3, 2.0, 0.5, 1.0))
    claimed = [p for p in tmp_path.rglob("*.c") if not p.with_suffix(".c.cached").exists()]
    assert not claimed
    monkeypatch.setattr(ffcx.compiler, "compile_ufl_objects", real)
    _, report = solve(chain(1.4, 3, 2.0, 0.5, 1.0))
    assert report.converged


@pytest.mark.parametrize("value", ["two", "-1", "1.5"])
def test_a_bad_number_of_jit_processes_is_named(monkeypatch, value):
    from fenicsbeam.jit import generators

    monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", value)
    with pytest.raises(ValueError, match=rf"FENICSBEAM_JIT_PROCESSES .* not '{value}'"):
        generators()


@pytest.mark.parametrize(("value", "expected"), [("0", 0), ("1", 0), ("3", 3)])
def test_the_number_of_jit_processes(monkeypatch, value, expected):
    from fenicsbeam.jit import generators

    monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", value)
    assert generators() == expected


def test_an_interrupted_compile_stops_its_processes_and_frees_its_modules(tmp_path, monkeypatch):
    """Ctrl-C while forked generations and compilers run: they are stopped (no process of
    ours is left), no module stays claimed, and the next run compiles."""
    import os

    import fenicsbeam.jit

    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", "2")
    started = []
    real_fork = fenicsbeam.jit._fork_generate

    def fork(*args, **kwargs):
        pid = real_fork(*args, **kwargs)
        started.append(pid)
        return pid

    def interrupted(seconds: float) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(fenicsbeam.jit, "_fork_generate", fork)
    monkeypatch.setattr(fenicsbeam.jit.time, "sleep", interrupted)
    with pytest.raises(KeyboardInterrupt):
        solve(chain(1.6, 3, 2.0, 0.5, 1.0))
    assert len(started) == 2 and all(pid is not None for pid in started)
    for pid in started:  # (reaped: no such child any more)
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)
    claimed = [p for p in tmp_path.rglob("*.c") if not p.with_suffix(".c.cached").exists()]
    assert not claimed
    assert list(tmp_path.rglob("*.c.failed"))
    monkeypatch.undo()
    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    _, report = solve(chain(1.6, 3, 2.0, 0.5, 1.0))
    assert report.converged


def test_a_forked_generation_that_hangs_is_stopped_and_done_here(tmp_path, monkeypatch):
    """A forked code generation still running after the JIT's timeout (a lock it inherited
    held for ever, say) is killed and generated again in this process."""
    import os
    import signal
    import time

    import fenicsbeam.jit
    import fenicsbeam.solver

    monkeypatch.setenv("FENICSBEAM_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("FENICSBEAM_JIT_PROCESSES", "2")
    options = fenicsbeam.solver.jit_options
    monkeypatch.setattr(fenicsbeam.solver, "jit_options", lambda: {**options(), "timeout": 1})
    here = os.getpid()
    real, kill = fenicsbeam.jit._generate, os.kill
    generated, killed = [], []

    def hangs_when_forked(*args, **kwargs):
        if os.getpid() != here:
            time.sleep(60)  # (far past the timeout; then it dies without its file)
            os._exit(3)
        generated.append(args[1].name)
        return real(*args, **kwargs)

    def recorded(pid: int, sig: int) -> None:
        killed.append((pid, sig))
        kill(pid, sig)

    monkeypatch.setattr(fenicsbeam.jit, "_generate", hangs_when_forked)
    monkeypatch.setattr(os, "kill", recorded)
    _, report = solve(chain(1.8, 3, 2.0, 0.5, 1.0))
    assert report.converged
    modules = {p.name.removesuffix(".c.cached") for p in tmp_path.rglob("*.c.cached")}
    assert len(modules) >= 3 and sorted(generated) == sorted(modules)
    assert len(killed) == len(modules) and all(sig == signal.SIGKILL for _, sig in killed)
    assert not list(tmp_path.rglob("*.c.failed"))


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        ("fpu sse2 avx avx2 fma bmi2", ["-mavx2", "-mfma"]),
        ("fpu sse2 avx fma", []),  # (AMD's Piledriver: FMA without AVX2)
        ("fpu sse2 avx avx2", []),
        ("fpu sse2 avx512f", []),
    ],
)
def test_the_kernels_vector_flags_are_the_processors(tmp_path, flags, expected):
    """AVX2 and FMA for the kernels only where ``/proc/cpuinfo`` lists both."""
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(f"processor\t: 0\nmodel name\t: a CPU\nflags\t\t: {flags}\n\n")
    assert vector_flags(cpuinfo) == expected
    assert vector_flags(tmp_path / "missing") == []
    cpuinfo.write_text("processor\t: 0\nfeatures\t: fp asimd\n")  # (aarch64's)
    assert vector_flags(cpuinfo) == []


def test_the_kernels_are_compiled_with_this_processors_vector_flags():
    """The kernels' flags end with this machine's vector flags, and have no other ``-m``."""
    base = len(KERNEL_FLAGS) - len(vector_flags())
    assert KERNEL_FLAGS[base:] == vector_flags()
    assert not any(flag.startswith("-m") for flag in KERNEL_FLAGS[:base])
