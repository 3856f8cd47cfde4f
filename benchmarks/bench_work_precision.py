"""Work-precision: tip error against wall time, P1, P2 and P3, on four cases.

Run (warm JIT cache; about 5 min on a 2-core machine, ``--quick`` about 1 min)::

    .venv/bin/python benchmarks/bench_work_precision.py [--quick] [--peers] [--jit all]

Cases (the verification set-ups of ``tests/verification``):

* ``elastica``: cantilever, perpendicular tip force P L^2 / EI = 10, EA = GA = 1e7 EI / L^2
  (2 load steps), planar: solved as every planar scene is (``formulation = "auto"``, the
  3-unknown "half-angle" problem).
  Reference: the planar Reissner rod with the same EA and GA (shooting, RK4 with Richardson
  extrapolation), which reduces to the elliptic-integral elastica when EA, GA -> oo (checked
  when the reference is made; the two differ by ~1e-6 L here, the stretch and shear).
* ``bend45``: Bathe & Bolourchi's 45-degree bend, tip force P = 600 (2 load steps).
* ``helix``: roll-up by M = 4 pi EI / L plus a force EI / L^2 * 2 along the moment axis, a
  3D helix with rotations past 2 pi (20 load steps).
* ``chain``: the report's two beams and revolute joint (``meshes/report_chain.toml``), the
  element count set on both beams.

The last three are compared with a fine converged solve (P3), stored with the command that
made it in ``benchmarks/work_precision_reference.json`` (``--reference`` recomputes it).
Error = |tip - reference| / L, with L the total reference length.

Every configuration runs in its own subprocess (its peak memory is its own), best of
``--repeat`` (3) runs: warm set-up (``discretise`` + ``Solver``, the formulation ``solve``
would take, forms from the warm cache; the first run's through UFL, the later runs' from
its recipe, ``fenicsbeam.recipe``, as a sweep's second problem would be; a second table per
case times our first runs instead),
solve, and inside the solve PETSc's events: residual assembly (SNESFunctionEval), Jacobian
assembly (SNESJacobianEval), LU factorisation (PCSetUp) and triangular solves (KSPSolve).
The cold JIT of a form set (case, degree: each case at P2 by default, ``--jit all`` for
every degree, about 2 min more) is timed once in a subprocess with an empty cache. Tables
(markdown) go to stdout, the plot and the raw numbers to ``output/benchmarks/``. With
``--peers``, ``benchmarks/peers/run.py``'s ``peer_results`` adds other codes (Exudyn on
every case, OpenSees but on the chain) and the run-time ratios at equal error. The time to
reach an error is the least time at which a code gave that error or less
(``common.interpolate_time``): a run's, or interpolated in log-log between two runs that
bracket it; the same rule for every code.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import (  # noqa: E402
    OUTPUT,
    ROOT,
    cold_cache_env,
    event_delta,
    event_snapshot,
    interpolate_time,
    load_average,
    machine,
    markdown_table,
    peak_rss_mb,
    run_json,
    start_petsc_log,
)

REFERENCE_FILE = HERE / "work_precision_reference.json"
REFERENCE_COMMAND = ".venv/bin/python benchmarks/bench_work_precision.py --reference"
TARGETS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)


@dataclasses.dataclass(frozen=True)
class Case:
    """One benchmark case: how to label, normalise and read it."""

    title: str
    length: float  # total reference length: errors are relative to it
    tip: str  # the beam whose end is the tip
    elements: dict[int, tuple[int, ...]]  # element counts per degree
    quick: dict[int, tuple[int, ...]]


def _counts(first: int, last: int, factor: int = 2) -> tuple[int, ...]:
    """first, first * factor, ... up to last."""
    counts = [first]
    while counts[-1] * factor <= last:
        counts.append(counts[-1] * factor)
    return tuple(counts)


# Element counts: from ~1e-2 down to ~1e-11 or the round-off floor (P1 stops near 1e-7 at
# 1024 elements: 1e-10 would need 30 000).
CASES = {
    "elastica": Case(
        "elastica, PL²/EI = 10",
        1.0,
        "beam",
        {1: _counts(4, 1024, 4), 2: _counts(2, 256), 3: _counts(2, 64)},
        {1: (4, 32, 256), 2: (4, 16, 64), 3: (2, 8, 32)},
    ),
    "bend45": Case(
        "45° bend, P = 600",
        100.0 * math.pi / 4,
        "bend",
        {1: _counts(4, 1024, 4), 2: _counts(2, 256), 3: _counts(2, 32)},
        {1: (4, 32, 256), 2: (4, 16, 64), 3: (2, 8, 32)},
    ),
    "helix": Case(
        "helical roll-up, M = 4πEI/L",
        1.0,
        "beam",
        {1: _counts(16, 1024, 4), 2: _counts(4, 256), 3: _counts(4, 64)},
        {1: (16, 64, 256), 2: (8, 32, 64), 3: (4, 16, 32)},
    ),
    "chain": Case(
        "two beams, revolute joint",
        2.0,
        "beam2",
        {1: _counts(2, 512, 4), 2: _counts(1, 64), 3: _counts(1, 16)},
        {1: (2, 16, 128), 2: (1, 4, 16), 3: (1, 2, 8)},
    ),
}

# Load steps: like the peers', the fewest that converge at every degree and element count
# with no failed attempt (the "mip" tangent; the exact one needed 10 and 12). The planar
# elastica converges in 2 (14 Newton iterations); its 3D problem needs 4 (24 iterations).
# The report's chain converges in 1 (7 iterations; its scene file asks for 10, 40
# iterations), Exudyn's in 2.
STEPS = {"elastica": 2, "bend45": 2, "chain": 1}

# The references: a fine P3 solve and the next coarser one (their difference bounds the
# reference's error).
REFERENCE_SOLVES = {"bend45": 128, "helix": 256, "chain": 64}


# --------------------------------------------------------------------------------------------
# Scenes (imported lazily: the orchestrator never loads DOLFINx)
# --------------------------------------------------------------------------------------------


def scene(case: str, degree: int, elements: int) -> Any:
    """The scene of ``case`` with ``elements`` per beam of Lagrange ``degree``."""
    sys.path.insert(0, str(ROOT / "tests" / "verification"))
    from cases import bend45, cantilever, isotropic

    import fenicsbeam

    if case == "elastica":
        section = isotropic(EI=1.0, EA=1e7)
        return cantilever(
            elements=elements, degree=degree, section=section, force=(0.0, 10.0, 0.0),
            steps=STEPS[case],
        )  # fmt: skip
    if case == "bend45":
        return bend45(P=600.0, elements=elements, degree=degree, steps=STEPS[case])
    if case == "helix":
        moment, force = (0.0, 0.0, 4 * math.pi), (0.0, 0.0, 2.0)
        return cantilever(
            elements=elements, degree=degree, section=isotropic(), moment=moment, force=force,
            steps=20,
        )  # fmt: skip
    if case == "chain":
        path = next(
            p for p in (ROOT / "meshes" / "report_chain.toml", ROOT / "demos" / "report_chain.toml")
            if p.exists()
        )  # fmt: skip
        s = fenicsbeam.load_scene(path)
        beams = tuple(dataclasses.replace(b, elements=elements) for b in s.beams)
        solver = dataclasses.replace(s.solver, degree=degree, steps=STEPS[case])
        return dataclasses.replace(s, beams=beams, solver=solver)
    raise ValueError(f"unknown case {case!r}: expected one of {', '.join(CASES)}")


# --------------------------------------------------------------------------------------------
# The elastica reference: the planar Reissner rod by shooting
# --------------------------------------------------------------------------------------------


def reissner_tip(
    alpha: float, *, EA: float, GA: float, EI: float = 1.0, n: int = 4000
) -> tuple[float, float]:
    """Tip (x, y) of a clamped planar Reissner rod of unit length under a tip force alpha EI.

    The force P = (0, alpha EI) is uniform along the rod; with theta the tangent angle,
    t = (cos, sin) theta and d = (-sin, cos) theta: r' = t (1 + P.t / EA) + d P.d / GA,
    theta' = m / EI, m' = -(r' x P)_z, theta(0) = 0, r(0) = 0, m(1) = 0. The moment at the
    clamp is found by the secant method; RK4 on n and 2n steps, Richardson-extrapolated.
    Use ``EA = GA = math.inf`` for the inextensible, unshearable elastica.
    """
    P = alpha * EI

    def integrate(m0: float, steps: int) -> tuple[float, float, float]:
        h = 1.0 / steps

        def f(theta: float, m: float) -> tuple[float, float, float, float]:
            c, s = math.cos(theta), math.sin(theta)
            axial, shear = P * s / EA, P * c / GA  # P.t / EA, P.d / GA
            dx = c * (1 + axial) - s * shear
            dy = s * (1 + axial) + c * shear
            return m / EI, -dx * P, dx, dy

        theta, m, x, y = 0.0, m0, 0.0, 0.0
        for _ in range(steps):
            k1 = f(theta, m)
            k2 = f(theta + h / 2 * k1[0], m + h / 2 * k1[1])
            k3 = f(theta + h / 2 * k2[0], m + h / 2 * k2[1])
            k4 = f(theta + h * k3[0], m + h * k3[1])
            theta += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            m += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            x += h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            y += h / 6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        return m, x, y

    def shoot(steps: int) -> tuple[float, float]:
        a, b = 0.5 * P, 0.4 * P
        fa, fb = integrate(a, steps)[0], integrate(b, steps)[0]
        for _ in range(60):
            if fb == fa:
                break
            a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
            fb = integrate(b, steps)[0]
            if abs(fb) < 1e-15 * P:
                break
        _, x, y = integrate(b, steps)
        return x, y

    (xc, yc), (xf, yf) = shoot(n), shoot(2 * n)
    return (16 * xf - xc) / 15, (16 * yf - yc) / 15


def make_references() -> dict[str, Any]:
    """Compute every reference (a few minutes) and write :data:`REFERENCE_FILE`."""
    import numpy as np

    import fenicsbeam  # noqa: F401

    sys.path.insert(0, str(ROOT / "tests" / "verification"))
    from references import elastica_tip

    from fenicsbeam.solver import solve

    out: dict[str, Any] = {"command": REFERENCE_COMMAND, "machine": machine()}
    # elastica: the shooting solution, checked against the closed form without stretch
    u, w = elastica_tip(10.0)
    x0, y0 = reissner_tip(10.0, EA=math.inf, GA=math.inf)
    check = math.hypot(x0 - (1 - u), y0 - w)
    assert check < 1e-11, f"shooting misses the closed-form elastica by {check:.2e}"
    x, y = reissner_tip(10.0, EA=1e7, GA=1e7)
    x2, y2 = reissner_tip(10.0, EA=1e7, GA=1e7, n=8000)
    out["elastica"] = {
        "tip": [x, y, 0.0],
        "method": "planar Reissner rod, EA = GA = 1e7, shooting, RK4 4000/8000 steps + Richardson",
        "closed_form_inextensible": [1 - u, w, 0.0],
        "shooting_inextensible_vs_closed_form": check,
        "estimated_error": math.hypot(x2 - x, y2 - y),
    }
    for case, n in REFERENCE_SOLVES.items():
        tips = []
        for elements in (n // 2, n):
            t0 = time.perf_counter()
            problem, report = solve(scene(case, 3, elements))
            assert report.converged, report.message
            tips.append(problem.end_state(CASES[case].tip, "end")[0])
            print(f"reference {case} P3 x {elements}: {time.perf_counter() - t0:.1f} s",
                  file=sys.stderr)  # fmt: skip
        out[case] = {
            "tip": tips[1].tolist(),
            "method": f"P3 x {n} elements per beam",
            "estimated_error": float(np.linalg.norm(tips[1] - tips[0]) / CASES[case].length),
            "estimated_error_note": f"|tip(P3 x {n}) - tip(P3 x {n // 2})| / L",
        }
    REFERENCE_FILE.write_text(json.dumps(out, indent=2) + "\n")
    return out


def references() -> dict[str, Any]:
    """The stored references (computed first if the file is missing)."""
    if not REFERENCE_FILE.exists():
        print(f"no {REFERENCE_FILE.name}: computing it ({REFERENCE_COMMAND})", file=sys.stderr)
        return run_json([sys.executable, __file__, "--reference"], timeout=3600)
    return json.loads(REFERENCE_FILE.read_text())


# --------------------------------------------------------------------------------------------
# Workers (one subprocess per configuration)
# --------------------------------------------------------------------------------------------


def worker(case: str, degree: int, elements: int, repeat: int) -> dict[str, Any]:
    """Best of ``repeat`` set-ups and solves of one configuration, in this process."""
    import gc

    from mpi4py import MPI

    import fenicsbeam  # noqa: F401
    from fenicsbeam.solver import Solver, discretise

    start_petsc_log()
    s = scene(case, degree, elements)
    rss_start = peak_rss_mb()
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        problem = discretise(s, MPI.COMM_SELF)
        solver = Solver(problem)
        t1 = time.perf_counter()
        before = event_snapshot()
        report = solver.solve()
        t2 = time.perf_counter()
        events = event_delta(before, event_snapshot())
        tip = problem.end_state(CASES[case].tip, "end")[0]
        unknowns = sum(
            f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.bs
            for f in problem.unknowns
        )
        runs.append(
            {
                "setup": t1 - t0,
                "compile": solver.timings["compile"],
                "solve": t2 - t1,
                "events": events,
                "converged": report.converged,
                "steps": len(report.steps),
                "iterations": report.newton_iterations,
                "failed": report.failed_iterations,
                "linear_solver": solver.linear_solver,
                "formulation": f"planar, {problem.rotation}"
                if hasattr(problem, "rotation")
                else "3D",
                "tip": tip.tolist(),
                "unknowns": unknowns,
            }
        )
        del problem, solver
        gc.collect()
    best = min(runs, key=lambda r: r["solve"])
    return {
        "case": case,
        "degree": degree,
        "elements": elements,
        **best,
        "setup": min(r["setup"] for r in runs),
        "compile": min(r["compile"] for r in runs),
        "setup_first": runs[0]["setup"],
        "solve_first": runs[0]["solve"],
        "solve_runs": [r["solve"] for r in runs],
        "rss_start": rss_start,
        "rss_peak": peak_rss_mb(),
    }


def cold_worker(case: str, degree: int) -> dict[str, Any]:
    """Set-up of one configuration with whatever cache the environment names (cold)."""
    from mpi4py import MPI

    import fenicsbeam  # noqa: F401
    from fenicsbeam.solver import Solver, discretise

    s = scene(case, degree, 4)
    t0 = time.perf_counter()
    solver = Solver(discretise(s, MPI.COMM_SELF))
    return {
        "case": case,
        "degree": degree,
        "compile": solver.timings["compile"],
        "setup": time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------------------------
# The orchestrator
# --------------------------------------------------------------------------------------------


def _error(tip: Any, reference: list[float], length: float) -> float:
    if tip is None or len(tip) != 3:
        return math.nan
    return math.dist(tip, reference) / length


def _fmt(x: float, spec: str) -> str:
    return "—" if x is None or not math.isfinite(x) else format(x, spec)


def measure(args: argparse.Namespace, refs: dict[str, Any]) -> list[dict[str, Any]]:
    """Run every configuration in a subprocess; add its error."""
    rows = []
    for case in args.cases:
        info = CASES[case]
        counts = info.quick if args.quick else info.elements
        for degree in args.degrees:
            for elements in counts[degree]:
                t0 = time.perf_counter()
                cmd = [sys.executable, __file__, "--worker", case, str(degree), str(elements)]
                try:
                    row = run_json([*cmd, "--repeat", str(args.repeat)])
                except RuntimeError as e:
                    print(f"  {case} P{degree} x {elements}: FAILED {e}", file=sys.stderr)
                    continue
                row["error"] = (
                    _error(row["tip"], refs[case]["tip"], info.length)
                    if row["converged"]
                    else math.nan
                )
                rows.append(row)
                print(
                    f"  {case} P{degree} x {elements}: error {row['error']:.2e}, solve "
                    f"{row['solve']:.3f} s ({time.perf_counter() - t0:.1f} s wall)",
                    file=sys.stderr,
                )
    return rows


def measure_cold(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Cold JIT per form set: one subprocess per (case, degree) with an empty cache."""
    jit = args.jit or ("one" if args.quick else "p2")
    todo = {
        "none": [],
        "one": [(args.cases[0], 2)],
        "p2": [(c, 2) for c in args.cases],
        "all": [(c, d) for c in args.cases for d in args.degrees],
    }[jit]
    rows = []
    for case, degree in todo:
        with cold_cache_env() as env:
            cmd = [sys.executable, __file__, "--cold-worker", case, str(degree)]
            rows.append(run_json(cmd, env=env))
        print(f"  cold JIT {case} P{degree}: {rows[-1]['compile']:.1f} s", file=sys.stderr)
    return rows


def peer_points(args: argparse.Namespace, refs: dict[str, Any]) -> tuple[list[dict[str, Any]], str]:
    """Points of the other codes (``benchmarks/peers/run.py``), errors against our references."""
    if not args.peers:
        return [], ""
    try:
        from peers.run import peer_results  # type: ignore[import-not-found]
    except ImportError as e:
        return [], f"peers skipped: benchmarks/peers/run.py not importable ({e})"
    points = []
    for case in CASES:
        if case not in args.cases:
            continue
        counts = CASES[case].quick[1] if args.quick else CASES[case].elements[1]
        for p in peer_results(case, list(counts)):
            p = dict(p, case=case)
            tip = p.get("tip")
            if tip is not None and len(tip) == 2:  # a planar model
                tip = [*tip, 0.0]
            p["peer_error"] = p.get("error")
            mine = _error(tip, refs[case]["tip"], CASES[case].length)
            p["error"] = mine if math.isfinite(mine) else float(p.get("error") or math.nan)
            # like ours: set-up (model building, assembly) + solve
            p["time"] = float(p["time_s"]) + float(p.get("setup_s") or 0.0)
            points.append(p)
    if not points:
        return [], "peers: no points (their environments are missing? `make peers`; see stderr)"
    return points, ""


def tables(
    rows: list[dict[str, Any]],
    cold: list[dict[str, Any]],
    peers: list[dict[str, Any]],
    refs: dict[str, Any],
    args: argparse.Namespace,
) -> str:
    """The markdown report."""
    out = []
    for case in args.cases:
        mine = [r for r in rows if r["case"] == case]
        if not mine:
            continue
        out.append(f"\n### {CASES[case].title}\n")
        ref = refs[case]
        out.append(
            f"Reference: {ref['method']} (estimated error {ref['estimated_error']:.1e} L). "
            f"Solved as: {', '.join(sorted({r.get('formulation', '3D') for r in mine}))}; "
            f"load steps: {', '.join(str(n) for n in sorted({r['steps'] for r in mine}))}.\n"
        )
        table = []
        for r in mine:
            ev = r["events"]
            its = max(ev["SNESJacobianEval"]["count"], 1)
            per = {k: 1e3 * ev[k]["time"] / its for k in ev}
            table.append(
                [
                    r["degree"], r["elements"], r["unknowns"],
                    f"{r['iterations']}" + (f" (+{r['failed']})" if r["failed"] else ""),
                    f"{r['setup']:.3f}", f"{r['solve']:.3f}",
                    f"{1e3 * r['solve'] / its:.2f}",
                    f"{per['SNESFunctionEval']:.2f}", f"{per['SNESJacobianEval']:.2f}",
                    f"{per['PCSetUp']:.2f}", f"{per['KSPSolve']:.2f}",
                    f"{r['rss_peak']:.0f}", f"{r['rss_peak'] - r['rss_start']:.1f}",
                    _fmt(r["error"], ".2e"),
                ]
            )  # fmt: skip
        for p in peers:
            if p["case"] == case:
                table.append(
                    [
                        p["solver"],
                        p["elements"],
                        "",
                        p.get("iterations", ""),
                        _fmt(p.get("setup_s", math.nan), ".3f"),
                        _fmt(p["time_s"], ".3f"),
                    ]
                    + [""] * 7
                    + [_fmt(p["error"], ".2e")]
                )
        out.append(
            markdown_table(
                [
                    "degree",
                    "elements",
                    "unknowns",
                    "Newton its",
                    "set-up s",
                    "solve s",
                    "ms/it",
                    "residual ms/it",
                    "Jacobian ms/it",
                    "LU factor ms/it",
                    "LU solve ms/it",
                    "peak MB",
                    "+MB",
                    "error / L",
                ],
                table,
            )  # fmt: skip
        )
        out.append("\n" + equal_error_table(case, mine, peers))
        if all("solve_first" in r for r in mine):
            out.append("\n" + equal_error_table(case, mine, peers, first=True))
    if cold:
        out.append("\n### Cold JIT (empty cache), per form set\n")
        warm = {(r["case"], r["degree"]): r["compile"] for r in rows}
        out.append(
            markdown_table(
                ["case", "degree", "cold compile s", "warm compile s"],
                [
                    [
                        c["case"],
                        c["degree"],
                        f"{c['compile']:.1f}",
                        _fmt(warm.get((c["case"], c["degree"]), math.nan), ".3f"),
                    ]
                    for c in cold
                ],
            )  # fmt: skip
        )
    return "\n".join(out)


def equal_error_table(
    case: str, mine: list[dict[str, Any]], peers: list[dict[str, Any]], first: bool = False
) -> str:
    """Time to reach each target error (``interpolate_time``), per degree and peer.

    Ours: the best set-up and solve of the runs (the later runs' set-ups from the first's
    recipe, ``fenicsbeam.recipe``), or with ``first`` the first run's (the process's first:
    its set-up loads the modules and goes through UFL, its solve is the first); the peers'
    best either way.
    """
    curves: dict[str, tuple[list[float], list[float]]] = {}
    for r in mine:
        t, e = curves.setdefault(f"P{r['degree']}", ([], []))
        t.append(r["setup_first"] + r["solve_first"] if first else r["setup"] + r["solve"])
        e.append(r["error"])
    ours = list(curves)
    for p in sorted(peers, key=lambda p: p["elements"]):
        if p["case"] == case:
            t, e = curves.setdefault(p["solver"], ([], []))
            t.append(p["time"])
            e.append(p["error"])
    others = [k for k in curves if k not in ours]
    headers = ["error / L", *(f"{k} s" for k in curves), "best of ours"]
    headers += [f"{k} / best" for k in others]
    table = []
    for target in TARGETS:
        times = {k: interpolate_time(*curves[k], target) for k in curves}
        finite = {k: times[k] for k in ours if math.isfinite(times[k])}
        best = min(finite, key=finite.__getitem__) if finite else None
        row = [f"{target:.0e}", *(_fmt(times[k], ".3g") for k in curves), best or "—"]
        row += [_fmt(times[k] / finite[best], ".3g") if best else "—" for k in others]
        table.append(row)
    which = (
        "our first run in its process: the modules loaded, first uses, the set-up through UFL"
        if first
        else "our best run: the set-up from the first run's recipe"
    )
    return (
        f"Time (warm set-up + solve, s; {which}) to reach each error (the least time of a run "
        "at or below it, or interpolated in log-log between two runs that bracket it):\n\n"
        + markdown_table(headers, table)
    )


def plot(rows: list[dict[str, Any]], peers: list[dict[str, Any]], cases: list[str]) -> Path:
    """Error against time, one panel per case, a line per degree and per peer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    ncol = 2 if len(cases) > 1 else 1
    nrow = math.ceil(len(cases) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.5 * ncol, 4.2 * nrow), squeeze=False)
    for ax, case in zip(axes.flat, cases, strict=False):
        for degree, marker in ((1, "o"), (2, "s"), (3, "^")):
            pts = [  # in order of refinement
                (r["setup"] + r["solve"], r["error"])
                for r in sorted(rows, key=lambda r: r["elements"])
                if r["case"] == case and r["degree"] == degree and math.isfinite(r["error"])
            ]
            if pts:
                ax.loglog(*zip(*pts, strict=True), marker=marker, label=f"fenicsbeam P{degree}")
        for name in sorted({p["solver"] for p in peers if p["case"] == case}):
            pts = [
                (p["time"], p["error"])
                for p in sorted(peers, key=lambda p: p["elements"])
                if p["case"] == case and p["solver"] == name and math.isfinite(p["error"])
            ]
            if pts:
                ax.loglog(*zip(*pts, strict=True), "--", marker="x", label=name)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(CASES[case].title)
        ax.set_xlabel("warm set-up + solve (s)")
        ax.set_ylabel("tip error / L")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(cases) :]:
        ax.set_visible(False)
    fig.tight_layout()
    OUTPUT.mkdir(parents=True, exist_ok=True)
    path = OUTPUT / "work_precision.png"
    fig.savefig(path, dpi=120)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three counts per degree (~1 min)")
    parser.add_argument("--peers", action="store_true", help="add benchmarks/peers (if present)")
    parser.add_argument(
        "--jit", choices=("all", "p2", "one", "none"),
        help="cold-JIT timings of: every (case, degree), each case at P2 (the default), the "
        "first case at P2 (the default with --quick), none",
    )  # fmt: skip
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs (3)")
    parser.add_argument("--cases", default=",".join(CASES), help="comma-separated subset")
    parser.add_argument("--degrees", default="1,2,3", help="comma-separated subset")
    parser.add_argument("--reference", action="store_true", help="recompute the references")
    parser.add_argument("--worker", nargs=3, metavar=("CASE", "DEGREE", "ELEMENTS"),
                        help=argparse.SUPPRESS)  # fmt: skip
    parser.add_argument("--cold-worker", nargs=2, metavar=("CASE", "DEGREE"),
                        help=argparse.SUPPRESS)  # fmt: skip
    args = parser.parse_args(argv)
    if args.worker:
        case, degree, elements = args.worker
        print(json.dumps(worker(case, int(degree), int(elements), args.repeat)))
        return
    if args.cold_worker:
        print(json.dumps(cold_worker(args.cold_worker[0], int(args.cold_worker[1]))))
        return
    if args.reference:
        print(json.dumps(make_references()))
        return
    args.cases = args.cases.split(",")
    args.degrees = [int(d) for d in args.degrees.split(",")]
    for case in args.cases:
        if case not in CASES:
            parser.error(f"unknown case {case!r}: expected one of {', '.join(CASES)}")
    t0 = time.perf_counter()
    refs = references()
    peers, note = peer_points(args, refs)
    rows = measure(args, refs)
    cold = measure_cold(args)
    report = tables(rows, cold, peers, refs, args)
    path = plot(rows, peers, args.cases)
    OUTPUT.mkdir(parents=True, exist_ok=True)
    raw = {"machine": machine(), "rows": rows, "cold": cold, "peers": peers}
    (OUTPUT / "work_precision.json").write_text(json.dumps(raw, indent=1) + "\n")
    command = " ".join([".venv/bin/python", "benchmarks/bench_work_precision.py", *sys.argv[1:]])
    text = [
        f"## Work-precision ({machine()})\n",
        f"`{command}`: best of {args.repeat} runs per configuration, each configuration in its "
        f"own process; total {time.perf_counter() - t0:.0f} s; {load_average()}.",
    ]
    if note:
        text.append(f"\n{note}")
    text.append(report)
    text.append(
        f"\nPlot: {path.relative_to(ROOT)}; raw numbers: output/benchmarks/work_precision.json"
    )
    (OUTPUT / "work_precision.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))


if __name__ == "__main__":
    main()
