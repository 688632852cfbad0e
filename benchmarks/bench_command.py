"""The main-job command's cost: wall time, its own CPU and its children's (the writer).

    python benchmarks/bench_command.py                      # 3 runs of this checkout
    python benchmarks/bench_command.py --runs 3 --checkout ../other-checkout

Each run is ``hil-bench run scenarios/glass_plate_contact.yaml -q`` in a fresh
interpreter (``python -c``). *command s* is its wall time from outside, from the
spawn to the exit (the interpreter's start and each checkout's own way out
included: ``os._exit`` after the command where its console script does that, the
interpreter's teardown where it did not); *wall s inside* is from its first line to the
command's return. CPU is timed from inside by ``getrusage``: *own* is the command's
process, *writer* its children (a lock-step run's writers: the recording and the
traffic log). *run ×* is the run's
``timing.realtime_factor`` (simulated s per wall s of the whole run, set-up and
bring-up included); *loop ×* the loop's own, from ``timing.loop_us``'s mean (each
cycle's compute time, read the same way in any checkout; the recording and the
traffic log on). With ``--checkout``, the runs of every checkout
alternate, so a shared machine's load hits them alike; each checkout runs from
its own source tree (``PYTHONPATH``) with this interpreter's packages, and a last
table gives each other checkout's command time over this one's, and this one's loop ×
over the other's, round by round: ratios of two commands run back to back, which
this VM's speed (it moves by a factor of two or three between minutes) leaves
almost alone.

*Bytecode* says how the measured interpreters got their code. ``--bytecode cached``
(the default) runs them as a user's machine does (Python writes ``.pyc`` files and reads
them on the next run): ``PYTHONDONTWRITEBYTECODE`` unset, the cache in a private
``PYTHONPYCACHEPREFIX`` (no checkout is written), filled by one untimed run of each
checkout first. ``--bytecode source`` sets ``PYTHONDONTWRITEBYTECODE=1`` and an empty
cache: every module that is not frozen into the interpreter is compiled from source on
every run (the packages too), the worst case. The *pyc* column counts the checkout's
own modules (not its virtual environment's) that the measured process imported with a
current ``.pyc`` in its cache, of all it imported: every one with ``cached``, none with
``source``.

``--timeline`` (this checkout only) prints when each step of the command happens, from
its spawn: the prestarted recording writer's imports, its adoption and its end (its
function wrapped before the fork), the run's phase lines, and the exit.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import resource, sys, time
t0 = time.perf_counter()
from hil_bench import cli
fast_exit = hasattr(cli, "FAST_EXIT")  # its console script ends with ``os._exit``
if hasattr(cli, "run_main"):  # as the console script runs it (its start-up included)
    cli.run_main(sys.argv[1:])
else:  # an older checkout
    try:
        cli.main.main(args=sys.argv[1:], prog_name="hil-bench", standalone_mode=False)
    except SystemExit:
        pass
own = resource.getrusage(resource.RUSAGE_SELF)
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
import importlib.util, os, hil_bench
root = os.environ["PYTHONPATH"]
assert hil_bench.__file__.startswith(root), hil_bench.__file__
ours = cached = 0
for m in list(sys.modules.values()):
    src = getattr(m, "__file__", None) or ""
    if not (src.startswith(root) and src.endswith(".py")) or src.startswith(sys.prefix):
        continue
    ours += 1
    try:  # a timestamp-checked .pyc is current if it records the source's mtime and size
        with open(importlib.util.cache_from_source(src), "rb") as f:
            head = f.read(16)
        st = os.stat(src)
        ok = head[4:8] == bytes(4) and int.from_bytes(head[8:12], "little") == int(st.st_mtime)
        cached += ok and int.from_bytes(head[12:16], "little") == st.st_size & 0xFFFFFFFF
    except OSError:
        pass
print(time.perf_counter() - t0, own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime)
print(f"{cached}/{ours}", int(sys.flags.dont_write_bytecode), flush=True)
if fast_exit:  # the console script's own exit (``cli.entry``: flush, then ``os._exit``)
    os._exit(0)
"""


