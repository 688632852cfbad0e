"""Real-time lateness against the concurrent reference floor, in-process and cross-process.

    python benchmarks/bench_realtime.py                       # --rt try, 3 runs each, 3 s
    python benchmarks/bench_realtime.py --runs 5 --rt require --placement process
    python benchmarks/bench_realtime.py --checkout ../baseline   # runs alternate with it

Each run is a whole ``hil-bench run`` command on ``scenarios/realtime_contact.yaml``:
the in-process emulator on python-can's ``virtual`` bus, and ``--emulator process``
over ``udp_multicast`` under ``--isolate`` (a private network namespace: never
outside one); ``thread-bare`` is the in-process case with no writer at all (no
recording, no traffic log), ``thread-log`` with the traffic log alone and ``thread-rec``
with the recording alone, through the library: which writer costs the loop what.
With ``--checkout``, every run of this checkout is followed by the same run of each
other checkout (``PYTHONPATH``), so a shared machine's load hits them alike.
The bench's send lateness is set beside the floor's (a bare sleep-loop process on the
loop's CPU, one priority above it, running during the run). Goals (issue 13):
p99 ≤ 1.1 × the floor's p99, and p99 ≤ 150 µs when the machine is idle; the load
average is printed with each run, since "idle" is the machine's, not ours.

An independent witness: where ``cyclictest`` (rt-tests) is installed, it runs
beside each whole command, with the same policy and priority and the run's
period (``-m -p 80 -i 1000 -q -h 30000``, unpinned, as one would run it by
hand), and its p99 and max from the histogram go into the same row. When the
bench and the floor are late while cyclictest was too, the machine was
stalling; when cyclictest is low and the bench high, the bench is at fault.
It covers the whole command (start-up too), and at the same priority the
bench's own FIFO threads can delay it: an upper bound of the machine's own.
Nothing here needs it.
Prints a Markdown table; a benchmark, not a test: nothing here asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "realtime_contact.yaml"
PLACEMENTS = {
    "thread": [],
    "process": ["--isolate", "--emulator", "process", "--interface", "udp_multicast"],
}
# the in-process emulator through the library, with a chosen set of writers: what each
# writer costs the loop
WRITERS = {"thread-bare": (False, None), "thread-log": (False, ".log"), "thread-rec": (True, None)}
LIBRARY_RUN = """
import json, sys
from pathlib import Path
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario
out, rt, duration_s, scenario, recording, canlog = sys.argv[1:]
opts = RunOptions(
    out_dir=Path(out) / "lib", recording=recording == "1", canlog=canlog or None, rt=rt,
    duration_s=float(duration_s),
)
run_scenario(load_scenario(scenario), opts)
"""


def start_witness(rt: str) -> subprocess.Popen[str] | None:
    """``cyclictest`` beside the run, at the scenario's policy and priority (None: absent)."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    sc = yaml.safe_load(SCENARIO.read_text())
    prio = sc["host"]["realtime"]["priority"] if rt != "off" else 0
    policy = ["--policy", sc["host"]["realtime"]["policy"]] if rt != "off" else []
    cmd = [exe, "-m", "-q", "-h", "30000", "-i", str(sc["period_us"]), "-p", str(prio), *policy]
    # -D: a cap only; the run's end stops it (SIGINT: it prints its histogram)
    cmd += ["-D", "600"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def stop_witness(proc: subprocess.Popen[str] | None) -> tuple[float | None, float | None]:
    """(p99 µs, max µs) from cyclictest's histogram (1 µs buckets; an overflow counts as 30 ms)."""
    if proc is None:
        return None, None
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return None, None
    return histogram_p99_max(out)


def histogram_p99_max(text: str) -> tuple[float | None, float | None]:
    counts: list[tuple[int, int]] = []
    overflow, top = 0, None
    for line in text.splitlines():
        if line.startswith("# Histogram Overflows:"):
            overflow = sum(int(w) for w in line.split(":", 1)[1].split())
        elif line.startswith("# Max Latencies:"):
            top = max(int(w) for w in line.split(":", 1)[1].split())
        elif line[:1].isdigit():
            words = line.split()
            counts.append((int(words[0]), sum(int(w) for w in words[1:])))
    total = sum(c for _, c in counts) + overflow
    if total == 0:
        return None, None
    seen = 0
    for us, c in counts:
        seen += c
        if seen >= 0.99 * total:
            return float(us), float(top) if top is not None else None
    return 30000.0, float(top) if top is not None else None


def one_run(checkout: Path, placement: str, rt: str, duration_s: float) -> dict[str, object]:
    scenario = str(checkout / SCENARIO.relative_to(ROOT))
    with tempfile.TemporaryDirectory() as out:
        load = os.getloadavg()[0]
        if placement in WRITERS:
            recording, canlog = WRITERS[placement]
            args = [out, rt, str(duration_s), scenario, "1" if recording else "0", canlog or ""]
            cmd = [sys.executable, "-c", LIBRARY_RUN, *args]
        else:
            cmd = [sys.executable, "-m", "hil_bench", "run", scenario, "--rt", rt]
            cmd += ["--duration", str(duration_s), "--out", out, "-q", *PLACEMENTS[placement]]
        env = {**os.environ, "PYTHONPATH": str(checkout)}
        # ``-c`` and ``-m`` put the working directory first on sys.path
        witness = start_witness(rt)
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=checkout, env=env)
        finally:
            ct_p99, ct_max = stop_witness(witness)
        reports = sorted(Path(out).glob("*/report.json"))
        if not reports:
            return {"placement": placement, "error": proc.stderr.strip()[-200:], "load": load}
        rep = json.loads(reports[0].read_text())
    t = rep["timing"]
    ref = (t.get("reference") or {}).get("lateness_us") or {}
    lat = t["lateness_us"] or {}
    g = rep["host"]["realtime"]
    return {
        "placement": placement,
        "load": load,
        "granted": f"{g['policy'] or 'normal'} {g['priority'] or ''}".strip(),
        "p99": lat.get("p99"),
        "floor_p99": ref.get("p99"),
        "max": lat.get("max"),
        "floor_max": ref.get("max"),
        "missed": t["missed_deadlines"],
        "aborted": rep["abort_reason"],
        "ct_p99": ct_p99,
        "ct_max": ct_max,
    }


