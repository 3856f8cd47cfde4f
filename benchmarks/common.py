"""Shared helpers of the benchmarks: PETSc event timings, memory, subprocesses, tables.

The orchestrating programs never import DOLFINx or PETSc themselves: every configuration
runs in a fresh subprocess (its peak memory is then its own) that prints one JSON line. The
PETSc helpers import petsc4py lazily, after ``fenicsbeam`` has ordered the MPI imports.
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "EVENTS",
    "OUTPUT",
    "ROOT",
    "cold_cache_env",
    "event_delta",
    "event_snapshot",
    "fit_exponent",
    "interpolate_time",
    "load_average",
    "machine",
    "markdown_table",
    "refinement_curve",
    "peak_rss_mb",
    "run_json",
    "start_petsc_log",
]

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "output" / "benchmarks"

# PETSc events of one Newton solve, disjoint in this code's SNES set-up: SNESFunctionEval
# (residual assembly), SNESJacobianEval (Jacobian assembly), PCSetUp (LU factorisation,
# symbolic and numeric; MUMPS analysis) and KSPSolve (the triangular solves). The
# MatLUFactor* and MatSolve events are inside PCSetUp and KSPSolve.
EVENTS = (
    "SNESSolve",
    "SNESFunctionEval",
    "SNESJacobianEval",
    "PCSetUp",
    "KSPSolve",
    "MatLUFactorSym",
    "MatLUFactorNum",
    "MatSolve",
)


def start_petsc_log() -> None:
    """Switch PETSc's event logging on (call once, after ``import fenicsbeam``)."""
    from petsc4py import PETSc

    PETSc.Log.begin()


def event_snapshot() -> dict[str, tuple[int, float]]:
    """Cumulative (count, seconds) of each of :data:`EVENTS` on this rank."""
    from petsc4py import PETSc

    snapshot = {}
    for name in EVENTS:
        info = PETSc.Log.Event(name).getPerfInfo()
        snapshot[name] = (int(info["count"]), float(info["time"]))
    return snapshot


def event_delta(
    before: dict[str, tuple[int, float]], after: dict[str, tuple[int, float]]
) -> dict[str, dict[str, float]]:
    """Counts and seconds of each event between two snapshots."""
    return {
        name: {"count": after[name][0] - before[name][0], "time": after[name][1] - before[name][1]}
        for name in before
    }


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (MB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_json(
    args: Sequence[str], *, env: dict[str, str] | None = None, timeout: float = 1800
) -> dict[str, Any]:
    """Run a worker subprocess and return the JSON object on the last line of its stdout.

    Raises:
        RuntimeError: the worker failed; the message holds the end of its stderr.
    """
    result = subprocess.run(
        list(args), capture_output=True, text=True, env=env, timeout=timeout, cwd=ROOT
    )
    lines = [line for line in result.stdout.splitlines() if line.startswith("{")]
    if result.returncode != 0 or not lines:
        tail = "\n".join(result.stderr.splitlines()[-15:])
        raise RuntimeError(f"{' '.join(args)} exited {result.returncode}:\n{tail}")
    return json.loads(lines[-1])


@contextmanager
def cold_cache_env() -> Iterator[dict[str, str]]:
    """Environment for a subprocess with an empty JIT cache (removed afterwards).

    Both ``FENICSBEAM_CACHE_DIR`` and ``XDG_CACHE_HOME`` (DOLFINx's own default cache) point
    into a fresh temporary folder, so nothing compiled before is found.
    """
    folder = tempfile.mkdtemp(prefix="fenicsbeam-cold-")
    env = dict(os.environ)
    env["FENICSBEAM_CACHE_DIR"] = os.path.join(folder, "fenicsbeam")
    env["XDG_CACHE_HOME"] = folder
    try:
        yield env
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def machine() -> str:
    """One line naming the machine: CPU model, ``nproc``, Python."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0))
    return f"{model}, nproc = {cores}, Python {sys.version.split()[0]}"


def load_average() -> str:
    """The 1-minute load average, to tell how busy the machine was during a benchmark."""
    return f"load average {os.getloadavg()[0]:.1f} on {len(os.sched_getaffinity(0))} cores"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table; floats are printed as given (format them before)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(" --- " for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def print_report(
    heading: str, command: str, note: str, headers: Sequence[str], rows: Sequence[Sequence[Any]]
) -> None:
    """A benchmark's report on stdout: its heading, the command run with a note on how (the
    load average appended), and its table."""
    print(f"## {heading}\n\n`{command}`: {note}; {load_average()}.\n")
    print(markdown_table(headers, rows))


def fit_exponent(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log y against log x (the growth exponent); nan if < 2 points."""
    pairs = [(a, b) for a, b in zip(x, y, strict=True) if a > 0 and b > 0]
    if len(pairs) < 2:
        return math.nan
    lx, ly = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    return float(np.polyfit(lx, ly, 1)[0])


def refinement_curve(times: Sequence[float], errors: Sequence[float]) -> list[tuple[float, float]]:
    """The points (time, error), given in order of refinement, while the error decreases.

    A point that does not improve on every coarser one (the error has reached its floor,
    or a failed solve) ends the curve's useful part and is left out.
    """
    curve: list[tuple[float, float]] = []
    for t, e in zip(times, errors, strict=True):
        if math.isfinite(e) and e > 0 and math.isfinite(t) and (not curve or e < curve[-1][1]):
            curve.append((t, e))
    return curve


def interpolate_time(times: Sequence[float], errors: Sequence[float], target: float) -> float:
    """Time to reach ``target`` error: the least time at which an error at or below it came.

    That is a run whose error is ``target`` or less, or a point interpolated in log-log
    between two consecutive runs of the refinement curve whose errors bracket ``target``.
    (A coarse target that even the coarsest run beats is reached in that run's time: a
    code is not slower at 1e-3 for being more accurate than asked.)

    Args:
        times: run times, in order of refinement (e.g. increasing element counts).
        errors: the errors of those runs.
        target: the error at which the time is wanted.

    Returns:
        The time, or nan when no run reaches ``target`` (no extrapolation to finer runs).
    """
    reached = [
        t for t, e in zip(times, errors, strict=True)
        if math.isfinite(t) and math.isfinite(e) and e <= target
    ]  # fmt: skip
    curve = refinement_curve(times, errors)
    if len(curve) >= 2:
        le = np.log([e for _, e in curve])[::-1]  # increasing
        lt = np.log([t for t, _ in curve])[::-1]
        x = math.log(target)
        if le[0] <= x <= le[-1]:
            reached.append(float(np.exp(np.interp(x, le, lt))))
    return min(reached) if reached else math.nan
