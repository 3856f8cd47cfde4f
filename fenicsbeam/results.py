"""The summary of a solve, as plain data (JSON-ready)."""

from __future__ import annotations

from typing import Any

from fenicsbeam.problem import BeamProblem
from fenicsbeam.solver import SolveReport

__all__ = ["summary"]


def summary(problem: BeamProblem, report: SolveReport) -> dict[str, Any]:
    """JSON summary of the current state (collective).

    ``beams.<name>.start`` and ``.end`` are current positions, ``.end_frame`` the current
    directors at the end as rows ``[d1, d2, d3]``; ``joints.<name>.angle`` (rad, about the
    axis), ``.slide`` (length), ``.force`` and ``.moment`` (transmitted: the internal force
    and moment at the child's start).
    """
    beams: dict[str, Any] = {}
    for b in problem.scene.beams:
        start, _ = problem.end_state(b.name, "start")
        end, frame = problem.end_state(b.name, "end")
        beams[b.name] = {
            "start": start.tolist(),
            "end": end.tolist(),
            "end_frame": frame.T.tolist(),
        }
    joints: dict[str, Any] = {}
    for j in problem.scene.joints:
        state = problem.joint_state(j.name)
        joints[j.name] = {
            "kind": j.kind,
            "angle": state.angle,
            "slide": state.slide,
            "force": state.force.tolist(),
            "moment": state.moment.tolist(),
        }
    return {
        "converged": report.converged,
        "load_factor": report.load_factor,
        "load_steps": len(report.steps),
        "newton_iterations": report.newton_iterations,
        "steps": [
            {"load_factor": s.load_factor, "iterations": s.iterations, "residual": s.residual}
            for s in report.steps
        ],
        "message": report.message,
        "beams": beams,
        "joints": joints,
        "timings": report.timings,
    }
