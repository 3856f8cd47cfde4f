"""Numerical stability: Newton's work and the error under extreme stiffnesses, loads and turns.

Run (warm JIT cache; about 1 min, ``--quick`` a third of it)::

    .venv/bin/python benchmarks/bench_robustness.py [--quick]

Six sweeps, each scene solved as ``solve`` would (a planar scene by the planar "half-angle"
problem) and also in 3D (``formulation = "3d"``), in this one process, one after the other:

* **Slenderness and load.** A unit cantilever of rectangular section, L/h from 10 to 3e5
  (EA/EI = 12 (L/h)^2, GA = 5/12 EA), under a dead transverse tip force P L^2 / EI = 1, 10, 30;
  P3 x 16, 10 load steps. Error: |tip - reference| / L against the extensible, shearable
  Reissner rod by shooting (:func:`rod_tip`: continuation in the load, RK4 with Richardson
  extrapolation).
* **Hinge stiffness.** Two unit links (EI = 1, EA = 1e4, P2 x 4), the second on a revolute
  hinge of stiffness kappa = 0 to 1e12 EI / L (sine law), a transverse tip force EI / (2 L^2);
  5 load steps. Two errors: the hinge's moment against kappa sin(phi) (the law), and against
  the tip force's moment about the hinge (the statics of the second link), both over
  the force times L.
* **Hinge branches.** The same links under forces 0.1 to 10 EI / L^2 with hinges of 1e-4 to
  1 EI / L, chains of 3 and 5 links (hinges of 1e-3 to 1 EI / L), and chains of 1 and 2
  links on a pivot with a spring of the hinges' stiffness, both laws: how many
  end with every link along the force (the stable branch; a link against it, folded back,
  or wound a turn further with the linear law, is another equilibrium) and with the planar
  and 3D answers alike (1e-6).
* **Spherical joints.** Chains of 2 and 3 links on spherical joints with springs of 1e-3
  to 1 EI / L, forces of 0.1 to 10 EI / L^2 across the links, in and out of a plane (3D):
  how many end with every link along the force.
* **Slides.** Two links on a prismatic or cylindrical joint along them, an axial spring of
  1e-4 to 1e8 (force per length; EA of the links 1e4), a unit axial tip force: the slide
  against F / kappa, to its relative error.
* **Turns.** The roll-up of a unit cantilever by a dead end moment 2 pi k EI / L, k = 1, 4,
  16 turns (P3, 16 elements and 4 load steps per turn). Error: the distance of the tip from
  the clamp, where the closed circles end, over L.

Columns: whether the full load was reached, the load steps taken (more than asked when a
Newton solve failed and its step was halved), the Newton iterations (+ those of failed
attempts, the soft-hinge continuation's included), the wall time of set-up + solve, and the
errors. Tables (markdown) go to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests" / "verification"))
from common import load_average, machine, markdown_table  # noqa: E402
from peers.run import rod_end  # noqa: E402  (the Reissner rod's RK4 shooting)

FORMULATIONS = ("auto", "3d")


def _solve(scene: Any, formulation: str) -> tuple[Any, Any, float]:
    """Set up and solve ``scene`` with ``formulation``: (problem, report, seconds)."""
    from mpi4py import MPI

    from fenicsbeam.solver import set_up

    scene = dataclasses.replace(
        scene, solver=dataclasses.replace(scene.solver, formulation=formulation)
    )
    t0 = time.perf_counter()
    solver = set_up(scene, MPI.COMM_WORLD)
    report = solver.solve()
    return solver.problem, report, time.perf_counter() - t0


def _row(label: list[Any], scene: Any, report: Any, seconds: float, *errors: float) -> list[Any]:
    failed = f" (+{report.failed_iterations})" if report.failed_iterations else ""
    return [
        *label,
        "yes" if report.converged else f"no: {report.message}",
        f"{len(report.steps)} / {scene.solver.steps}",
        f"{report.newton_iterations}{failed}",
        f"{seconds:.3f}",
        *(f"{e:.1e}" for e in errors),
    ]


def _clamp_moment(alpha: float, EA: float, GA: float, steps: int, guess: float) -> float:
    """The clamp moment that leaves the rod's tip moment-free: the secant method from guess."""
    a, b = guess, guess * 1.01 + 1e-12
    stiffness = (1.0, EA, GA)
    fa, fb = rod_end(a, alpha, stiffness, steps)[2], rod_end(b, alpha, stiffness, steps)[2]
    for _ in range(50):
        if fb == fa or abs(b - a) <= 1e-15 * max(abs(b), 1.0):
            break
        a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
        fb = rod_end(b, alpha, stiffness, steps)[2]
    return b


