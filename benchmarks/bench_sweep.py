"""The README's 16-run sweep, side by side: wall time and the CPU of the whole process tree.

    python benchmarks/bench_sweep.py                                  # 2 runs of this checkout
    python benchmarks/bench_sweep.py --runs 3 --checkout ../baseline  # alternating with another

Each run is the stability map's command with 4 instead of 8 points on both axes
(``--workers 2``), started as ``CHECKOUT/.venv/bin/hil-bench`` from the checkout's
own folder, so every checkout runs its own code with its own packages. The runs of
every checkout alternate, so a shared machine's load hits them alike. The CPU time is
``perf stat``'s task-clock, which counts every process of the tree (the fork server
and its workers are not the command's waited-for children, so ``getrusage`` would
miss them); without ``perf`` it is left out. *exit s* is the time from the summary's
last line, printed once every file is written, to the end of the command.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GRID = [
    "--grid", "plant.plate.stiffness_nmm_per_deg=100:20000:4:log10",
    "--grid", "controller.gains.kfi_per_sample=0.01:1:4:log10",
    "--set", "plant.plate.damping_nmm_s_per_deg=2",
    "--workers", "2",
]  # fmt: skip


def one_run(checkout: Path) -> tuple[float, float | None, float]:
    """(wall s, CPU s of the process tree or None, s from the summary to the end)."""
    exe = checkout / ".venv" / "bin" / "hil-bench"
    with tempfile.TemporaryDirectory() as out:
        cmd = [str(exe), "sweep", "scenarios/glass_plate_contact.yaml", *GRID, "--out", out]
        perf = shutil.which("perf")
        if perf is not None:
            cmd = [perf, "stat", "-x", ",", "-e", "task-clock", "-o", f"{out}/perf.csv", *cmd]
        t = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=checkout, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        last_line = t
        assert proc.stdout is not None
        for _ in proc.stdout:  # the summary, printed once every file is written
            last_line = time.perf_counter()
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise subprocess.CalledProcessError(proc.returncode, cmd, stderr=err)
        wall_s = time.perf_counter() - t
        exit_s = wall_s - (last_line - t)
        cpu_s = None
        if perf is not None:
            for line in Path(out, "perf.csv").read_text().splitlines():
                if "task-clock" in line:
                    cpu_s = float(line.split(",")[0]) / 1000  # msec
        return wall_s, cpu_s, exit_s


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--checkout", type=Path, action="append", default=[])
    a = ap.parse_args()
    checkouts = [ROOT, *(c.resolve() for c in a.checkout)]
    print(
        "| checkout | wall s | CPU s (all processes) | exit s | load avg before |\n"
        "|---|---|---|---|---|"
    )
    for _ in range(a.runs):
        for c in checkouts:
            load = os.getloadavg()[0]
            wall_s, cpu_s, exit_s = one_run(c)
            cpu = f"{cpu_s:.2f}" if cpu_s is not None else "-"
            print(f"| {c.name} | {wall_s:.2f} | {cpu} | {exit_s:.2f} | {load:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
