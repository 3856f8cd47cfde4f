"""The command line: scene file in, JSON summary out, clear errors and exit codes."""

import json
import subprocess
import sys
from pathlib import Path

from mpi4py import MPI

import numpy as np
import pytest

DEMOS = Path(__file__).resolve().parents[1] / "demos"

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="runs its own processes")


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fenicsbeam.cli", *args], cwd=cwd, capture_output=True, text=True
    )


def test_solve_writes_summary(tmp_path):
    out = tmp_path / "bend.json"
    result = run("solve", str(DEMOS / "bend45.toml"), "--json", str(out), cwd=tmp_path)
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
    text = (DEMOS / "bend45.toml").read_text().replace("EA = 1e7", "EAA = 1e7")
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    result = run("solve", str(scene), cwd=tmp_path)
    assert result.returncode == 2
    assert "unknown key 'EAA'" in result.stderr
    assert "Traceback" not in result.stderr


def test_failed_solve_exits_nonzero_and_says_why(tmp_path):
    text = (DEMOS / "bend45.toml").read_text().replace("steps = 12", "steps = 1\nmax_cuts = 0")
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
    text = (DEMOS / "report_chain.toml").read_text().replace(
        'start = [1, 0, 0]\nend = [2, 0, 0]', 'start = [1.1, 0, 0]\nend = [2, 0, 0]'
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
    result = run("solve", str(DEMOS / "report_chain.toml"), "--json", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    elbow = json.loads(out.read_text())["joints"]["elbow"]
    assert elbow["kind"] == "revolute"
    assert abs(elbow["angle"] - 0.3734308768) < 1e-7
    assert elbow["slide"] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(elbow["force"], [0.0, 150.0, -40.0], atol=1e-8)
    assert abs(np.dot(elbow["moment"], [0, 0, 1.0])) > 100.0


def test_progress_per_load_step_and_quiet(tmp_path):
    loud = run("solve", str(DEMOS / "bend45.toml"), cwd=tmp_path)
    assert loud.returncode == 0
    steps = [line for line in loud.stderr.splitlines() if line.startswith("load ")]
    assert len(steps) == 12 and "Newton iterations, residual" in steps[-1]
    assert steps[-1].startswith("load    1.0000")
    quiet = run("solve", str(DEMOS / "bend45.toml"), "--quiet", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""