def rod_tip(alpha: float, EA: float, GA: float, n: int = 1000) -> tuple[float, float]:
    """Tip (x, y) of the clamped unit Reissner rod under the dead tip force (0, alpha).

    Several equilibria exist at large loads (the rod may loop). The one the load path
    reaches is followed by continuation in the load (increments of at most a quarter of
    EI / L^2, coarse RK4, each root the secant method's start for the next, the first from
    the rigid rod's moment), then refined with RK4 on n and 2n steps, Richardson-extrapolated.
    """
    increments = max(20, math.ceil(4 * alpha))
    m0 = alpha / increments  # (the rigid rod's, at the first increment)
    for k in range(1, increments + 1):
        m0 = _clamp_moment(alpha * k / increments, EA, GA, 200, m0)
    tips = []
    for steps in (n, 2 * n):
        m0 = _clamp_moment(alpha, EA, GA, steps, m0)
        tips.append(rod_end(m0, alpha, (1.0, EA, GA), steps)[:2])
    x, y = ((16 * f - c) / 15 for f, c in zip(tips[1], tips[0], strict=True))
    return x, y


def slenderness(quick: bool) -> str:
    """The cantilever sweep's table."""
    from cases import cantilever, isotropic

    ratios = (10.0, 1e3, 3e5) if quick else (10.0, 1e2, 1e3, 1e4, 1e5, 3e5)
    loads = (1.0, 10.0, 30.0)
    rows = []
    for alpha in loads:
        for slender in ratios:
            EA = 12 * slender**2
            GA = EA * 5 / 12
            reference = rod_tip(alpha, EA, GA)
            scene = cantilever(
                elements=16, degree=3, section=isotropic(EI=1.0, EA=EA, GA=GA),
                force=(0.0, alpha, 0.0), steps=10,
            )  # fmt: skip
            for formulation in FORMULATIONS:
                problem, report, seconds = _solve(scene, formulation)
                tip = problem.end_state("beam", "end")[0]
                error = math.dist(tip[:2], reference) if report.converged else math.nan
                label = [f"{alpha:g}", f"{slender:g}", f"{EA:.1e}", formulation]
                rows.append(_row(label, scene, report, seconds, error))
    headers = ["PL²/EI", "L/h", "EA/EI", "formulation", "converged", "load steps", "Newton its",
               "time s", "tip error / L"]  # fmt: skip
    return markdown_table(headers, rows)


def hinge(quick: bool) -> str:
    """The hinge sweep's table."""
    import numpy as np
    from cases import isotropic, straight_chain

    kappas = (0.0, 1e-4, 1.0, 1e4, 1e12) if quick else (0.0, 1e-8, 1e-4, 1e-2, 1.0, 1e4, 1e8, 1e12)
    force = np.array([0.0, 0.5, 0.0])
    rows = []
    for kappa in kappas:
        scene = straight_chain(
            lengths=[1.0, 1.0], elements=4, section=isotropic(EI=1.0, EA=1e4),
            kinds=["revolute"], stiffness=kappa, force=tuple(force),
        )  # fmt: skip
        for formulation in FORMULATIONS:
            problem, report, seconds = _solve(scene, formulation)
            state = problem.joint_state("j0")
            tip = problem.end_state("b1", "end")[0]
            joint = problem.end_state("b1", "start")[0]
            scale = float(np.linalg.norm(force))  # the force times L = 1
            law = abs(state.moment[2] - kappa * math.sin(state.angle)) / scale
            statics = abs(state.moment[2] - float(np.cross(tip - joint, force)[2])) / scale
            label = [f"{kappa:g}", formulation, f"{math.degrees(state.angle):.2f}"]
            rows.append(_row(label, scene, report, seconds, law, statics))
    headers = ["κ L / EI", "formulation", "hinge angle °", "converged", "load steps",
               "Newton its", "time s", "moment − κ sin φ", "moment − statics"]  # fmt: skip
    return markdown_table(headers, rows)


