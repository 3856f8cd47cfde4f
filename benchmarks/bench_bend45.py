"""Work-precision of the 45-degree bend (P = 600): tip error against wall time.

Run: ``.venv/bin/python benchmarks/bench_bend45.py`` (warm JIT cache: run it twice for the
warm numbers; the first row of each degree includes any cold compile).
Error: relative to this code's converged tip (64 P3 elements).
"""

import sys
import time
from pathlib import Path

import numpy as np

import fenicsbeam  # noqa: F401

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "verification"))
from cases import bend45  # noqa: E402

from fenicsbeam.solver import solve  # noqa: E402

REFERENCE = np.array([47.150095525452, 15.68468908838, 53.475478628352])


def main() -> None:
    print(
        f"{'degree':>6} {'elements':>8} {'steps':>5} {'newton':>6} {'compile s':>9} "
        f"{'setup s':>8} {'solve s':>8} {'total s':>8} {'rel. error':>10}"
    )
    for degree in (1, 2, 3):
        for elements in (4, 8, 16, 32, 64):
            t0 = time.perf_counter()
            problem, report = solve(bend45(P=600.0, elements=elements, degree=degree))
            tip, _ = problem.end_state("bend", "end")
            total = time.perf_counter() - t0
            error = np.linalg.norm(tip - REFERENCE) / np.linalg.norm(REFERENCE)
            t = report.timings
            print(
                f"{degree:>6} {elements:>8} {len(report.steps):>5} "
                f"{report.newton_iterations:>6} {t['compile']:>9.3f} {t['setup']:>8.3f} "
                f"{t['solve']:>8.3f} {total:>8.3f} {error:>10.2e}"
            )


if __name__ == "__main__":
    main()
