"""The command line: scene file in, JSON summary out, clear errors and exit codes."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from mpi4py import MPI

import numpy as np
import pytest

MESHES = Path(__file__).resolve().parents[1] / "meshes"

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="runs its own processes")


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fenicsbeam.cli", *args], cwd=cwd, capture_output=True, text=True
    )


def test_solve_writes_summary(tmp_path):
    out = tmp_path / "bend.json"
    result = run("solve", str(MESHES / "bend45.toml"), "--json", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = json.loads(out.read_text())
    assert summary["converged"] is True
    assert summary["load_steps"] == 12
    assert summary["newton_iterations"] >= 12
    assert set(summary["timings"]) >= {"compile", "setup", "solve"}
    bend = summary["beams"]["bend"]
    assert np.allclose(bend["start"], 0.0, atol=1e-14)
    assert np.allclose(bend["end"], [47.15010, 15.68469, 53.47548], atol=2e-4)
    frame = np.array(bend["end_frame"])  # rows d1, d2, d3
    assert np.allclose(frame @ frame.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame) > 0
    assert list(tmp_path.iterdir()) == [out]  # nothing written that was not asked for


def test_unknown_key_is_a_clear_error(tmp_path):
    text = (MESHES / "bend45.toml").read_text().replace("EA = 1e7", "EAA = 1e7")
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    result = run("solve", str(scene), cwd=tmp_path)
    assert result.returncode == 2
    assert "unknown key 'EAA'" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("FENICSBEAM_THREADS", "0"),
        ("FENICSBEAM_JIT_PROCESSES", "all"),
        ("FENICSBEAM_RECIPES", "no"),
    ],
)
def test_a_bad_environment_variable_is_a_clear_error(tmp_path, monkeypatch, name, value):
    """Named on one line, exit 2, before anything is solved or written."""
    monkeypatch.setenv(name, value)
    result = run("solve", str(MESHES / "bend45.toml"), "--output", "out", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.startswith(f"error: {name}") and len(result.stderr.splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_failed_solve_exits_nonzero_and_says_why(tmp_path):
    text = (MESHES / "bend45.toml").read_text().replace("steps = 12", "steps = 1\nmax_cuts = 0")
    text = text.replace("force = [0, 0, 600]", "force = [0, 0, 60000]")
    scene = tmp_path / "hard.toml"
    scene.write_text(text)
    out = tmp_path / "hard.json"
    result = run("solve", str(scene), "--json", str(out), cwd=tmp_path)
    assert result.returncode == 1
    assert "Newton failed at load factor 1" in result.stderr
    summary = json.loads(out.read_text())
    assert summary["converged"] is False
    assert summary["load_factor"] == 0.0


def test_joint_ends_that_do_not_meet(tmp_path):
    text = (
        (MESHES / "report_chain.toml")
        .read_text()
        .replace("start = [1, 0, 0]\nend = [2, 0, 0]", "start = [1.1, 0, 0]\nend = [2, 0, 0]")
    )
    assert "1.1" in text
    scene = tmp_path / "gap.toml"
    scene.write_text(text)
    result = run("solve", str(scene), cwd=tmp_path)
    assert result.returncode == 2
    assert "[[joint]] 'elbow': the end of 'beam1' and the start of 'beam2'" in result.stderr
    assert "Traceback" not in result.stderr


def test_report_chain_summary_has_joints(tmp_path):
    out = tmp_path / "chain.json"
    result = run("solve", str(MESHES / "report_chain.toml"), "--json", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    elbow = json.loads(out.read_text())["joints"]["elbow"]
    assert elbow["kind"] == "revolute"
    assert abs(elbow["angle"] - 0.3734308768) < 1e-7
    assert elbow["slide"] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(elbow["force"], [0.0, 150.0, -40.0], atol=1e-8)
    assert abs(np.dot(elbow["moment"], [0, 0, 1.0])) > 100.0


def test_progress_per_load_step_and_quiet(tmp_path):
    loud = run("solve", str(MESHES / "bend45.toml"), cwd=tmp_path)
    assert loud.returncode == 0
    steps = [line for line in loud.stderr.splitlines() if line.startswith("load ")]
    assert len(steps) == 12 and "Newton iterations, residual" in steps[-1]
    assert steps[-1].startswith("load    1.0000")
    quiet = run("solve", str(MESHES / "bend45.toml"), "--quiet", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""


def test_steps_are_solved_to_rtol_only_when_recorded(tmp_path):
    """Progress lines alone: the steps before the last stop at step_rtol; recorded: at rtol."""

    def residuals(*extra: str) -> tuple[list[float], int]:
        result = run("solve", str(MESHES / "bend45.toml"), *extra, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        lines = [line for line in result.stderr.splitlines() if line.startswith("load ")]
        its = sum(int(line.split(":")[1].split()[0]) for line in lines)
        return [float(line.rsplit(" ", 1)[1]) for line in lines], its

    unread, unread_its = residuals()
    recorded, recorded_its = residuals("--json", str(tmp_path / "bend.json"))
    assert len(unread) == len(recorded) == 12
    # (rtol's or the round-off floor's, about 2e-7 here, against 1e-2 of a step's, about 0.5)
    assert max(recorded[:-1]) < 1e-5 and max(unread[:-1]) > 1e-3
    assert unread[-1] < 1e-5 and unread_its < recorded_its


def hard_bend(tmp_path: Path) -> Path:
    """The 45-degree bend in 5 steps without step cutting, on the exact tangent: 0.2 converges
    (10 Newton iterations), 0.4 does not within 15."""
    text = (MESHES / "bend45.toml").read_text()
    text = text.replace(
        "steps = 12", 'steps = 5\nmax_cuts = 0\nmax_iterations = 15\ntangent = "exact"'
    )
    scene = tmp_path / "hard.toml"
    scene.write_text(text)
    return scene


def test_divergence_keeps_every_converged_step(tmp_path):
    result = run("solve", str(hard_bend(tmp_path)), "--output", "out", "--fields", cwd=tmp_path)
    assert result.returncode == 1
    error = result.stderr.splitlines()[-1]
    assert error.startswith("error: Newton failed at load factor 0.4 (last converged 0.2)")
    assert "SNES DIVERGED_MAX_IT, residual" in error
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["converged"] is False
    assert summary["load_factor"] == pytest.approx(0.2)
    assert summary["message"] == error.removeprefix("error: ")
    assert [s["load_factor"] for s in summary["steps"]] == pytest.approx([0.2])
    assert summary["steps"][-1]["beams"]["bend"]["end"] == summary["beams"]["bend"]["end"]
    assert len(summary["centrelines"]["bend"]["current"]) == 16 * 2 + 1
    grids = (tmp_path / "out" / "fields.xdmf").read_text().count("<Time Value=")
    assert grids == 1  # the field file holds the same steps
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hard.toml", "out"]
    # and the pictures can be drawn from what was kept
    plot = run("plot", "out/summary.json", cwd=tmp_path)
    assert plot.returncode == 0, plot.stderr
    assert plot.stdout.split() == ["out/chain.png", "out/load_displacement.png"]


def test_output_folder_holds_everything_asked_for(tmp_path):
    result = run(
        "solve", str(MESHES / "report_chain.toml"), "--output", "out", "--fields", "xdmf",
        "--plot", "--quiet", cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout == "" and result.stderr == ""
    out = tmp_path / "out"
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "chain.png",
        "fields.bin",
        "fields.xdmf",
        "load_displacement.png",
        "summary.json",
    ]
    assert list(tmp_path.iterdir()) == [out]
    for png in ("chain.png", "load_displacement.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True and summary["message"] == ""
    assert len(summary["steps"]) == 10
    elbow = [s["joints"]["elbow"]["angle"] for s in summary["steps"]]
    assert np.all(np.diff(elbow) > 0) and elbow[-1] == summary["joints"]["elbow"]["angle"]
    assert summary["joints"]["elbow"]["parent"] == "beam1"
    tip = summary["centrelines"]["beam2"]["current"][-1]
    assert np.allclose(tip, summary["beams"]["beam2"]["end"], atol=1e-12)


def test_plot_errors_are_one_line(tmp_path):
    failed = tmp_path / "failed.json"
    text = (MESHES / "bend45.toml").read_text().replace("steps = 12", "steps = 1\nmax_cuts = 0")
    (tmp_path / "x.toml").write_text(text.replace("force = [0, 0, 600]", "force = [0, 0, 6e4]"))
    assert run("solve", "x.toml", "--json", str(failed), "--quiet", cwd=tmp_path).returncode == 1
    result = run("plot", str(failed), cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().endswith("no converged load step recorded: nothing to plot")
    missing = run("plot", "nothing.json", cwd=tmp_path)
    assert missing.returncode == 2 and "cannot read the summary" in missing.stderr


def test_plot_chosen_points(tmp_path):
    assert run("solve", str(MESHES / "report_chain.toml"), "--output", ".", "--quiet",
               cwd=tmp_path).returncode == 0  # fmt: skip
    bad = run("plot", "summary.json", "--points", "beam2,knee", cwd=tmp_path)
    assert bad.returncode == 2
    assert "'knee' is no beam or joint (beams: beam1, beam2; joints: elbow)" in bad.stderr
    good = run("plot", "summary.json", "--points", "beam2", "--output", "pics", cwd=tmp_path)
    assert good.returncode == 0, good.stderr
    assert sorted(p.name for p in (tmp_path / "pics").iterdir()) == [
        "chain.png",
        "load_displacement.png",
    ]


def test_check_validates_without_dolfinx(tmp_path):
    code = (
        "import sys; from fenicsbeam.cli import main; rc = main(['check', sys.argv[1]]); "
        "assert 'dolfinx' not in sys.modules and 'petsc4py' not in sys.modules; sys.exit(rc)"
    )
    scene = MESHES / "report_chain.toml"
    result = subprocess.run(
        [sys.executable, "-c", code, str(scene)], capture_output=True, text=True, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == (
        f"{scene}: 2 beams, 1 joint (1 revolute), 1 support, 1 load; degree 2, "
        "10 load steps, 406 unknowns\n"
    )
    bad = tmp_path / "bad.toml"
    bad.write_text(scene.read_text().replace('kind = "revolute"', 'kind = "hinge"'))
    result = run("check", str(bad), cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.startswith(f"error: {bad}:") and len(result.stderr.splitlines()) == 1
    assert "'hinge'" in result.stderr
    # several files: a line for each, every bad one reported
    result = run("check", str(bad), str(scene), str(bad), cwd=tmp_path)
    assert result.returncode == 2
    assert result.stdout.startswith(f"{scene}: 2 beams") and len(result.stdout.splitlines()) == 1
    assert len(result.stderr.splitlines()) == 2


def test_check_counts_the_unknowns_of_the_discretisation():
    from fenicsbeam.cli import unknown_count
    from fenicsbeam.problem import BeamProblem
    from fenicsbeam.scene import load_scene

    for name in ("report_chain", "three_link_arm", "bend45"):
        scene = load_scene(MESHES / f"{name}.toml")
        problem = BeamProblem(scene)
        size = sum(
            f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
            for f in problem.unknowns
        )
        assert unknown_count(scene) == size, name


def test_demo_lists_runs_and_passes_the_status_on(tmp_path, monkeypatch):
    listing = run("demo", cwd=tmp_path)
    assert listing.returncode == 0
    assert {"report_chain", "bend45"} <= {
        line.split()[0] for line in listing.stdout.splitlines()[1:]
    }
    wrong = run("demo", "nosuch", cwd=tmp_path)
    assert wrong.returncode == 2 and "no demo named 'nosuch' (demos: " in wrong.stderr
    home = tmp_path / "home"
    (home / "demos").mkdir(parents=True)
    (home / "demos" / "demo_tiny.py").write_text(
        "import sys\nfrom pathlib import Path\nPath('ran').write_text(__file__)\nsys.exit(3)\n"
    )
    monkeypatch.setenv("FENICSBEAM_HOME", str(home))
    tiny = run("demo", "tiny", cwd=tmp_path)
    assert tiny.returncode == 3
    assert (tmp_path / "ran").read_text() == str(home / "demos" / "demo_tiny.py")
    ran = run("demo", "bend45", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    assert list((tmp_path / "output").glob("*.png"))


def test_help_explains_every_command():
    top = run("--help", cwd=Path.cwd())
    assert top.returncode == 0
    for command in ("solve", "check", "plot", "demo"):
        assert command in top.stdout
        page = run(command, "--help", cwd=Path.cwd())
        assert page.returncode == 0 and "exit codes:" in page.stdout, command


def test_ctrl_c_stops_after_a_written_step(tmp_path):
    text = (MESHES / "report_chain.toml").read_text().replace("steps = 10", "steps = 2000")
    (tmp_path / "long.toml").write_text(text)
    process = subprocess.Popen(
        [sys.executable, "-m", "fenicsbeam.cli", "solve", "long.toml", "--output", "out"],
        cwd=tmp_path,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    summary = tmp_path / "out" / "summary.json"
    deadline = time.monotonic() + 120
    while not summary.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert stderr.splitlines()[-1] == "error: interrupted"
    result = json.loads(summary.read_text())
    assert result["converged"] is False and 1 <= len(result["steps"]) < 2000
    last = result["steps"][-1]["load_factor"]
    assert result["message"] == f"interrupted: last converged load factor {last:.6g}"


def mpiexec() -> str:
    beside = Path(sys.executable).parent / "mpiexec"
    found = str(beside) if beside.exists() else shutil.which("mpiexec")
    if found is None:
        pytest.fail("no mpiexec found")
    return found


def test_two_ranks_write_the_same_summary_and_fields(tmp_path):
    scene = str(MESHES / "report_chain.toml")
    command = [sys.executable, "-m", "fenicsbeam.cli", "solve", scene, "--quiet", "--output"]
    serial = subprocess.run([*command, "one", "--fields", "vtx"], cwd=tmp_path)
    parallel = subprocess.run(
        [mpiexec(), "-n", "2", *command, "two", "--fields", "vtx", "--plot"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert serial.returncode == 0 and parallel.returncode == 0, parallel.stderr
    one, two = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("one", "two"))
    assert one["load_factor"] == two["load_factor"] == 1.0
    for name in ("beam1", "beam2"):
        assert np.allclose(one["beams"][name]["end"], two["beams"][name]["end"], atol=1e-10)
        a, b = (np.array(s["centrelines"][name]["current"]) for s in (one, two))
        assert np.allclose(a, b, atol=1e-10)
    assert {p.name for p in (tmp_path / "two").iterdir()} == {
        "summary.json", "fields.bp", "chain.png", "load_displacement.png"
    }  # fmt: skip
    from test_output import read_vtx

    one_fields, two_fields = (read_vtx(tmp_path / d / "fields.bp") for d in ("one", "two"))
    assert len(one_fields) == len(two_fields) == 10
    a, b = one_fields[-1][1], two_fields[-1][1]
    assert len(a["m"]) == len(b["m"]) == 2 * 12 * 3  # cells x nodes, ghosts left out
    key = (a["beam"].ravel(), a["s"].ravel())
    order_a = np.lexsort(key)
    order_b = np.lexsort((b["beam"].ravel(), b["s"].ravel()))
    for name in ("displacement", "d1", "K", "m"):
        # at a cell end two cells' values meet: compare sorted by (beam, s, value)
        va, vb = a[name][order_a], b[name][order_b]
        assert np.allclose(np.sort(va, axis=0), np.sort(vb, axis=0), atol=1e-8), name


def test_several_scenes_cases_of_one_problem(tmp_path):
    """A scene with other loads, sections or springs is solved on the last problem (no
    set-up, the answer of a separate run, bit for bit); another structure gets its own."""
    chain = (MESHES / "report_chain.toml").read_text()
    lighter = tmp_path / "lighter.toml"
    lighter.write_text(chain.replace("force = [0, 150, -40]", "force = [0, 100, -40]"))
    softer = tmp_path / "softer.toml"
    softer.write_text(chain.replace("stiffness = 300.0", "stiffness = 150.0"))
    assert softer.read_text() != chain and lighter.read_text() != chain
    scenes = [
        str(MESHES / "report_chain.toml"),
        str(lighter),
        str(softer),
        str(MESHES / "bend45.toml"),
    ]
    out = tmp_path / "out"
    result = run("solve", *scenes, "--output", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    headers = [line for line in result.stdout.splitlines() if line.startswith("== ")]
    assert [h.split(": ", 1)[1].startswith("a case of") for h in headers] == [
        False, True, True, False,
    ]  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["bend45", "lighter", "report_chain", "softer"]
    for case in (lighter, softer):
        single = tmp_path / f"{case.stem}.json"
        assert (
            run("solve", str(case), "--quiet", "--json", str(single), cwd=tmp_path).returncode == 0
        )
        ours = json.loads((out / case.stem / "summary.json").read_text())
        theirs = json.loads(single.read_text())
        assert ours["timings"]["compile"] == 0.0
        assert ours["newton_iterations"] == theirs["newton_iterations"]
        for beam, b in theirs["beams"].items():
            assert ours["beams"][beam]["end"] == b["end"]
    # by continuation, in one load step: the same equilibrium to the solver's tolerance
    step = tmp_path / "step" / "lighter.toml"
    step.parent.mkdir()
    step.write_text(lighter.read_text().replace("steps = 10", "steps = 1"))
    assert step.read_text() != lighter.read_text()
    result = run("solve", scenes[0], str(step), "--continuation", "--output", "c", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    ours = json.loads((tmp_path / "c" / "lighter" / "summary.json").read_text())
    theirs = json.loads((tmp_path / "lighter.json").read_text())
    assert np.allclose(ours["beams"]["beam2"]["end"], theirs["beams"]["beam2"]["end"], atol=1e-9)
    assert ours["load_steps"] == 1 and ours["newton_iterations"] < 10


def test_several_scenes_bad_input(tmp_path):
    """Every file is checked before anything is solved; --json takes one scene."""
    bad = tmp_path / "bad.toml"
    bad.write_text((MESHES / "bend45.toml").read_text().replace("EA = 1e7", "EAA = 1e7"))
    result = run("solve", str(MESHES / "bend45.toml"), str(bad), "--output", "o", cwd=tmp_path)
    assert result.returncode == 2 and "unknown key 'EAA'" in result.stderr
    assert not (tmp_path / "o").exists()  # nothing solved, nothing written
    two = [str(MESHES / "bend45.toml"), str(MESHES / "report_chain.toml")]
    result = run("solve", *two, "--json", "s.json", cwd=tmp_path)
    assert result.returncode == 2 and "--json FILE takes one scene" in result.stderr
    (tmp_path / "again").mkdir()
    shutil.copy(MESHES / "bend45.toml", tmp_path / "again" / "bend45.toml")
    result = run("solve", two[0], str(tmp_path / "again" / "bend45.toml"), cwd=tmp_path)
    assert result.returncode == 2 and "named alike (bend45)" in result.stderr


def test_several_scenes_on_two_ranks(tmp_path):
    """The cases of one problem under mpiexec -n 2: the serial run's summaries, fields too."""
    chain = (MESHES / "report_chain.toml").read_text()
    lighter = tmp_path / "lighter.toml"
    lighter.write_text(chain.replace("force = [0, 150, -40]", "force = [0, 100, -40]"))
    scenes = [str(MESHES / "report_chain.toml"), str(lighter)]
    command = [sys.executable, "-m", "fenicsbeam.cli", "solve", *scenes, "--quiet", "--output"]
    serial = subprocess.run([*command, "one"], cwd=tmp_path)
    parallel = subprocess.run(
        [mpiexec(), "-n", "2", *command, "two", "--fields", "xdmf"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert serial.returncode == 0 and parallel.returncode == 0, parallel.stderr
    for stem in ("report_chain", "lighter"):
        one, two = (
            json.loads((tmp_path / d / stem / "summary.json").read_text()) for d in ("one", "two")
        )
        for name in ("beam1", "beam2"):
            assert np.allclose(one["beams"][name]["end"], two["beams"][name]["end"], atol=1e-10)
        assert (tmp_path / "two" / stem / "fields.xdmf").exists()
    assert two["timings"]["compile"] == 0.0  # (lighter: a case, nothing compiled)