def _branch(
    links: int, law: str, force: float, kappa: float, base: str = "clamp"
) -> tuple[bool, bool, int, float]:
    """One chain of ``links`` unit links, planar and 3D: (alike, every link along the force
    in both, Newton iterations with failed ones, seconds). ``base`` ``"pivot"``: the first
    link on a pivot with a spring of the hinges' stiffness (linear law) instead of clamped."""
    import numpy as np
    from cases import isotropic, straight_chain

    from fenicsbeam.scene import Support

    scene = straight_chain(
        lengths=[1.0] * links, elements=4, section=isotropic(EI=1.0, EA=1e4),
        kinds=["revolute"] * (links - 1), stiffness=kappa, law=law, force=(0.0, force, 0.0),
    )  # fmt: skip
    if base == "pivot":
        pivot = Support("b0", "start", "pivot", axis=(0.0, 0.0, 1.0), stiffness=kappa)
        scene = dataclasses.replace(scene, supports=(pivot,))
    tips, along, iterations, seconds = [], True, 0, 0.0
    for formulation in FORMULATIONS:
        problem, report, t = _solve(scene, formulation)
        seconds += t
        iterations += report.newton_iterations + report.failed_iterations
        tips.append(problem.end_state(f"b{links - 1}", "end")[0] if report.converged else None)
        for b in range(1, links):
            start = problem.end_state(f"b{b}", "start")[0]
            end = problem.end_state(f"b{b}", "end")[0]
            along = along and report.converged and bool(end[1] - start[1] > 0)
    alike = all(t is not None for t in tips) and float(np.linalg.norm(tips[0] - tips[1])) < 1e-6
    return alike, along, iterations, seconds


def branches(quick: bool) -> str:
    """The hinge-branch sweep's table: which equilibrium the formulations end on."""
    few = (1.0, 10.0) if quick else (0.1, 1.0, 10.0)
    sweeps = [  # (base, links, laws, forces, hinge stiffnesses)
        ("clamp", 2, ("sine", "linear"), (0.5, 10.0) if quick else (0.1, 0.5, 2.0, 10.0),
         (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 2e-2, 5e-2, 0.1, 0.3, 1.0)),
        ("clamp", 3, ("sine", "linear"), few, (1e-3, 1e-2, 0.1, 1.0)),
        ("clamp", 5, ("sine", "linear"), few, (1e-3, 1e-2, 0.1, 1.0)),
        ("pivot", 1, ("sine",), few, (1e-3, 1e-2, 0.1, 1.0)),
        ("pivot", 2, ("sine",), few, (1e-3, 1e-2, 0.1, 1.0)),
    ]  # fmt: skip
    rows = []
    for base, links, laws, forces, kappas in sweeps:
        for law in laws:
            for force in forces:
                runs = [_branch(links, law, force, kappa, base) for kappa in kappas]
                rows.append([
                    base, links, law if links > 1 else "—", f"{force:g}", len(runs),
                    sum(r[0] for r in runs), sum(r[1] for r in runs), sum(r[2] for r in runs),
                    f"{sum(r[3] for r in runs):.2f}",
                ])  # fmt: skip
    headers = ["base", "links", "hinge law", "F L² / EI", "stiffnesses", "planar = 3D",
               "every link along the force (both)", "Newton its (all)", "time s"]  # fmt: skip
    return markdown_table(headers, rows)


def spheres(quick: bool) -> str:
    """The spherical-joint sweep's table (3D): which equilibrium the chains end on."""
    import numpy as np
    from cases import isotropic, straight_chain

    rows = []
    for links in (2, 3):
        for direction in ((0.0, 1.0, 0.0), (0.0, 0.6, 0.8)):
            for force in (1.0, 10.0) if quick else (0.1, 1.0, 10.0):
                along, iterations, seconds, count = 0, 0, 0.0, 0
                for kappa in (1e-3, 1e-2, 0.1, 1.0):
                    scene = straight_chain(
                        lengths=[1.0] * links, elements=4, section=isotropic(EI=1.0, EA=1e4),
                        kinds=["spherical"] * (links - 1), axis=None, stiffness=kappa,
                        force=tuple(force * c for c in direction),
                    )  # fmt: skip
                    problem, report, t = _solve(scene, "3d")
                    count += 1
                    seconds += t
                    iterations += report.newton_iterations + report.failed_iterations
                    ok = report.converged
                    for b in range(1, links):
                        start = problem.end_state(f"b{b}", "start")[0]
                        end = problem.end_state(f"b{b}", "end")[0]
                        ok = ok and float(np.dot(end - start, direction)) > 0
                    along += ok
                rows.append([links, str(direction), f"{force:g}", count, along, iterations,
                             f"{seconds:.2f}"])  # fmt: skip
    headers = ["links", "force direction", "F L² / EI", "joint stiffnesses",
               "every link along the force", "Newton its (all)", "time s"]  # fmt: skip
    return markdown_table(headers, rows)


