"""The benchmark cases in OpenSees: force-based beam-columns, corotational, load control.

Run with the peer's own interpreter (``make peers`` creates it)::

    .venv-opensees/bin/python benchmarks/peers/opensees_case.py --case bend45 --elements 64

prints one JSON line: ``tip`` (current position of the loaded end), ``time_s`` (wall time of
the ``analyze`` calls, the best of ``--repeat`` fresh models), ``setup_s`` (model building,
up to ``analysis('Static')``), ``steps`` (load steps asked for), ``steps_done`` and ``cuts``
(accepted and halved steps), ``iterations`` (Newton iterations of all steps, ``testIter``),
``elements``, ``solver``, ``version`` and the options used.

The model: ``forceBeamColumn`` elements (straight chords between nodes, ``--points`` Lobatto
points: 3 integrate an elastic prismatic element's flexibility exactly), ``geomTransf
Corotational`` (rigid-body motion of each chord exact, strains small in the chord frame),
``section Elastic`` with the shear areas ``alphaY = alphaZ = GA / (G A)`` so that the section
flexibility includes shear (Timoshenko; ``--no-shear`` leaves them out: Euler-Bernoulli),
``integrator LoadControl 1/steps`` (a step whose Newton fails is halved), ``algorithm
Newton``, ``test NormDispIncr``, ``system BandGeneral`` (the corotational tangent is not
symmetric), ``numberer RCM``. Units: E = G = 1, A = EA, I = EI, J = GJ, so that the section
data are those of ``tests/verification/cases.py`` exactly.

* ``bend45``: 3D (6 dof per node), nodes on the arc of radius 100 (tangent to x at the
  clamped start, centre (0, 100, 0)), dead tip force P along z; ``vecxz`` = z.
* ``elastica``: 2D (3 dof per node), length 1 along x, EI = 1, EA = GA = 1e7, dead tip force
  P along y (P L^2 / EI = 10 by default).
* ``helix``: 3D, length 1 along x, EI = GJ = 1, EA = GA = 1e4, rolled up by a dead tip moment
  M = 4 pi EI / L about z (two turns) with a dead tip force ``--load`` EI / L^2 along z (2 by
  default); ``vecxz`` = z.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import openseespy.opensees as ops

__all__ = ["BEND", "ELASTICA", "main", "solve"]

# Section data of tests/verification/cases.py (BEND_SECTION, isotropic(EI=1, EA=1e7)).
BEND = {"radius": 100.0, "EA": 1e7, "GA": 5e6 * 5 / 6, "GJ": 833_333.3, "EI": 833_333.3}
ELASTICA = {"length": 1.0, "EA": 1e7, "GA": 1e7, "EI": 1.0}
# isotropic() of tests/verification/cases.py, as bench_work_precision.py's helix uses it.
HELIX = {"length": 1.0, "EA": 1e4, "GA": 1e4, "GJ": 1.0, "EI": 1.0, "moment": 4 * math.pi}


def _beam3d(nodes: list[tuple[float, float, float]], data: dict[str, float], shear: bool) -> int:
    """3D nodes, the clamp at the first, the section and ``vecxz`` = z; returns the last node."""
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    for i, position in enumerate(nodes):
        ops.node(i + 1, *position)
    ops.fix(1, 1, 1, 1, 1, 1, 1)
    ea, ei, gj, ga = data["EA"], data["EI"], data["GJ"], data["GA"]
    # section Elastic tag E A Iz Iy G J <alphaY alphaZ>: shear stiffness G alpha A = GA.
    extra = [ga / ea, ga / ea] if shear else []
    ops.section("Elastic", 1, 1.0, ea, ei, ei, 1.0, gj, *extra)
    ops.geomTransf("Corotational", 1, 0.0, 0.0, 1.0)
    return len(nodes)


def _bend(elements: int, load: float, shear: bool) -> int:
    """3D nodes on the arc, the section and the clamp; returns the tip node."""
    radius = BEND["radius"]
    phis = [math.pi / 4 * i / elements for i in range(elements + 1)]
    return _beam3d(
        [(radius * math.sin(p), radius * (1 - math.cos(p)), 0.0) for p in phis], BEND, shear
    )


def _helix(elements: int, load: float, shear: bool) -> int:
    """3D nodes along x, the section and the clamp; returns the tip node."""
    length = HELIX["length"]
    return _beam3d([(length * i / elements, 0.0, 0.0) for i in range(elements + 1)], HELIX, shear)


def _elastica(elements: int, load: float, shear: bool) -> int:
    """2D nodes along x, the section and the clamp; returns the tip node."""
    ops.model("basic", "-ndm", 2, "-ndf", 3)
    length = ELASTICA["length"]
    for i in range(elements + 1):
        ops.node(i + 1, length * i / elements, 0.0)
    ops.fix(1, 1, 1, 1)
    ea, ei, ga = ELASTICA["EA"], ELASTICA["EI"], ELASTICA["GA"]
    # section Elastic tag E A Iz <G alphaY>: shear stiffness G alpha A = GA.
    extra = [1.0, ga / ea] if shear else []
    ops.section("Elastic", 1, 1.0, ea, ei, *extra)
    ops.geomTransf("Corotational", 1)
    return elements + 1


def solve(
    case: str,
    elements: int,
    *,
    steps: int,
    load: float,
    points: int = 3,
    shear: bool = True,
    tol: float = 1e-10,
    system: str = "BandGeneral",
    max_cuts: int = 8,
) -> dict[str, Any]:
    """Build and solve one model; returns tip, timings and Newton counts."""
    t0 = time.perf_counter()
    ops.wipe()
    build = {"bend45": _bend, "helix": _helix, "elastica": _elastica}[case]
    tip = build(elements, load, shear)
    ops.beamIntegration("Lobatto", 1, 1, points)
    for e in range(elements):
        ops.element("forceBeamColumn", e + 1, e + 1, e + 2, 1, 1)
    ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    if case == "bend45":
        ops.load(tip, 0.0, 0.0, load, 0.0, 0.0, 0.0)
    elif case == "helix":
        ops.load(tip, 0.0, 0.0, load, 0.0, 0.0, HELIX["moment"])
    else:
        ops.load(tip, 0.0, load, 0.0)
    ops.constraints("Plain")
    ops.numberer("RCM")
    ops.system(system)
    ops.test("NormDispIncr", tol, 50, 0)
    ops.algorithm("Newton")
    ops.integrator("LoadControl", 1.0 / steps)
    ops.analysis("Static")
    t1 = time.perf_counter()
    # Load steps of 1 / steps; a step whose Newton fails is cut in half (up to max_cuts times
    # in all), as our solver does: OpenSees reverts the domain to the last committed step.
    factor, increment, iterations, cuts, done, converged = 0.0, 1.0 / steps, 0, 0, 0, True
    while factor < 1.0 - 1e-12:
        increment = min(increment, 1.0 - factor)
        ops.integrator("LoadControl", increment)
        status = ops.analyze(1)
        iterations += ops.testIter()
        if status == 0:
            factor += increment
            done += 1
        elif cuts < max_cuts:
            cuts += 1
            increment /= 2
        else:
            converged = False
            break
    t2 = time.perf_counter()
    dim = 2 if case == "elastica" else 3
    position = [c + d for c, d in zip(ops.nodeCoord(tip), ops.nodeDisp(tip)[:dim], strict=True)]
    ops.wipe()
    return {
        "tip": position + [0.0] * (3 - dim),
        "time_s": t2 - t1,
        "setup_s": t1 - t0,
        "iterations": iterations,
        "cuts": cuts,
        "steps_done": done,
        "converged": converged,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", choices=("bend45", "elastica", "helix"), required=True)
    parser.add_argument("--elements", type=int, required=True)
    parser.add_argument(
        "--steps", type=int, help="load steps (default: bend45 6, elastica 2, helix 20)"
    )
    parser.add_argument(
        "--load", type=float, help="tip force (default: bend45 600, elastica 10, helix 2)"
    )
    parser.add_argument("--points", type=int, default=3, help="Lobatto points per element")
    parser.add_argument("--no-shear", action="store_true", help="section without shear areas")
    parser.add_argument("--tol", type=float, default=1e-10, help="NormDispIncr tolerance")
    parser.add_argument("--system", default="BandGeneral", help="BandGeneral, UmfPack ...")
    parser.add_argument("--repeat", type=int, default=3, help="fresh solves; best time kept")
    args = parser.parse_args()
    defaults = {"bend45": (6, 600.0), "elastica": (2, 10.0), "helix": (20, 2.0)}[args.case]
    steps = args.steps or defaults[0]
    load = defaults[1] if args.load is None else args.load
    runs = [
        solve(
            args.case,
            args.elements,
            steps=steps,
            load=load,
            points=args.points,
            shear=not args.no_shear,
            tol=args.tol,
            system=args.system,
        )
        for _ in range(max(args.repeat, 1))
    ]
    best = min(runs, key=lambda r: r["time_s"])
    section = "Euler-Bernoulli" if args.no_shear else "with shear"
    result = {
        "tip": best["tip"],
        "time_s": best["time_s"],
        "setup_s": min(r["setup_s"] for r in runs),
        "steps": steps,
        "iterations": best["iterations"],
        "cuts": best["cuts"],
        "steps_done": best["steps_done"],
        "elements": args.elements,
        "solver": "opensees",
        "version": str(ops.version()),
        "converged": all(r["converged"] for r in runs),
        "load": load,
        "model": (
            f"forceBeamColumn, Corotational, Lobatto {args.points}, section Elastic {section}, "
            f"{args.system}, NormDispIncr {args.tol:g}"
        ),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
