"""The command line: ``fenicsbeam solve SCENE.toml [--json OUT.json]``."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from fenicsbeam.scene import SceneError, load_scene

__all__ = ["main"]


def _solve(args: argparse.Namespace) -> int:
    try:
        scene = load_scene(args.scene)
    except SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    from mpi4py import MPI

    from fenicsbeam.results import summary
    from fenicsbeam.solver import LoadStep, solve

    comm = MPI.COMM_WORLD

    def progress(step: LoadStep) -> None:
        if comm.rank == 0 and not args.quiet:
            print(
                f"load {step.load_factor:9.4f}: {step.iterations:3d} Newton iterations, "
                f"residual {step.residual:.2e}",
                file=sys.stderr,
                flush=True,
            )

    try:
        problem, report = solve(scene, comm, on_step=progress)
    except SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    result = summary(problem, report)
    if comm.rank == 0:
        text = json.dumps(result, indent=2)
        if args.json is not None:
            Path(args.json).write_text(text + "\n")
        if not args.quiet:
            for name, b in result["beams"].items():
                print(f"{name}: end at {' '.join(f'{x:.10g}' for x in b['end'])}")
            print(
                f"{'converged' if report.converged else 'NOT converged'}: "
                f"{len(report.steps)} load steps, {report.newton_iterations} Newton iterations, "
                f"{sum(report.timings.values()):.2f} s"
            )
        if not report.converged:
            print(f"error: {report.message}", file=sys.stderr)
    return 0 if report.converged else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fenicsbeam`` command."""
    parser = argparse.ArgumentParser(prog="fenicsbeam", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    solve = sub.add_parser("solve", help="solve a scene and summarise the result")
    solve.add_argument("scene", type=Path, help="scene file (TOML)")
    solve.add_argument("--json", type=Path, default=None, help="write the summary here")
    solve.add_argument("--quiet", action="store_true", help="print nothing but errors")
    args = parser.parse_args(argv)
    return _solve(args)


if __name__ == "__main__":
    sys.exit(main())