def slides(quick: bool) -> str:
    """The slide sweep's table: prismatic and cylindrical joints from soft to stiff."""
    from cases import isotropic, straight_chain

    kappas = (1e-4, 1.0, 1e8) if quick else (1e-4, 1e-3, 1e-2, 1.0, 1e4, 1e8)
    rows = []
    for kind in ("prismatic", "cylindrical"):
        for kappa in kappas:
            # the axial spring of either kind; a cylindrical joint's rotation has a unit spring
            options = {"axial_stiffness": kappa, "rotational_stiffness": 1.0}
            scene = straight_chain(
                lengths=[1.0, 1.0], elements=4, section=isotropic(EI=1.0, EA=1e4), kinds=[kind],
                axis=(1.0, 0.0, 0.0), stiffness=kappa, force=(1.0, 0.0, 0.0),
                **(options if kind == "cylindrical" else {}),
            )  # fmt: skip
            for formulation in FORMULATIONS:
                problem, report, seconds = _solve(scene, formulation)
                slide = problem.joint_state("j0").slide
                error = abs(slide - 1.0 / kappa) * kappa if report.converged else math.nan
                label = [kind, f"{kappa:g}", f"{1.0 / kappa:g}", formulation, f"{slide:.6g}"]
                rows.append(_row(label, scene, report, seconds, error))
    headers = ["joint", "κ_a (force / length)", "F / κ_a", "formulation", "slide", "converged",
               "load steps", "Newton its", "time s", "|slide − F/κ_a| κ_a / F"]  # fmt: skip
    return markdown_table(headers, rows)


def turns(quick: bool) -> str:
    """The roll-up sweep's table."""
    import numpy as np
    from cases import cantilever, isotropic

    rows = []
    for k in (1, 4) if quick else (1, 4, 16):
        scene = cantilever(
            elements=16 * k, degree=3, section=isotropic(),
            moment=(0.0, 0.0, 2 * math.pi * k), steps=4 * k,
        )  # fmt: skip
        for formulation in FORMULATIONS:
            problem, report, seconds = _solve(scene, formulation)
            tip = problem.end_state("beam", "end")[0]
            error = float(np.linalg.norm(tip)) if report.converged else math.nan
            rows.append(_row([f"{k}", formulation], scene, report, seconds, error))
    headers = ["turns", "formulation", "converged", "load steps", "Newton its", "time s",
               "|tip − clamp| / L"]  # fmt: skip
    return markdown_table(headers, rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer points")
    args = parser.parse_args()
    import fenicsbeam  # noqa: F401  (before dolfinx and petsc4py)

    t0 = time.perf_counter()
    tables = [
        ("Slenderness and load (cantilever, P3 x 16)", slenderness(args.quick)),
        ("Hinge stiffness (two links, revolute, sine law)", hinge(args.quick)),
        ("Hinge branches (chains of 1 to 5 links, clamped or on a pivot)", branches(args.quick)),
        ("Spherical joints (3D, springs of 1e-3 to 1 EI/L)", spheres(args.quick)),
        ("Slides (prismatic and cylindrical joints, an axial force)", slides(args.quick)),
        ("Turns (roll-up by an end moment)", turns(args.quick)),
    ]
    command = " ".join([".venv/bin/python", "benchmarks/bench_robustness.py", *sys.argv[1:]])
    print(f"## Robustness ({machine()})\n")
    print(f"`{command}`: one process; total {time.perf_counter() - t0:.0f} s; {load_average()}.\n")
    for title, table in tables:
        print(f"### {title}\n\n{table}\n")


if __name__ == "__main__":
    main()
