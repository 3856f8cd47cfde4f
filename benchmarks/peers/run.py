"""Peer codes on the benchmark cases: Exudyn and OpenSees, each in its own virtual environment.

Run with this project's interpreter (``make peers`` creates the peers' environments)::

    .venv/bin/python benchmarks/peers/run.py [--cases bend45 elastica] [--elements 8 16 32 64]

Each point runs ``exudyn_case.py`` or ``opensees_case.py`` in a subprocess with the peer's
interpreter (``.venv-exudyn``, ``.venv-opensees``) and reads the JSON line it prints; a peer
whose environment is missing is skipped with a message. The table gives, per solver, case
and element count: the relative tip error ``|tip - ref| / |ref|``, the static solve's wall
time (best of ``--repeat`` fresh models, measured inside the peer's script), model set-up
time, load steps and Newton iterations.

References:

* ``bend45``: this code's converged tip for P = 600 (64 P3 elements, relative ~1e-9,
  ``tests/verification/test_bend45.py``).
* ``elastica``: the planar Reissner rod with the cases' own EA = GA = 1e7 (extensible and
  shearable), by shooting (RK4 with Richardson extrapolation). It differs from the
  inextensible elliptic-integral elastica (``tests/verification/references.py``) by ~1e-6
  relative, the stretch and shear; ``error_closed_form`` is the error against the latter.
* ``helix`` and ``chain`` (the report's two beams and revolute joint): this code's
  converged tips (P3 x 256 and 64 elements per beam, estimated errors 1e-12 and 7e-15 of
  L), stored in ``benchmarks/work_precision_reference.json`` with the command that made
  them. Only Exudyn models the chain (:data:`PEER_CASES`): OpenSees' zero-length springs
  assume small rotations.

Other benchmarks import :func:`peer_results`.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "PEERS", "PEER_CASES", "peer_results", "reference_tip", "reissner_elastica_tip", "rod_end",
]  # fmt: skip

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PEERS = {
    "exudyn": (ROOT / ".venv-exudyn" / "bin" / "python", HERE / "exudyn_case.py"),
    "opensees": (ROOT / ".venv-opensees" / "bin" / "python", HERE / "opensees_case.py"),
}
#: The cases each peer's script models.
PEER_CASES = {
    "exudyn": ("bend45", "elastica", "helix", "chain"),
    "opensees": ("bend45", "elastica", "helix"),
}
# Tip of the 45-degree bend for P = 600, 64 P3 elements (tests/verification/test_bend45.py).
BEND45_TIP = (47.150095525452, 15.68468908838, 53.475478628352)
# The elastica of the cases: length 1, EI = 1, EA = GA = 1e7 (tests/verification).
ELASTICA = {"length": 1.0, "EI": 1.0, "EA": 1e7, "GA": 1e7}


def rod_end(
    m0: float, force: float, stiffness: tuple[float, float, float], n: int
) -> tuple[float, float, float]:
    """Integrate the planar Reissner rod from the clamp with moment m0; returns (x, y, m) at L.

    State (x, y, theta, m) along s in [0, L]; the internal force is the tip's dead force
    (0, P) everywhere, N = P sin(theta), V = P cos(theta); r' = (1 + N / EA) t + V / GA n,
    theta' = m / EI, m' = -(r' x (0, P))_z = -P x'. Classical RK4, n steps.
    """
    ei, ea, ga = stiffness

    def rhs(theta: float, m: float) -> tuple[float, float, float, float]:
        c, s = math.cos(theta), math.sin(theta)
        stretch, shear = 1 + force * s / ea, force * c / ga
        dx = stretch * c - shear * s
        dy = stretch * s + shear * c
        return dx, dy, m / ei, -force * dx

    h = ELASTICA["length"] / n
    x, y, theta, m = 0.0, 0.0, 0.0, m0
    for _ in range(n):
        k1 = rhs(theta, m)
        k2 = rhs(theta + h / 2 * k1[2], m + h / 2 * k1[3])
        k3 = rhs(theta + h / 2 * k2[2], m + h / 2 * k2[3])
        k4 = rhs(theta + h * k3[2], m + h * k3[3])
        x, y, theta, m = (
            v + h / 6 * (a + 2 * b + 2 * c + d)
            for v, a, b, c, d in zip((x, y, theta, m), k1, k2, k3, k4, strict=True)
        )
    return x, y, m


@functools.cache
def reissner_elastica_tip(
    alpha: float, EA: float = 1e7, GA: float = 1e7, n: int = 800
) -> tuple[float, float, float]:
    """Tip of the planar extensible, shearable cantilever (length 1, EI = 1) under (0, alpha).

    Shooting on the clamp moment m0 (secant, from the inextensible guess alpha * 0.45) until
    the tip is moment-free; RK4 with n and 2 n steps, Richardson-extrapolated (O(h^5) left).

    Returns:
        (x, y, 0): the tip's current position.
    """
    stiffness = (ELASTICA["EI"], EA, GA)

    def tip(steps: int) -> tuple[float, float]:
        a, b = 0.45 * alpha, 0.46 * alpha
        fa, fb = rod_end(a, alpha, stiffness, steps)[2], rod_end(b, alpha, stiffness, steps)[2]
        for _ in range(50):
            if fb == fa:
                break
            a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
            fb = rod_end(b, alpha, stiffness, steps)[2]
            if abs(b - a) < 1e-15 * abs(b):
                break
        x, y, _ = rod_end(b, alpha, stiffness, steps)
        return x, y

    coarse, fine = tip(n), tip(2 * n)
    x, y = ((16 * f - c) / 15 for f, c in zip(fine, coarse, strict=True))
    return x, y, 0.0


def _closed_form_tip(alpha: float) -> tuple[float, float, float]:
    """The inextensible elastica of tests/verification/references.py, as a tip position."""
    sys.path.insert(0, str(ROOT / "tests" / "verification"))
    try:
        from references import elastica_tip  # type: ignore[import-not-found]
    finally:
        sys.path.pop(0)
    u, w = elastica_tip(alpha)
    return 1.0 - u, w, 0.0


def reference_tip(case: str, load: float | None = None) -> tuple[float, float, float]:
    """The reference tip of a case: elastica (P L^2 / EI = load), bend45, helix, chain."""
    if case in ("bend45", "helix", "chain"):
        stored = {"bend45": 600.0, "helix": 2.0, "chain": 1.0}[case]
        if load not in (None, stored):
            raise ValueError(f"case {case!r}: a reference tip for load {load} is not stored")
        if case == "bend45":
            return BEND45_TIP
        references = json.loads((ROOT / "benchmarks" / "work_precision_reference.json").read_text())
        x, y, z = references[case]["tip"]
        return x, y, z
    if case == "elastica":
        return reissner_elastica_tip(10.0 if load is None else float(load))
    raise ValueError(f"case {case!r}: expected 'bend45', 'elastica', 'helix' or 'chain'")


def _relative(tip: Sequence[float], ref: Sequence[float]) -> float:
    return math.dist(tip, ref) / math.hypot(*ref)


def _run(command: list[str], timeout: float) -> dict[str, Any]:
    """Run a peer's script; the JSON object on the last such line of its stdout."""
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    lines = [line for line in result.stdout.splitlines() if line.startswith("{")]
    if result.returncode != 0 or not lines:
        tail = "\n".join(result.stderr.splitlines()[-5:])
        raise RuntimeError(f"{' '.join(command)} exited {result.returncode}: {tail}")
    return json.loads(lines[-1])


def peer_results(
    case: str,
    elements_list: Sequence[int],
    *,
    peers: Sequence[str] = ("exudyn", "opensees"),
    steps: int | None = None,
    load: float | None = None,
    repeat: int = 3,
    extra: dict[str, Sequence[str]] | None = None,
    timeout: float = 900,
) -> list[dict[str, Any]]:
    """Solve a case with each available peer for each element count.

    Args:
        case: ``"bend45"``, ``"elastica"``, ``"helix"`` or ``"chain"``.
        elements_list: element counts (per beam).
        peers: which of :data:`PEERS`; one whose environment is missing is skipped (message
            on stderr), and so is one that does not model the case (:data:`PEER_CASES`).
        steps: load steps (default: each script's own).
        load: tip force (default: bend45 600, elastica 10, helix 2; chain: a factor, 1).
        repeat: fresh models solved per point; the best solve time is kept.
        extra: more command-line options per peer, e.g. ``{"opensees": ["--no-shear"]}``.
        timeout: seconds per point.

    Returns:
        One dict per converged point, with the keys of the scripts' JSON (``tip``, ``time_s``,
        ``setup_s``, ``steps``, ``iterations``, ``elements``, ``solver``, ``version``,
        ``converged``, ``load``, ``model``) plus ``case``, ``error`` (relative to
        :func:`reference_tip`) and, for the elastica, ``error_closed_form``. Points that fail
        or do not converge are left out with a message on stderr.
    """
    reference = reference_tip(case, load)
    closed = _closed_form_tip(10.0 if load is None else load) if case == "elastica" else None
    results = []
    for name in peers:
        python, script = PEERS[name]
        if case not in PEER_CASES[name]:
            continue
        if not python.exists():
            print(f"peers: {name} skipped: {python} is missing (run `make peers`)", file=sys.stderr)
            continue
        for elements in elements_list:
            command = [str(python), str(script), "--case", case, "--elements", str(elements)]
            command += ["--repeat", str(repeat)]
            if steps is not None:
                command += ["--steps", str(steps)]
            if load is not None:
                command += ["--load", str(load)]
            command += list((extra or {}).get(name, ()))
            try:
                point = _run(command, timeout)
            except (RuntimeError, subprocess.TimeoutExpired, json.JSONDecodeError) as e:
                print(f"peers: {name} {case} {elements} elements failed: {e}", file=sys.stderr)
                continue
            if not point.get("converged", True):
                print(f"peers: {name} {case} {elements} elements did not converge", file=sys.stderr)
                continue
            point["case"] = case
            point["error"] = _relative(point["tip"], reference)
            if closed is not None:
                point["error_closed_form"] = _relative(point["tip"], closed)
            results.append(point)
    return results


def table(points: Sequence[dict[str, Any]]) -> str:
    """A markdown table of peer points."""
    lines = [
        "| solver | case | elements | rel. error | solve s | setup s | steps (done) | Newton |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for p in points:
        lines.append(
            f"| {p['solver']} {p['version']} | {p['case']} | {p['elements']} | "
            f"{p['error']:.2e} | {p['time_s']:.4f} | {p['setup_s']:.4f} | "
            f"{p['steps']} ({p.get('steps_done', p['steps'])}) | "
            f"{p['iterations']} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", nargs="+", default=["bend45", "elastica", "helix", "chain"])
    parser.add_argument("--elements", nargs="+", type=int, default=[8, 16, 32, 64, 128])
    parser.add_argument("--peers", nargs="+", default=list(PEERS), choices=list(PEERS))
    parser.add_argument("--steps", type=int, help="load steps (default: each script's own)")
    parser.add_argument("--repeat", type=int, default=3, help="fresh solves per point")
    parser.add_argument("--json", type=Path, help="also write the points to this file")
    args = parser.parse_args()
    points = []
    for case in args.cases:
        points += peer_results(
            case, args.elements, peers=args.peers, steps=args.steps, repeat=args.repeat
        )
    print(table(points))
    models = sorted({f"{p['solver']} ({p['case']}): {p['model']}" for p in points})
    print("\n".join(["", *models]))
    if args.json:
        args.json.write_text(json.dumps(points, indent=1))


if __name__ == "__main__":
    main()
