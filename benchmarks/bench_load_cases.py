"""Sweeps: a new problem per case against ``Solver.resolve`` on one problem.

Run (warm JIT cache; about 1 min on a 2-core machine)::

    .venv/bin/python benchmarks/bench_load_cases.py [SCENE.toml ...] [--cases 10] [--repeat 3]
        [--vary loads|stiffness]

For each scene (by default the bend, the report's chain, the three-link arm and the planar
long chain of ``meshes/``), in its own process, K cases (``--cases`` K): the loads scaled
by k / K for k = 1..K, or with ``--vary stiffness`` every section and spring stiffness
scaled by 2 - k / K (a parameter study, from twice as stiff to the scene's), solved three
ways:

- **fresh**: ``solve(case)`` for each case, a new problem (set-up and solve) each time;
- **resolve**: one problem, ``solver.resolve(case)`` from the reference configuration in
  the scene's load steps (a fresh solve's answer to round-off);
- **continuation**: one problem, ``solver.resolve(case, start="current")`` from the last
  case's equilibrium, in one load step per case (cut automatically when Newton fails).

Best of ``--repeat`` sweeps; the one-off set-up of the reused problem is its own column.
The last column is the largest tip difference from the fresh solves, over the length of
the tip's position vector. A markdown table goes to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import load_average, machine, markdown_table, run_json  # noqa: E402

SCENES = ("bend45", "report_chain", "three_link_arm", "long_chain")


def run(path: str, cases: int, repeat: int, vary: str) -> dict[str, Any]:
    """The three sweeps of the scene at ``path`` (serial), best of ``repeat``."""
    import numpy as np

    import fenicsbeam
    from fenicsbeam.scene import scaled
    from fenicsbeam.solver import Solver, discretise, solve

    scene = fenicsbeam.load_scene(Path(path))
    if vary == "loads":
        sweep = [scaled(scene, loads=k / cases) for k in range(1, cases + 1)]
        unloaded = scaled(scene, loads=0.0)
    else:
        factors = [2 - k / cases for k in range(1, cases + 1)]
        sweep = [scaled(scene, sections=f, springs=f) for f in factors]
        unloaded = scaled(scene, loads=0.0, sections=2.0, springs=2.0)
    one_step = [
        dataclasses.replace(c, solver=dataclasses.replace(c.solver, steps=1)) for c in sweep
    ]
    load = scene.loads[0]

    def tip(problem: Any) -> Any:
        return problem.end_state(load.beam, load.at)[0]

    solve(sweep[-1])  # JIT and imports warm
    best: dict[str, float] = {}
    its: dict[str, int] = {}
    error = {"resolve": 0.0, "continuation": 0.0}
    for _ in range(repeat):
        t0 = time.perf_counter()
        fresh = []
        total = 0
        for case in sweep:
            problem, report = solve(case)
            assert report.converged, report.message
            fresh.append(tip(problem))
            total += report.newton_iterations
        times = {"fresh": time.perf_counter() - t0}
        its["fresh"] = total

        t0 = time.perf_counter()
        solver = Solver(discretise(scene))
        times["setup"] = time.perf_counter() - t0
        for mode, start, cases_ in (
            ("resolve", "reference", sweep),
            ("continuation", "current", one_step),
        ):
            if mode == "continuation":  # from the unloaded state, as the first sweep
                solver.resolve(unloaded)
            t0 = time.perf_counter()
            total = 0
            tips = []
            for case in cases_:
                report = solver.resolve(case, start=start)
                assert report.converged, report.message
                total += report.newton_iterations + report.failed_iterations
                tips.append(tip(solver.problem))
            times[mode] = time.perf_counter() - t0
            its[mode] = total
            for ours, theirs in zip(tips, fresh, strict=True):
                difference = float(np.linalg.norm(ours - theirs) / np.linalg.norm(theirs))
                error[mode] = max(error[mode], difference)
        for key, value in times.items():
            best[key] = min(best.get(key, float("inf")), value)
    return {
        "times": best,
        "iterations": its,
        "errors": error,
        "problem": type(solver.problem).__name__,
        "steps": scene.solver.steps,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", help="scene files (the four of SCENES)")
    parser.add_argument("--cases", type=int, default=10, help="load cases per sweep (10)")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many sweeps (3)")
    parser.add_argument(
        "--vary", choices=("loads", "stiffness"), default="loads", help="what the cases change"
    )
    parser.add_argument("--worker", metavar="SCENE", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        import json

        print(json.dumps(run(args.worker, args.cases, args.repeat, args.vary)))
        return
    scenes = args.scenes or [f"meshes/{name}.toml" for name in SCENES]
    t0 = time.perf_counter()
    rows = []
    for path in scenes:
        cmd = [sys.executable, __file__, "--worker", path]
        cmd += ["--cases", str(args.cases), "--repeat", str(args.repeat), "--vary", args.vary]
        r = run_json(cmd, timeout=1800)
        t, n = r["times"], r["iterations"]
        ms = {key: 1e3 * value / args.cases for key, value in t.items()}
        print(f"  {path}: {ms['fresh']:.1f} -> {ms['continuation']:.1f} ms", file=sys.stderr)
        rows.append(
            [
                Path(path).stem, r["problem"], f"{ms['fresh']:.1f} ({n['fresh']})",
                f"{1e3 * t['setup']:.1f}", f"{ms['resolve']:.1f} ({n['resolve']})",
                f"{ms['continuation']:.1f} ({n['continuation']})",
                f"{t['fresh'] / t['continuation']:.1f}",
                f"{r['errors']['resolve']:.0e} / {r['errors']['continuation']:.0e}",
            ]
        )  # fmt: skip
    command = " ".join([".venv/bin/python", "benchmarks/bench_load_cases.py", *sys.argv[1:]])
    headers = [
        "scene", "problem", "fresh: ms per case (Newton its)", "reused problem's set-up ms",
        "resolve: ms per case (its)", "continuation: ms per case (its)",
        "fresh / continuation", "tip difference: resolve / continuation",
    ]  # fmt: skip
    what = (
        f"its loads times k / {args.cases}"
        if args.vary == "loads"
        else f"its stiffnesses times 2 - k / {args.cases}"
    )
    print(
        f"## Sweeps ({machine()})\n\n`{command}`: {args.cases} cases per scene "
        f"({what}), best of {args.repeat} sweeps, each scene in its "
        f"own process; total {time.perf_counter() - t0:.0f} s; {load_average()}. Newton "
        "iterations summed over the sweep (with continuation's failed ones).\n"
    )
    print(markdown_table(headers, rows))


if __name__ == "__main__":
    main()
