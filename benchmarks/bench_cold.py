"""Cold starts: each demo run from an empty JIT cache, code generated forked or in-process.

Run (about 4 min on a 2-core machine with the default two settings)::

    .venv/bin/python benchmarks/bench_cold.py [--demos lee_frame ...] [--processes default 0]
        [--repeat 1]

Each run is ``FENICSBEAM_CACHE_DIR=<empty folder> .venv/bin/python demos/demo_X.py``, with
``FENICSBEAM_JIT_PROCESSES`` unset ("default": forked code generation, one process per core)
or set to each value given; the settings alternate, demo by demo. The table gives each
demo's wall time and the CPU time of its whole process tree (the demo, its forked code
generations and its C compilers: ``resource.getrusage(RUSAGE_CHILDREN)``, user + system),
the least of ``--repeat`` runs. CPU over wall near the number of cores means the run was
bound by the cores, not by waiting.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import ROOT, machine, print_report  # noqa: E402

DEMOS = [
    "foundation", "bend45", "helix", "long_chain", "report_chain", "prismatic_cylindrical",
    "three_link_arm", "lee_frame",
]  # fmt: skip


def run(demo: str, processes: str) -> tuple[float, float]:
    """(wall s, CPU s of the process tree) of one cold run of ``demo``."""
    env = dict(os.environ)
    env.pop("FENICSBEAM_JIT_PROCESSES", None)
    if processes != "default":
        env["FENICSBEAM_JIT_PROCESSES"] = processes
    with tempfile.TemporaryDirectory() as cache:
        env["FENICSBEAM_CACHE_DIR"] = cache
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, str(ROOT / "demos" / f"demo_{demo}.py")],
            env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )  # fmt: skip
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"demo_{demo}.py failed:\n{done.stderr.decode(errors='replace')}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", nargs="+", default=DEMOS, choices=DEMOS)
    parser.add_argument("--processes", nargs="+", default=["default", "0"])
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = []
    for demo in args.demos:
        best = {p: (float("inf"), float("inf")) for p in args.processes}
        for _ in range(args.repeat):
            for p in args.processes:
                wall, cpu = run(demo, p)
                best[p] = min(best[p], (wall, cpu))
        print(f"  {demo}: " + ", ".join(f"{p} {w:.1f} s" for p, (w, _) in best.items()),
              file=sys.stderr)  # fmt: skip
        rows.append([demo, *(f"{best[p][0]:.1f} ({best[p][1]:.1f})" for p in args.processes)])
    command = " ".join([".venv/bin/python", "benchmarks/bench_cold.py", *sys.argv[1:]])
    headers = ["demo", *(f"JIT processes: {p}, wall s (CPU s)" for p in args.processes)]
    note = (
        f"each demo from an empty JIT cache, least of {args.repeat} run(s) per setting; total "
        f"{time.perf_counter() - t0:.0f} s"
    )
    print_report(f"Cold starts ({machine()})", command, note, headers, rows)


if __name__ == "__main__":
    main()
