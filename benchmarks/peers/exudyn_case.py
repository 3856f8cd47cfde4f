"""The benchmark cases in Exudyn: geometrically exact beam elements, static solver.

Run with the peer's own interpreter (``make peers`` creates it)::

    .venv-exudyn/bin/python benchmarks/peers/exudyn_case.py --case bend45 --elements 64

prints one JSON line: ``tip`` (current position of the loaded end), ``time_s`` (wall time of
``MainSolverStatic.SolveSystem``, the best of ``--repeat`` fresh models), ``setup_s`` (model
building and ``Assemble``), ``steps`` (load steps asked for), ``steps_done`` (accepted,
after Exudyn's own step cuts), ``iterations`` (Newton iterations of the whole solve, failed
attempts included), ``elements``, ``solver``, ``version`` and the options used.

Cases, with the section data of ``tests/verification/cases.py``:

* ``bend45``: Bathe & Bolourchi's 45-degree bend (radius 100, in the x-y plane, tangent to x at
  the clamped start, centre at (0, 100, 0)), dead tip force P along z. 3D
  ``ObjectBeamGeometricallyExact`` (two ``NodeRigidBody...`` nodes, SE(3) interpolation, so an
  element between two nodes of the arc is stress-free as the exact circular segment), section
  stiffness ``diag(EA, GA, GA, GJ, EI, EI)``: stretch, shear, torsion and bending.
* ``elastica``: cantilever of length 1 along x, EI = 1, EA = GA = 1e7, dead tip force P along
  y (P L^2 / EI = 10 by default). 2D ``ObjectBeamGeometricallyExact2D`` on
  ``NodeRigidBody2D`` (``--order 2``: the three-node quadratic element; 1: two-node linear).
* ``helix``: cantilever of length 1 along x, EI = GJ = 1, EA = GA = 1e4, rolled up by a dead
  tip moment M = 4 pi EI / L about z (two turns) with a dead tip force ``--load`` EI / L^2
  along z (2 by default): a 3D helix, rotations past 2 pi. 3D
  ``ObjectBeamGeometricallyExact`` as for the bend. The dead moment's generalised force
  depends on the rotation coordinates: its Jacobian is computed (``computeLoadsJacobian``;
  without it Newton stalls early on the path). Tait-Bryan angles (``--nodes Rxyz``)
  and Euler parameters give the same tips; the angles take a tenth of the iterations.
* ``chain``: the report's two beams (``meshes/report_chain.toml``: aluminium tubes of length
  1 along x, the section data fenicsbeam computes for them), the first clamped, the second
  on a revolute joint about z at its end (a ``GenericJoint`` with the rotation about the
  joint's z free, carried by the first beam's end) with the restoring moment kappa sin(phi)
  of a ``TorsionalSpringDamper`` (the sine law by its Python user function), the dead force
  ``--load`` x (0, 150, -40) at the second beam's end (1 by default). ``--elements`` per
  beam.

The clamp is a ``GenericJoint`` (3D) or three ``CoordinateConstraint`` (2D) to the ground.
Solver: ``MainSolverStatic``, ``--steps`` equal load steps (Exudyn cuts a step whose Newton
fails), full Newton with the elements' analytic Jacobian, ``EigenSparse`` LU, converged when
the Newton increment is below ``--tol``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import exudyn as exu
import exudyn.itemInterface as eii
import numpy as np

__all__ = ["BEND", "CASES", "CHAIN", "ELASTICA", "HELIX", "main", "solve"]

CASES = ("bend45", "elastica", "helix", "chain")

# Section data of tests/verification/cases.py (BEND_SECTION, isotropic(EI=1, EA=1e7)).
BEND = {"radius": 100.0, "EA": 1e7, "GA": 5e6 * 5 / 6, "GJ": 833_333.3, "EI": 833_333.3}
ELASTICA = {"length": 1.0, "EA": 1e7, "GA": 1e7, "EI": 1.0}
# isotropic() of tests/verification/cases.py, as bench_work_precision.py's helix uses it.
HELIX = {"length": 1.0, "EA": 1e4, "GA": 1e4, "GJ": 1.0, "EI": 1.0, "moment": 4 * math.pi}
# meshes/report_chain.toml: E = 70e9, nu = 0.33, a tube of radii 0.012 and 0.010, as
# fenicsbeam.scene makes its section (print(load_scene(...).beams[0].section)); kappa in N m.
CHAIN = {
    "EA": 9676105.373056563, "GA": 1818816.799446722, "GJ": 443.79129906500026,
    "EI": 590.2424277564504, "kappa": 300.0, "force": (0.0, 150.0, -40.0),
}  # fmt: skip


def _beam3d(
    mbs: Any, frames: list[tuple[list[float], float]], length: float, data: dict[str, Any],
    nodes_kind: str, clamp: bool = True,
) -> list[int]:  # fmt: skip
    """Nodes at ``frames`` (position, turn about z), 3D beams of ``length``, a clamped first."""
    nodes = []
    for position, phi in frames:
        if nodes_kind == "Rxyz":  # Tait-Bryan angles: no constraint equation (1, 2, 3 = z, y, x)
            node = eii.NodeRigidBodyRxyz(referenceCoordinates=position + [0.0, 0.0, phi])
        else:  # Euler parameters, one algebraic equation per node
            half = phi / 2
            params = [math.cos(half), 0.0, 0.0, math.sin(half)]
            node = eii.NodeRigidBodyEP(referenceCoordinates=position + params)
        nodes.append(mbs.AddNode(node))
    section = exu.BeamSection()
    # (n, m) = C (strain, curvature) in the section frame: x along the beam, y, z across;
    # Exudyn's order is EA, GA_y, GA_z, GJ, EI_y, EI_z (the sections here are isotropic).
    section.stiffnessMatrix = np.diag(
        [data["EA"], data["GA"], data["GA"], data["GJ"], data["EI"], data["EI"]]
    )
    for i in range(len(nodes) - 1):
        mbs.AddObject(
            eii.ObjectBeamGeometricallyExact(
                nodeNumbers=[nodes[i], nodes[i + 1]], length=length, sectionData=section
            )
        )
    if clamp:
        ground = mbs.AddNode(eii.NodePointGround())
        fixed = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=ground))
        start = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=nodes[0]))
        mbs.AddObject(eii.GenericJoint(markerNumbers=[fixed, start]))
    return nodes


def _bend(mbs: Any, elements: int, load: float, nodes_kind: str) -> int:
    """Nodes on the arc, ``elements`` 3D beams, clamp, tip force; returns the tip node."""
    radius = BEND["radius"]
    frames = []
    for i in range(elements + 1):
        phi = math.pi / 4 * i / elements
        frames.append(([radius * math.sin(phi), radius * (1 - math.cos(phi)), 0.0], phi))
    length = radius * math.pi / 4 / elements  # arc length of an element
    nodes = _beam3d(mbs, frames, length, BEND, nodes_kind)
    tip = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=nodes[-1]))
    mbs.AddLoad(eii.LoadForceVector(markerNumber=tip, loadVector=[0.0, 0.0, load]))
    return nodes[-1]


def _helix(mbs: Any, elements: int, load: float, nodes_kind: str) -> int:
    """Nodes along x, ``elements`` 3D beams, clamp, dead tip moment about z and force along z."""
    h = HELIX["length"] / elements
    frames = [([h * i, 0.0, 0.0], 0.0) for i in range(elements + 1)]
    nodes = _beam3d(mbs, frames, h, HELIX, nodes_kind)
    tip = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=nodes[-1]))
    mbs.AddLoad(eii.LoadForceVector(markerNumber=tip, loadVector=[0.0, 0.0, load]))
    mbs.AddLoad(eii.LoadTorqueVector(markerNumber=tip, loadVector=[0.0, 0.0, HELIX["moment"]]))
    return nodes[-1]


def _chain(mbs: Any, elements: int, load: float, nodes_kind: str) -> int:
    """Two beams of ``elements`` each, clamp, revolute joint with its sine-law spring, force."""
    h = 1.0 / elements
    first, second = (
        _beam3d(mbs, [([x0 + h * i, 0.0, 0.0], 0.0) for i in range(elements + 1)], h, CHAIN,
                nodes_kind, clamp=x0 == 0.0)
        for x0 in (0.0, 1.0)
    )  # fmt: skip
    parent = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=first[-1]))
    child = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=second[0]))
    free_z = [1, 1, 1, 1, 1, 0]  # (the rotation about the joint frame's z is free)
    mbs.AddObject(eii.GenericJoint(markerNumbers=[parent, child], constrainedAxes=free_z))

    def sine(mbs: Any, t: float, item: int, phi: float, omega: float, k: float, *_: Any) -> float:
        return k * math.sin(phi)

    mbs.AddObject(
        eii.TorsionalSpringDamper(
            markerNumbers=[parent, child], stiffness=CHAIN["kappa"], springTorqueUserFunction=sine
        )
    )
    tip = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=second[-1]))
    force = [load * f for f in CHAIN["force"]]
    mbs.AddLoad(eii.LoadForceVector(markerNumber=tip, loadVector=force))
    return second[-1]


def _elastica(mbs: Any, elements: int, load: float, order: int) -> int:
    """Nodes along x, ``elements`` 2D beams of ``order`` 1 or 2, clamp, tip force along y."""
    length = ELASTICA["length"]
    h = length / elements
    count = order * elements + 1
    nodes = [
        mbs.AddNode(eii.NodeRigidBody2D(referenceCoordinates=[length * i / (count - 1), 0.0, 0.0]))
        for i in range(count)
    ]
    for e in range(elements):
        if order == 1:
            numbers = [nodes[e], nodes[e + 1]]
        else:  # left, middle, right
            numbers = [nodes[2 * e], nodes[2 * e + 1], nodes[2 * e + 2]]
        mbs.AddObject(
            eii.ObjectBeamGeometricallyExact2D(
                nodeNumbers=numbers,
                length=h,
                bendingStiffness=ELASTICA["EI"],
                axialStiffness=ELASTICA["EA"],
                shearStiffness=ELASTICA["GA"],
            )
        )
    ground = mbs.AddNode(eii.NodePointGround())
    for coordinate in range(3):
        mbs.AddObject(
            eii.CoordinateConstraint(
                markerNumbers=[
                    mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=ground, coordinate=0)),
                    mbs.AddMarker(
                        eii.MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=coordinate)
                    ),
                ]
            )
        )
    tip = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=nodes[-1]))
    mbs.AddLoad(eii.LoadForceVector(markerNumber=tip, loadVector=[0.0, load, 0.0]))
    return nodes[-1]


def solve(
    case: str,
    elements: int,
    *,
    steps: int,
    load: float,
    tol: float = 1e-10,
    order: int = 2,
    nodes_kind: str = "Rxyz",
) -> dict[str, Any]:
    """Build and solve one model; returns tip, timings and Newton counts."""
    t0 = time.perf_counter()
    container = exu.SystemContainer()
    mbs = container.AddSystem()
    if case == "elastica":
        tip_node = _elastica(mbs, elements, load, order)
    else:
        build = {"bend45": _bend, "helix": _helix, "chain": _chain}[case]
        tip_node = build(mbs, elements, load, nodes_kind)
    mbs.Assemble()
    settings = exu.SimulationSettings()
    settings.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    settings.staticSolver.numberOfLoadSteps = steps
    # Converged when the Newton increment of the coordinates is below tol (residualMode 1,
    # as OpenSees' NormDispIncr). Exudyn's default, the residual below 1e-8 times the
    # residual after the first iteration (adaptInitialResidual; with EA = 1e7 that one is
    # ~1e6 times the load), stops early: the elastica's tip then moves by 1e-3 with the
    # number of load steps. (With the residual not relative to it, round-off stalls Newton.)
    settings.staticSolver.newton.residualMode = 1
    settings.staticSolver.newton.relativeTolerance = tol
    settings.staticSolver.newton.absoluteTolerance = tol
    settings.staticSolver.newton.adaptInitialResidual = False
    # dead forces: their Jacobian is zero; a dead moment's is not (its generalised force
    # depends on the rotation coordinates)
    settings.staticSolver.computeLoadsJacobian = case == "helix"
    settings.staticSolver.verboseMode = 0
    settings.solution.file.write = False
    solver = exu.MainSolverStatic()
    t1 = time.perf_counter()
    converged = solver.SolveSystem(mbs, settings)
    t2 = time.perf_counter()
    tip = mbs.GetNodeOutput(tip_node, exu.OutputVariableType.Position)
    return {
        "tip": [float(v) for v in tip],
        "time_s": t2 - t1,
        "setup_s": t1 - t0,
        "iterations": int(solver.it.newtonStepsCount),
        "steps_done": int(solver.it.currentStepIndex) - 1,  # accepted; index 0 is the start
        "converged": bool(converged),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", choices=CASES, required=True)
    parser.add_argument("--elements", type=int, required=True, help="per beam")
    parser.add_argument(
        "--steps", type=int, help="load steps (default: bend45 10, elastica 2, helix 20, chain 2)"
    )
    parser.add_argument(
        "--load", type=float, help="tip force (default: bend45 600, elastica 10, helix 2, chain 1)"
    )
    parser.add_argument("--tol", type=float, default=1e-10, help="Newton increment tolerance")
    parser.add_argument("--order", type=int, choices=(1, 2), default=2, help="elastica element")
    parser.add_argument(
        "--nodes", choices=("Rxyz", "EP"), default="Rxyz", help="3D nodes (Rxyz: Tait-Bryan)"
    )
    parser.add_argument("--repeat", type=int, default=3, help="fresh solves; best time kept")
    args = parser.parse_args()
    defaults = {
        "bend45": (10, 600.0), "elastica": (2, 10.0), "helix": (20, 2.0), "chain": (2, 1.0)
    }[args.case]  # fmt: skip
    steps = args.steps or defaults[0]
    load = defaults[1] if args.load is None else args.load
    runs = [
        solve(
            args.case,
            args.elements,
            steps=steps,
            load=load,
            tol=args.tol,
            order=args.order,
            nodes_kind=args.nodes,
        )
        for _ in range(max(args.repeat, 1))
    ]
    best = min(runs, key=lambda r: r["time_s"])
    element = (
        f"ObjectBeamGeometricallyExact2D, {args.order + 1} nodes"
        if args.case == "elastica"
        else f"ObjectBeamGeometricallyExact on NodeRigidBody{args.nodes}"
    )
    if args.case == "chain":
        element += ", GenericJoint + TorsionalSpringDamper (sine law: a Python user function)"
    result = {
        "tip": best["tip"],
        "time_s": best["time_s"],
        "setup_s": min(r["setup_s"] for r in runs),
        "steps": steps,
        "iterations": best["iterations"],
        "steps_done": best["steps_done"],
        "elements": args.elements,
        "solver": "exudyn",
        "version": exu.__version__,
        "converged": all(r["converged"] for r in runs),
        "load": load,
        "model": f"{element}, EigenSparse, Newton increment {args.tol:g}",
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
