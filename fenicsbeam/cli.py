"""The ``fenicsbeam`` command: solve, check or plot a scene, or run a demo.

``fenicsbeam solve SCENE.toml`` solves, ``fenicsbeam check SCENE.toml`` only validates,
``fenicsbeam plot RESULT.json`` draws a saved result, ``fenicsbeam demo NAME`` runs a demo.
``fenicsbeam COMMAND --help`` explains each.
"""

from __future__ import annotations

import argparse
import os
import runpy
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fenicsbeam.scene import Scene, SceneError, load_scene

__all__ = ["demo_folders", "demos", "main", "parser", "scene_line", "unknown_count"]

_SUFFIX = {"vtx": "bp", "xdmf": "xdmf"}  # field formats (as fenicsbeam.output.FORMATS)

_DESCRIPTION = """\
Static equilibrium of chains of geometrically exact 3D beams and joints (FEniCSx).

  fenicsbeam solve SCENE.toml [...] [--output DIR] [--fields [xdmf|vtx]] [--plot]
  fenicsbeam check SCENE.toml [...]  validate only
  fenicsbeam plot RESULT.json        pictures of a saved result
  fenicsbeam demo [NAME]             run (or list) the demos

'fenicsbeam COMMAND --help' explains each."""

_SOLVE_EPILOG = """\
outputs (nothing is written that was not asked for):
  --output DIR    summary.json in DIR, rewritten after every converged load step
                  (atomically); field files and pictures also go to DIR
  --json FILE     the summary to FILE instead (also written as the solve goes)
  --fields [xdmf] fields.xdmf + fields.bin (XDMF, raw binary data; any ParaView):
                  displacement, directors d1 d2 d3, strains Gamma K, internal force n and
                  moment m, arc length s, beam index; one time step per load step,
                  time = load factor
  --fields vtx    fields.bp, the same as ADIOS2 VTX (parallel writes; a ParaView with
                  ADIOS2, e.g. paraview.org's binaries)
  --plot          chain.png (deformed chain, reference in grey) and load_displacement.png
Without --output, field files and pictures go to the current directory.

Several scene files are solved in turn, and with several, each one's files go to
DIR/<scene>/ (./<scene>/ without --output). A scene that is a case of the last problem
(the same structure, other loads, sections, springs or end stops) is solved on it: no new
set-up, the answers of a separate run (from the reference configuration, or with
--continuation from the last scene's equilibrium).

A progress line per converged load step (load factor, Newton iterations, residual) goes to
standard error; --quiet silences everything but errors. Runs under mpiexec -n N.

exit codes: 0 converged; 1 not converged (the summary says at which load factor and why,
and holds every converged step); 2 bad scene or options (one line naming the key at fault);
130 interrupted (the files hold the steps converged so far). With several scenes, the
largest over them (every file is checked before anything is solved)."""

_CHECK_EPILOG = """\
Parses and validates the scene (keys, values, joint graph, supports, geometry and mesh
files) without building any mesh, and prints one line: beams, joints by kind, supports,
loads, degree, load steps and the number of unknowns.

Several files: one line each, every bad one reported.

exit codes: 0 valid; 2 not (one line 'error: FILE:LINE: ...' naming the key at fault)."""

_PLOT_EPILOG = """\
Draws chain.png (the deformed chain at the last converged step, reference in grey, a 3D
view and a plan view) and load_displacement.png (load factor against the displacement of
each beam's end, each joint's angle and, for prismatic and cylindrical joints, slide)
from a summary written by 'fenicsbeam solve --output DIR' or '--json FILE'.

exit codes: 0 drawn; 2 unreadable summary or unknown --points name."""

_DEMO_EPILOG = """\
Runs demos/demo_NAME.py (a literate script that asserts its own result) in the current
directory; the demos write their pictures to ./output. Demos are looked up in the source
tree and in $FENICSBEAM_HOME/demos. Without NAME, lists them. Under mpiexec -n N every rank
runs the demo.

exit codes: the demo's (0: it ran and its checks passed; 1: it failed); 2 unknown NAME."""


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def unknown_count(scene: Scene) -> int:
    """Unknowns of the discretised scene.

    Per node of each beam (``elements * degree + 1`` nodes; beams do not share nodes): the
    displacement (3), the rotation quaternion (4) and its gauge multiplier (1); per joint six
    multipliers.
    """
    degree = scene.solver.degree
    nodes = sum(b.elements * degree + 1 for b in scene.beams)
    return 8 * nodes + 6 * len(scene.joints)


