"""Every number of a scene is data: a second scene of the same kinds compiles no new form."""

from mpi4py import MPI

import numpy as np
import pytest

from fenicsbeam.scene import parse_scene
from fenicsbeam.solver import solve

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