def _ratio(a: object, b: object) -> str:
    if not isinstance(a, (int, float)) or not isinstance(b, (int, float)) or b <= 0:
        return "–"
    return f"{a / b:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=3.0, help="seconds per run")
    ap.add_argument("--rt", choices=["off", "try", "require"], default="try")
    ap.add_argument("--placement", choices=[*PLACEMENTS, *WRITERS, "all"], default="all")
    ap.add_argument("--checkout", type=Path, action="append", default=[])
    args = ap.parse_args()
    places = [*PLACEMENTS, *WRITERS] if args.placement == "all" else [args.placement]
    checkouts = [ROOT, *(c.resolve() for c in args.checkout)]
    print(f"`{' '.join(sys.argv)}`, {args.duration:g} s per run, --rt {args.rt}:\n")
    print(
        "| checkout | emulator | run | load avg | granted | p99 µs | floor p99 µs | p99 / floor | "
        "max µs | floor max µs | cyclictest p99 / max µs | missed | aborted |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for place in places:
        for k in range(args.runs):
            for c in checkouts:
                _row(c, place, k, one_run(c, place, args.rt, args.duration))
    return 0


def _row(checkout: Path, place: str, k: int, r: dict[str, object]) -> None:
    head = f"| {checkout.name} | {place} | {k + 1} | {r['load']:.1f} |"
    if "error" in r:
        print(f"{head} error: {r['error']} ||||||||", flush=True)
        return
    ct = "–" if r["ct_p99"] is None else f"{r['ct_p99']:g} / {r['ct_max']:g}"
    print(
        f"{head} {r['granted']} | {r['p99']} | "
        f"{r['floor_p99']} | {_ratio(r['p99'], r['floor_p99'])} | {r['max']} | "
        f"{r['floor_max']} | {ct} | {r['missed']} | {r['aborted'] or 'no'} |",
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