def scene_line(scene: Scene) -> str:
    """One line describing a valid scene: counts of each part and of the unknowns."""

    def count(n: int, word: str) -> str:
        return f"{n} {word}{'' if n == 1 else 's'}"

    kinds: dict[str, int] = {}
    for j in scene.joints:
        kinds[j.kind] = kinds.get(j.kind, 0) + 1
    joints = count(len(scene.joints), "joint")
    if kinds:
        joints += " (" + ", ".join(f"{n} {k}" for k, n in kinds.items()) + ")"
    return (
        f"{scene.source}: {count(len(scene.beams), 'beam')}, {joints}, "
        f"{count(len(scene.supports), 'support')}, {count(len(scene.loads), 'load')}; "
        f"degree {scene.solver.degree}, {count(scene.solver.steps, 'load step')}, "
        f"{unknown_count(scene)} unknowns"
    )


def _check(args: argparse.Namespace) -> int:
    code = 0
    for path in args.scene:  # every file, each bad one with its line
        try:
            scene = load_scene(path)
        except SceneError as e:
            code = _error(str(e))
            continue
        print(scene_line(scene))
    return code


def _environment() -> str | None:
    """What is wrong with fenicsbeam's environment variables, ``None`` if nothing.

    ``FENICSBEAM_THREADS``, ``FENICSBEAM_JIT_PROCESSES``, ``FENICSBEAM_RECIPES``: each rank
    reads its own (not collective), as the solver would later.
    """
    from fenicsbeam import clib, jit, recipe

    for read in (clib.thread_count, jit.generators, recipe.mode):
        try:
            read()
        except ValueError as e:
            return str(e)
    return None


def _solve(args: argparse.Namespace) -> int:
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    scenes = []
    try:
        for path in args.scene:  # every scene checked before anything is solved
            scenes.append(load_scene(path, comm=comm))
    except SceneError as e:
        return _error(str(e)) if comm.rank == 0 else 2
    if (bad := _environment()) is not None:
        return _error(bad) if comm.rank == 0 else 2

    from fenicsbeam.output import field_formats

    if args.fields is not None and args.fields not in field_formats():
        return _error(f"--fields {args.fields}: this DOLFINx has no ADIOS2; use --fields xdmf")
    several = len(scenes) > 1
    stems = [Path(path).stem for path in args.scene]
    message = ""
    if several and args.json is not None:
        message = "--json FILE takes one scene; with several, --output DIR writes "
        message += "DIR/<scene>/summary.json"
    elif len(set(stems)) < len(stems):
        twice = ", ".join(sorted({stem for stem in stems if stems.count(stem) > 1}))
        message = f"scene files named alike ({twice}): their outputs would collide; rename one"
    if message:
        return _error(message) if comm.rank == 0 else 2
    base = args.output if args.output is not None else Path()
    solver: Any = None
    worst = 0
    for path, stem, scene in zip(args.scene, stems, scenes, strict=True):
        folder = base / stem if several else base
        code, solver = _solve_one(args, comm, scene, path if several else None, folder, solver)
        if code == 130:
            return code
        worst = max(worst, code)
    return worst