# ``--timeline``: the console script's own entry, with the prestarted recording writer's
# steps stamped (its function wrapped before the fork; the child inherits the wrapper).
TIMELINE = """
import importlib, sys, time
clock = lambda: time.clock_gettime(time.CLOCK_MONOTONIC)
stamps = sys.argv.pop(1)
from hil_bench.bus import spool
adopted = spool._adopted
def timed(items, warm):
    out = open(stamps, "a")
    out.write(f"writer-imports {clock()}\\n")
    for m in warm:
        try:
            importlib.import_module(m)
        except ImportError:
            pass
    out.write(f"writer-imported {clock()}\\n")
    out.flush()
    def arrived(it):
        first = next(it, None)
        out.write(f"writer-adopted {clock()}\\n")
        out.flush()
        if first is not None:
            yield first
            yield from it
    result = adopted(arrived(items), warm)
    out.write(f"writer-done {clock()}\\n")
    out.close()
    return result
spool._adopted = timed
from hil_bench import cli
cli.entry()
"""
STEPS = (
    "writer-imports", "writer-imported", "opening the bus", "running", "stopping",
    "writer-adopted", "writer-done", "exit",
)  # fmt: skip


def timeline(env_: dict[str, str]) -> dict[str, float]:
    """One command, this checkout: each step's time from the spawn, s (``STEPS``)."""
    with tempfile.TemporaryDirectory() as out:
        stamps = Path(out) / "stamps"
        scenario = ROOT / "scenarios" / "glass_plate_contact.yaml"
        args = [str(stamps), "run", str(scenario), "--out", out]
        env = {**env_, "PYTHONPATH": str(ROOT)}
        t0 = time.clock_gettime(time.CLOCK_MONOTONIC)
        proc = subprocess.Popen(
            [sys.executable, "-c", TIMELINE, *args],
            env=env,
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        seen: dict[str, float] = {}
        assert proc.stderr is not None
        for line in proc.stderr:  # the run's phase lines: "<scenario>: <phase>"
            seen.setdefault(
                line.strip().partition(": ")[2], time.clock_gettime(time.CLOCK_MONOTONIC)
            )
        proc.wait()
        seen["exit"] = time.clock_gettime(time.CLOCK_MONOTONIC)
        if proc.returncode != 0:
            raise SystemExit(f"the command failed ({proc.returncode})")
        for line in stamps.read_text().splitlines() if stamps.exists() else []:
            step, _, at = line.partition(" ")
            seen[step] = float(at)
    return {step: seen[step] - t0 for step in STEPS if step in seen}


def bytecode_env(mode: str, cache: Path) -> dict[str, str]:
    """The environment for ``mode``: ``cached`` writes and reads .pyc in ``cache``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if mode == "source":
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["PYTHONPYCACHEPREFIX"] = str(cache)
    return env


Run = tuple[float, float, float, float, float, float, str]


def one_run(checkout: Path, env_: dict[str, str]) -> Run:
    """One measured command: wall s from outside and from inside, own and writer CPU s,
    run and loop ×, and the pyc count."""
    with tempfile.TemporaryDirectory() as out:
        env = {**env_, "PYTHONPATH": str(checkout)}
        scenario = checkout / "scenarios" / "glass_plate_contact.yaml"
        args = ["run", str(scenario), "-q", "--out", out]
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-c", CHILD, *args],
            env=env,
            cwd=checkout,  # ``-c`` puts the working directory first on sys.path
            capture_output=True,
            text=True,
            check=True,
        )
        outside_s = time.perf_counter() - t0
        *_, times, flags = done.stdout.splitlines()
        wall_s, own_s, writer_s = map(float, times.split())
        pyc, dont_write = flags.split()
        assert dont_write == env.get("PYTHONDONTWRITEBYTECODE", "0"), flags
        (report,) = Path(out).glob("*/report.json")
        timing = json.loads(report.read_text())["timing"]
        loop = timing["period_us"] / timing["loop_us"]["mean"]
        return outside_s, wall_s, own_s, writer_s, timing["realtime_factor"], loop, pyc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--checkout", type=Path, action="append", default=[])
    ap.add_argument(
        "--bytecode",
        choices=("cached", "source"),
        default="cached",
        help="cached: .pyc written and read, as Python does by default (after one untimed "
        "run per checkout); source: PYTHONDONTWRITEBYTECODE=1, every module compiled",
    )
    ap.add_argument(
        "--timeline",
        action="store_true",
        help="this checkout only: when each step of the command happens, the recording "
        "writer's included",
    )
    a = ap.parse_args()
    if a.timeline:
        return print_timelines(a.runs, a.bytecode)
    checkouts = [ROOT, *(c.resolve() for c in a.checkout)]
    with tempfile.TemporaryDirectory() as caches:
        # one cache per checkout: two checkouts' modules share their paths below the root
        envs = [bytecode_env(a.bytecode, Path(caches) / str(i)) for i in range(len(checkouts))]
        if a.bytecode == "cached":
            for c, env in zip(checkouts, envs, strict=True):
                one_run(c, env)  # writes the cache, as a user's first run does
        print(
            f"bytecode: {a.bytecode}\n"
            "| checkout | command s | wall s inside | own CPU s | writer CPU s "
            "| run × real time | loop × | pyc | load avg |\n|---|---|---|---|---|---|---|---|---|"
        )
        rounds: list[list[Run]] = []
        for _ in range(a.runs):
            rounds.append([])
            for c, env in zip(checkouts, envs, strict=True):
                run = one_run(c, env)
                rounds[-1].append(run)
                outside_s, wall_s, own_s, writer_s, factor, loop, pyc = run
                load = os.getloadavg()[0]
                print(
                    f"| {c.name} | {outside_s:.2f} | {wall_s:.2f} | {own_s:.2f} | {writer_s:.2f} "
                    f"| {factor:.1f} | {loop:.1f} | {pyc} | {load:.1f} |",
                    flush=True,
                )
    if len(checkouts) > 1:
        print(paired(checkouts, rounds))
    return 0


def print_timelines(runs: int, bytecode: str) -> int:
    """``--timeline``: one row per command, each step in s from the spawn."""
    with tempfile.TemporaryDirectory() as cache:
        env = bytecode_env(bytecode, Path(cache))
        if bytecode == "cached":
            timeline(env)  # writes the cache, as a user's first run does
        print(f"bytecode: {bytecode}; s from the command's spawn\n")
        print("| " + " | ".join(STEPS) + " | load avg |\n" + "|---" * (len(STEPS) + 1) + "|")
        for _ in range(runs):
            t = timeline(env)
            cells = [f"{t[s]:.3f}" if s in t else "–" for s in STEPS]
            print(f"| {' | '.join(cells)} | {os.getloadavg()[0]:.1f} |", flush=True)
    return 0


def paired(checkouts: list[Path], rounds: list[list[Run]]) -> str:
    """Each other checkout against this one, round by round: its command time over this
    one's, and this one's loop × over its. The two ran back to back, so a machine's
    speed, which moves by minutes, hits both alike."""
    lines = [
        f"\n| {checkouts[0].name} against | command time, other / this | median | min "
        "| loop ×, this / other | median | min |\n|---|---|---|---|---|---|---|"
    ]
    for i, c in enumerate(checkouts[1:], start=1):
        cmd = [r[i][0] / r[0][0] for r in rounds]
        loop = [r[0][5] / r[i][5] for r in rounds]
        lines.append(
            f"| {c.name} | {', '.join(f'{x:.2f}' for x in cmd)} | {statistics.median(cmd):.2f} "
            f"| {min(cmd):.2f} | {', '.join(f'{x:.2f}' for x in loop)} "
            f"| {statistics.median(loop):.2f} | {min(loop):.2f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
