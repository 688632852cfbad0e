"""The main-job command's cost: wall time, its own CPU and its children's (the writer).

    python benchmarks/bench_command.py                      # 3 runs of this checkout
    python benchmarks/bench_command.py --runs 3 --checkout ../other-checkout

Each run is ``hil-bench run scenarios/glass_plate_contact.yaml -q`` in a fresh
interpreter (``python -c``, so start-up counts), timed from inside by
``getrusage``: *own* is the command's process, *writer* its children (a lock-step
run's writers: the recording and the traffic log). *run ×* is the run's
``timing.realtime_factor`` (simulated s per wall s of the whole run, set-up and
bring-up included); *loop ×* the loop's own, from ``timing.loop_us``'s mean (each
cycle's compute time, read the same way in any checkout; the recording and the
traffic log on). With ``--checkout``, the runs of every checkout
alternate, so a shared machine's load hits them alike; each checkout runs from
its own source tree (``PYTHONPATH``) with this interpreter's packages.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import resource, sys, time
t0 = time.perf_counter()
from hil_bench import cli
if hasattr(cli, "run_main"):  # as the console script runs it (its start-up included)
    cli.run_main(sys.argv[1:])
else:  # an older checkout
    try:
        cli.main.main(args=sys.argv[1:], prog_name="hil-bench", standalone_mode=False)
    except SystemExit:
        pass
own = resource.getrusage(resource.RUSAGE_SELF)
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
import os, hil_bench
assert hil_bench.__file__.startswith(os.environ["PYTHONPATH"]), hil_bench.__file__
print(time.perf_counter() - t0, own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime)
"""


def one_run(checkout: Path) -> tuple[float, float, float, float, float]:
    with tempfile.TemporaryDirectory() as out:
        env = {**os.environ, "PYTHONPATH": str(checkout)}
        scenario = checkout / "scenarios" / "glass_plate_contact.yaml"
        args = ["run", str(scenario), "-q", "--out", out]
        done = subprocess.run(
            [sys.executable, "-c", CHILD, *args],
            env=env,
            cwd=checkout,  # ``-c`` puts the working directory first on sys.path
            capture_output=True,
            text=True,
            check=True,
        )
        wall_s, own_s, writer_s = map(float, done.stdout.split()[-3:])
        (report,) = Path(out).glob("*/report.json")
        timing = json.loads(report.read_text())["timing"]
        loop = timing["period_us"] / timing["loop_us"]["mean"]
        return wall_s, own_s, writer_s, timing["realtime_factor"], loop


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--checkout", type=Path, action="append", default=[])
    a = ap.parse_args()
    checkouts = [ROOT, *(c.resolve() for c in a.checkout)]
    print(
        "| checkout | wall s | own CPU s | writer CPU s | run × real time | loop × | load avg |\n"
        "|---|---|---|---|---|---|---|"
    )
    for _ in range(a.runs):
        for c in checkouts:
            wall_s, own_s, writer_s, factor, loop = one_run(c)
            load = os.getloadavg()[0]
            print(
                f"| {c.name} | {wall_s:.2f} | {own_s:.2f} | {writer_s:.2f} | {factor:.1f} "
                f"| {loop:.1f} | {load:.1f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