def _solve_one(
    args: argparse.Namespace, comm: Any, scene: Scene, name: Path | None, folder: Path,
    solver: Any,
) -> tuple[int, Any]:  # fmt: skip
    """Solve one scene of ``fenicsbeam solve``: a case of ``solver``'s problem if it is one.

    ``name``: the scene file when there are several (a header line, outputs in ``folder``).
    Returns the exit code and the solver of the scene's problem.
    """
    json_path = args.json
    if json_path is None and args.output is not None:
        json_path = folder / "summary.json"
    if comm.rank == 0 and (args.output is not None or args.fields is not None or args.plot):
        folder.mkdir(parents=True, exist_ok=True)
    comm.barrier()

    from fenicsbeam.results import Recorder, summary
    from fenicsbeam.solver import LoadStep, set_up

    interrupt = _Interrupt(comm)

    def progress(step: LoadStep) -> None:
        if comm.rank == 0 and not args.quiet:
            print(
                f"load {step.load_factor:9.4f}: {step.iterations:3d} Newton iterations, "
                f"residual {step.residual:.2e}",
                file=sys.stderr,
                flush=True,
            )
        interrupt.check()  # after the step is written

    recorder: Recorder | None = None
    if json_path is not None or args.fields is not None or args.plot:
        recorder = Recorder(
            json_path=json_path,
            fields=args.fields,
            fields_path=None if args.fields is None else folder / f"fields.{_SUFFIX[args.fields]}",
            on_step=progress,
        )
    on_step = progress if recorder is None else recorder.on_step
    case_of = None
    if solver is not None:
        try:
            solver.problem.check_case(scene)  # (pure data: the same on every rank)
            case_of = solver.problem.scene.source
        except SceneError:
            pass
    if name is not None and comm.rank == 0 and not args.quiet:
        how = f"a case of {case_of}'s problem (nothing set up again)" if case_of else "set up"
        print(f"== {name}: {how}", flush=True)
    try:
        with interrupt:
            if case_of is not None:
                if recorder is not None:
                    recorder.attach(solver.problem)
                start = "current" if args.continuation else "reference"
                report = solver.resolve(
                    scene, start=start, on_step=on_step, step_states=recorder is not None
                )
            else:
                solver = set_up(scene, comm, extend=None if recorder is None else recorder.attach)
                report = solver.solve(on_step, step_states=recorder is not None)
    except SceneError as e:
        return (_error(str(e)) if comm.rank == 0 else 2), None
    except (KeyboardInterrupt, _Stop) as stop:
        if recorder is not None and isinstance(stop, _Stop):  # every rank is here
            recorder.close()
        if comm.rank == 0:
            if recorder is not None:
                last = recorder.history[-1]["load_factor"] if recorder.history else 0.0
                recorder.interrupted(f"interrupted: last converged load factor {last:.6g}")
            print("error: interrupted", file=sys.stderr)
        return 130, None
    problem = solver.problem
    if recorder is not None:
        result = recorder.finish(problem, report)
    else:
        result = summary(problem, report)
    if comm.rank == 0:
        if args.plot:
            from fenicsbeam.io import plot_summary

            plot_summary(result, folder)
        if not args.quiet:
            for beam, b in result["beams"].items():
                print(f"{beam}: end at {' '.join(f'{x:.10g}' for x in b['end'])}")
            print(
                f"{'converged' if report.converged else 'NOT converged'}: "
                f"{len(report.steps)} load steps, {report.newton_iterations} Newton iterations, "
                f"{sum(report.timings.values()):.2f} s"
            )
        if not report.converged:
            print(f"error: {report.message}", file=sys.stderr)
    return (0 if report.converged else 1), solver


class _Stop(Exception):
    """Raised between load steps after an interrupt."""


class _Interrupt:
    """Ctrl-C stops a solve after the current load step, once it is written.

    A KeyboardInterrupt raised inside a PETSc callback would be taken for a failed Newton
    solve, so the first SIGINT only sets a flag, which :meth:`check` reads between steps (on
    every rank at once); a second one interrupts at once.
    """

    def __init__(self, comm: Any):
        self.comm = comm
        self.asked = False
        self.previous: Any = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.asked:
            raise KeyboardInterrupt
        self.asked = True
        if self.comm.rank == 0:
            print(
                "interrupt: stopping after this load step (Ctrl-C again: at once)",
                file=sys.stderr,
                flush=True,
            )

    def check(self) -> None:
        """Raise :class:`_Stop` on every rank if any rank was interrupted (collective)."""
        from mpi4py import MPI

        if self.comm.allreduce(self.asked, op=MPI.LOR):
            raise _Stop

    def __enter__(self) -> _Interrupt:
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


def _plot(args: argparse.Namespace) -> int:
    import json

    try:
        result = json.loads(Path(args.result).read_text())
    except (OSError, ValueError) as e:
        return _error(f"{args.result}: cannot read the summary: {e}")
    from fenicsbeam.io import plot_summary

    points = None if args.points is None else [p for p in args.points.split(",") if p]
    folder = args.output if args.output is not None else Path(args.result).parent
    try:
        files = plot_summary(result, folder, points=points, title=args.title)
    except (ValueError, KeyError) as e:
        return _error(f"{args.result}: {e}")
    for f in files:
        print(f)
    return 0


def demo_folders() -> list[Path]:
    """Where demos are looked up: the source tree's ``demos``, then ``$FENICSBEAM_HOME/demos``."""
    import fenicsbeam

    folders = [Path(fenicsbeam.__file__).resolve().parents[1] / "demos"]
    home = os.environ.get("FENICSBEAM_HOME")
    if home:
        folders.append(Path(home) / "demos")
    return [f for f in folders if f.is_dir()]


def demos() -> dict[str, Path]:
    """Demo name -> script (``demo_NAME.py``), the first folder's first."""
    found: dict[str, Path] = {}
    for folder in demo_folders():
        for script in sorted(folder.glob("demo_*.py")):
            found.setdefault(script.stem.removeprefix("demo_"), script)
    return found


def _demo(args: argparse.Namespace) -> int:
    available = demos()
    width = max((len(name) for name in available), default=0)
    listing = "\n".join(f"  {name:{width}s}  {path}" for name, path in available.items())
    if args.name is None:
        print(f"demos:\n{listing}" if available else "no demos found")
        return 0
    script = available.get(args.name)
    if script is None:
        names = ", ".join(available) or "none found"
        return _error(f"no demo named {args.name!r} (demos: {names})")
    sys.argv = [str(script)]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return 0


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``fenicsbeam`` and its subcommands."""
    top = argparse.ArgumentParser(
        prog="fenicsbeam",
        description=_DESCRIPTION,
        epilog="exit codes: 0 success; 1 a solve that did not converge, or a failed demo;\n"
        "2 bad input (one line 'error: ...'); 130 interrupted.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    raw = argparse.RawDescriptionHelpFormatter

    solve = sub.add_parser(
        "solve", help="solve a scene, write its summary and fields", epilog=_SOLVE_EPILOG,
        description="Solve a scene file: load stepping with Newton on the exact Jacobian.",
        formatter_class=raw,
    )  # fmt: skip
    solve.add_argument(
        "scene", type=Path, nargs="+",
        help="scene file (TOML); several: each solved in turn, a case of the last problem "
        "(other loads or stiffnesses) on that problem, without a new set-up",
    )  # fmt: skip
    solve.add_argument(
        "--continuation", action="store_true",
        help="solve each case from the last scene's equilibrium (loads moving linearly to "
        "the case's) instead of from the reference configuration",
    )  # fmt: skip
    solve.add_argument("--output", type=Path, metavar="DIR", help="put every file written here")
    solve.add_argument("--json", type=Path, metavar="FILE", help="write the summary here")
    solve.add_argument(
        "--fields", nargs="?", const="xdmf", choices=sorted(_SUFFIX),
        help="write fields for ParaView, as xdmf (the default) or vtx",
    )  # fmt: skip
    solve.add_argument("--plot", action="store_true", help="draw the PNG pictures")
    solve.add_argument("--quiet", action="store_true", help="print nothing but errors")
    solve.set_defaults(run=_solve)

    check = sub.add_parser(
        "check", help="validate a scene without solving", epilog=_CHECK_EPILOG,
        description="Validate a scene file.", formatter_class=raw,
    )  # fmt: skip
    check.add_argument("scene", type=Path, nargs="+", help="scene file (TOML); several: each")
    check.set_defaults(run=_check)

    plot = sub.add_parser(
        "plot", help="draw the pictures of a saved summary", epilog=_PLOT_EPILOG,
        description="Draw the pictures of a saved result.", formatter_class=raw,
    )  # fmt: skip
    plot.add_argument("result", type=Path, help="summary JSON of 'fenicsbeam solve'")
    plot.add_argument(
        "--output", type=Path, metavar="DIR", help="where the PNGs go (default: beside RESULT)"
    )
    plot.add_argument(
        "--points", metavar="NAMES",
        help="comma-separated beams and joints of the load-displacement curves "
        "(default: all, at most 12 of each: then the free tips and the joints that moved most)",
    )  # fmt: skip
    plot.add_argument("--title", help="title of the pictures (default: scene and load factor)")
    plot.set_defaults(run=_plot)

    demo = sub.add_parser(
        "demo", help="run a demo (list them without NAME)", epilog=_DEMO_EPILOG,
        description="Run one of the demos.", formatter_class=raw,
    )  # fmt: skip
    demo.add_argument("name", nargs="?", help="demo name, e.g. report_chain")
    demo.set_defaults(run=_demo)
    return top


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fenicsbeam`` command; returns the exit code."""
    args = parser().parse_args(argv)
    return int(args.run(args))


if __name__ == "__main__":
    sys.exit(main())
