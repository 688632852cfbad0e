"""Real-time lateness against the concurrent reference floor, in-process and cross-process.

    python benchmarks/bench_realtime.py                       # --rt try, 3 runs each, 3 s
    python benchmarks/bench_realtime.py --runs 5 --rt require --placement process
    python benchmarks/bench_realtime.py --checkout ../baseline   # runs alternate with it
    python benchmarks/bench_realtime.py --arm host.realtime.tick_clearance=false

Each run is a whole ``hil-bench run`` command on ``scenarios/realtime_contact.yaml``:
the in-process emulator on python-can's ``virtual`` bus, and ``--emulator process``
over ``udp_multicast`` under ``--isolate`` (a private network namespace: never
outside one); ``thread-bare`` is the in-process case with no writer at all (no
recording, no traffic log), ``thread-log`` with the traffic log alone and ``thread-rec``
with the recording alone, through the library: which writer costs the loop what.
With ``--checkout``, every run of this checkout is followed by the same run of each
other checkout (``PYTHONPATH``), so a shared machine's load hits them alike; with
``--arm KEY=VALUE``, by the same run of this checkout with that scenario value set
(an A/B of one setting, e.g. the loop's placement clear of the kernel's tick).
The bench's send lateness is set beside the floor's (a bare sleep-loop process on the
loop's CPU, one priority above it, running during the run). Goals (issue 13):
p99 ≤ 1.1 × the floor's p99, and p99 ≤ 150 µs when the machine is idle; the load
average is printed with each run, since "idle" is the machine's, not ours.
Beside the ratio, the same run's loop cycles and floor ticks later than 5, 20, 50, 100,
300 and 1000 µs are counted: a paired comparison that a p99 of 2 µs moving by one
microsecond does not swing, and that tells a stall of the machine (both late) from
lateness of the bench's own (the loop late, the floor not). The loop's cycles and the
floor's ticks 5-50 µs late are also counted by their index mod 4: one residue far above
the others is a disturbance every 4 ms at a fixed phase (the kernel's tick), two of
them one every 2 ms. A summary per checkout and
placement follows the table: the median ratio, how many runs meet each goal, the p99
of all runs' cycles pooled against the same of the floor's ticks (a run's p99 is
decided by a few dozen cycles; pooled, by many runs), and the counts summed over the
runs.

An independent witness, off by default: with ``--witness pinned`` (on a CPU that is
not the loop's) or ``loose`` (anywhere, as one would run it by hand), ``cyclictest``
(rt-tests) runs beside each whole command with the same policy and priority and the
run's period (``-m -p 80 -i 1000 -q -h 30000``), and its p99 and max from the
histogram go into the same row: when the bench and the floor are late while
cyclictest was too, the machine was stalling. Off by default because it perturbs
what it witnesses: beside a bare 1 kHz sleep loop on the loop's CPU (a one-off probe),
a loose cyclictest at the loop's priority made every second cycle of that loop 5-50 µs
late in some runs, and in none without it; pinned to the other CPU, less. The floor
tells a stall from the bench's own lateness without it (both late, or only the loop).
The null, with ``--null`` (each run followed by one) or ``--placement bare``: the
bench's arrangement with none of its work, a bare sleep loop on the product's own pieces
(the scenario's policy, priority and CPU, the tick measured and placed clear of, the
pacer on the bench's clock) with the concurrent floor beside it as in a run. A bench
that adds no lateness of its own gets the null's ratio, and on this VM that was not 1.00
(the README's figures). A last table gives each placement's pooled ratio over the
null's, from the same minutes.
Prints a Markdown table; a benchmark, not a test: nothing here asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from hil_bench.bus.isolation import ENV_FLAG, isolated_argv
from hil_bench.run.realtime import RtSettings, plan_cpus

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "realtime_contact.yaml"
PLACEMENTS = {
    "thread": [],
    # under ``isolated_argv`` (what ``--isolate`` does, around the driver below)
    "process": ["--emulator", "process", "--interface", "udp_multicast"],
}
# the in-process emulator through the library, with a chosen set of writers: what each
# writer costs the loop
WRITERS = {"thread-bare": (False, None), "thread-log": (False, ".log"), "thread-rec": (True, None)}
THRESHOLDS_US = (5, 20, 50, 100, 300, 1000)
SCENARIO_S = float(yaml.safe_load(SCENARIO.read_text())["duration_s"])  # its own length
# What both drivers below count, in the child: the floor's samples kept as it stops
# (``seen``), and ``paired``: the loop's cycles and the floor's ticks inside the loop's
# span beyond each threshold, 5-50 µs late by index mod 4, and every one for the pool.
PAIRED = """
import numpy as np
from hil_bench.run import floor as _floor
seen = {}
_stop = _floor.ReferenceFloor.stop
def _kept_stop(self, *a, **k):
    seen["floor"] = _stop(self, *a, **k)
    return seen["floor"]
_floor.ReferenceFloor.stop = _kept_stop
def paired(every, span, t0_ns, period_ns, thresholds):
    # (counts, the floor's lateness µs inside ``span`` or None); ``every``: each cycle's
    # lateness µs by its index, NaN where none (a skipped or stalled cycle)
    late = every[~np.isnan(every)]
    # cycles 5-50 µs late by their index mod 4: one residue far above the others is a
    # disturbance every 4 ms at a fixed phase (a 250 Hz tick's period); two, every 2 ms
    out = {
        "loop": [int((late > t).sum()) for t in thresholds],
        "by4": np.bincount(np.flatnonzero((every > 5) & (every < 50)) % 4, minlength=4).tolist(),
        "raw_loop": [round(float(x), 2) for x in late],
        "floor": None, "floor_by4": None, "raw_floor": None,
    }
    ticks = seen.get("floor")
    if ticks is None or span is None:
        return out, None
    ref = np.array(ticks.window_us(*span))
    out["floor"] = [int((ref > t).sum()) for t in thresholds]
    out["raw_floor"] = [round(float(x), 2) for x in ref]
    if t0_ns is not None:  # the floor's ticks 5-50 µs late by the loop's cycle they follow
        fd = np.array(ticks.deadline_ns, dtype=np.int64)
        fl = np.array(ticks.lateness_ns, dtype=np.int64) / 1000
        inside = (fd >= span[0]) & (fd <= span[1])
        after = ((fd[inside] - t0_ns) // period_ns) % 4
        hit = (fl[inside] > 5) & (fl[inside] < 50)
        out["floor_by4"] = np.bincount(after[hit], minlength=4).tolist()
    return out, ref
"""
# Each run goes through this driver: the command line (``cli``) or the library (``lib``),
# with the loop's per-cycle lateness and the floor's ticks inside the loop's span kept
# (wrapping public methods only, so that any checkout can be measured), and the cycles
# beyond each threshold counted for both: a paired comparison of the same run, beside
# the p99 ratio, that single microseconds at a p99 of 2 µs do not swing.
DRIVER = (
    PAIRED
    + """
import json, sys, time
from contextlib import contextmanager
from pathlib import Path
from hil_bench.run import floor, runner
counts, how, *argv = sys.argv[1:]
thresholds = json.loads(counts)["thresholds_us"]
beside, run = floor.ConcurrentFloor.beside, runner.Runner.run
@contextmanager
def spanned(self, *a, **k):
    with beside(self, *a, **k):
        start = time.monotonic_ns()
        try:
            yield
        finally:
            seen["span"] = (start, time.monotonic_ns())
def counted(self):
    result = run(self)
    pacer = self.pacer
    out, _ = paired(
        result.trace.column("lateness_us"), seen.get("span"),
        pacer.t0_ns if pacer is not None else None,
        pacer.period_ns if pacer is not None else None, thresholds,
    )
    out["stale"] = int((result.trace.column("fresh") == 0).sum())  # cycles on an old answer
    # which cycle mod 4 the kernel's tick steps in, and how far after its deadline: the
    # grid is measured here, after the run (it is fixed), for checkouts without the module
    try:
        from hil_bench.run.tick import measure
        grid = measure()
    except ImportError:
        grid = "no hil_bench.run.tick"
    if not isinstance(grid, str) and pacer is not None:
        for r in range(max(grid.period_ns // pacer.period_ns, 1)):
            x = (grid.start_ns - pacer.t0_ns - r * pacer.period_ns) % grid.period_ns
            if x < pacer.period_ns:
                out["tick_cycle"] = [r, round(x / 1000, 1)]
    Path(json.loads(counts)["out"]).write_text(json.dumps(out))
    return result
floor.ConcurrentFloor.beside = spanned
runner.Runner.run = counted
if how == "cli":
    from hil_bench.cli import main
    main(argv, prog_name="hil-bench")
else:
    from hil_bench.scenario.schema import load_scenario
    out, rt, duration_s, scenario, recording, canlog, sets = argv
    sets = json.loads(sets)
    sc = load_scenario(scenario, sets)
    if float(duration_s) > sc.duration_s:  # longer: the scenario's own length, set
        sc, shorter = load_scenario(scenario, [*sets, f"duration_s={duration_s}"]), None
    else:  # shorter: as --duration does (a shortened run, its checks not judged)
        shorter = float(duration_s)
    runner.run_scenario(sc, runner.RunOptions(
        out_dir=Path(out) / "lib", recording=recording == "1", canlog=canlog or None, rt=rt,
        duration_s=shorter,
    ))
"""
)

# The null: the bench's arrangement with none of its work. A bare sleep loop on the
# product's pieces (the scenario's policy, priority and CPU through ``realtime_loop``, the
# tick measured and placed clear of, the Pacer on the bench's clock) with the concurrent
# floor beside it as in a run: what p99 / floor this machine gives when the "bench" adds
# nothing. Its spread is the noise any bench's ratio is read against.
BARE = (
    PAIRED
    + """
import json, sys, time
from types import SimpleNamespace as NS
from hil_bench.checks.timing import lateness_summary, vs_floor_checks
from hil_bench.core.clock import MonotonicClock
from hil_bench.run.pacer import Pacer
from hil_bench.run.realtime import RtSettings, loop_cpu, measure_tick, realtime_loop
from hil_bench.run.tick import TickGrid, place
from hil_bench.scenario.schema import load_scenario
counts, scenario, rt, duration_s, sets = sys.argv[1:]
c = json.loads(counts)
sc = load_scenario(scenario, json.loads(sets))
r = sc.host.realtime
settings = RtSettings.of(r, rt)
clock, period = MonotonicClock(), sc.period_us * 1000
floor = _floor.ConcurrentFloor(period_us=sc.period_us, policy=r.policy if rt != "off" else "normal",
                               priority=r.priority if rt != "off" else 0, spin_ns=clock.spin_ns,
                               enabled=True, cpu=loop_cpu(settings))
grid = measure_tick(settings) if rt != "off" and r.tick_clearance else "not measured"
try:  # the floor's process ends on every path, as the runner ends it
    floor.start()
    n = int(float(duration_s) * 1e9 / period)
    late = np.zeros(n)
    with realtime_loop(settings) as granted:
        t0, placed = clock.now_ns() + period, grid
        if isinstance(grid, TickGrid):
            t0, placed = place(t0, period, grid, floor.offset_ns, clock.now_ns())
        tick = placed if isinstance(placed, str) else "/".join(
            f"{x / 1000:.1f}" for x in placed.after_deadline_ns)
        pacer = Pacer(clock, period, t0, realtime=True)
        with floor.beside(t0):
            start = time.monotonic_ns()
            for k in range(n):
                deadline, woke = pacer.wait(k)
                late[k] = (woke - deadline) / 1000
            end = time.monotonic_ns()
    floor.reference()
finally:
    floor.close()
out, ref = paired(late, (start, end), t0, period, c["thresholds_us"])
ref = ref if ref is not None else np.zeros(0)
def p(x, q):
    return round(float(np.percentile(x, q)), 2) if x.size else None
# judged as the scenario judges a run: its own timing checks against the floor
judged = vs_floor_checks(
    NS(lateness=lateness_summary(late, sc.period_us),
       reference=NS(lateness=lateness_summary(ref, sc.period_us)) if ref.size else None),
    sc.expect.timing, realtime=True,
) if sc.expect.timing is not None else []
out.update({
    "vs_floor_failed": [ch.name.split(".")[1].split("_")[0] for ch in judged if not ch.passed],
    "granted": f"{granted.policy or 'normal'} {granted.priority or ''}".strip(), "cycles": n,
    "p99": p(late, 99), "floor_p99": p(ref, 99), "max": p(late, 100), "floor_max": p(ref, 100),
    "tick": tick,
})
with open(c["out"], "w") as f:
    f.write(json.dumps(out))
"""
)


def bare_run(
    checkout: Path, rt: str, duration_s: float, sets: list[str], witness: str
) -> dict[str, object]:
    """One run of the null (``BARE``): a row like ``one_run``'s, with no bench in it (and
    the same witness beside it as the bench's runs, which it perturbs alike)."""
    scenario = str(checkout / SCENARIO.relative_to(ROOT))
    with tempfile.TemporaryDirectory() as out:
        load = os.getloadavg()[0]
        counts_file = Path(out) / "counts.json"
        counts = json.dumps({"thresholds_us": THRESHOLDS_US, "out": str(counts_file)})
        cmd = [sys.executable, "-c", BARE, counts, scenario, rt, str(duration_s), json.dumps(sets)]
        env = {**os.environ, "PYTHONPATH": str(checkout)}
        beside = start_witness(rt, witness)
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=checkout, env=env)
        finally:
            ct_p99, ct_max = stop_witness(beside)
        if not counts_file.exists():
            return {"placement": "bare", "error": proc.stderr.strip()[-200:], "load": load}
        b = json.loads(counts_file.read_text())
    row: dict[str, object] = {"placement": "bare", "load": load, **b}
    row.update(late_loop=b["loop"], late_floor=b["floor"], stale="–", tick_cycle=None)
    row.update(rtt_p50="–", loop_p50="–", missed="–", aborted=None, ct_p99=ct_p99, ct_max=ct_max)
    return row


def start_witness(rt: str, where: str) -> subprocess.Popen[str] | None:
    """``cyclictest`` beside the run, at the scenario's policy and priority, on a CPU that
    is not the loop's (``where`` "pinned"), anywhere ("loose"); None: absent, or "off"."""
    exe = shutil.which("cyclictest")
    if exe is None or where == "off":
        return None
    sc = yaml.safe_load(SCENARIO.read_text())
    prio = sc["host"]["realtime"]["priority"] if rt != "off" else 0
    policy = ["--policy", sc["host"]["realtime"]["policy"]] if rt != "off" else []
    cmd = [exe, "-m", "-q", "-h", "30000", "-i", str(sc["period_us"]), "-p", str(prio), *policy]
    if where == "pinned":  # where a child emulator would go: another CPU than the loop's
        loop_cpu = sc["host"]["realtime"].get("loop_cpu")
        other = plan_cpus(RtSettings(loop_cpu=loop_cpu), os.sched_getaffinity(0))[1]
        if other is None:
            return None  # one CPU: a witness there would be on the loop's
        cmd += ["-a", str(other)]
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


def one_run(
    checkout: Path, placement: str, rt: str, duration_s: float, sets: list[str], witness: str
) -> dict[str, object]:
    scenario = str(checkout / SCENARIO.relative_to(ROOT))
    with tempfile.TemporaryDirectory() as out:
        load = os.getloadavg()[0]
        counts_file = Path(out) / "counts.json"
        counts = json.dumps({"thresholds_us": THRESHOLDS_US, "out": str(counts_file)})
        if placement in WRITERS:
            recording, canlog = WRITERS[placement]
            args = [out, rt, str(duration_s), scenario, "1" if recording else "0", canlog or ""]
            args.append(json.dumps(sets))
            cmd = [sys.executable, "-c", DRIVER, counts, "lib", *args]
        else:
            cmd = [sys.executable, "-c", DRIVER, counts, "cli", "run", scenario, "--rt", rt]
            # ``--duration`` only shortens a run; a longer one is the scenario's own length, set
            longer = duration_s > SCENARIO_S
            cmd += (
                ["--set", f"duration_s={duration_s:g}"]
                if longer
                else ["--duration", str(duration_s)]
            )
            cmd += ["--out", out, "-q", *PLACEMENTS[placement]]
            cmd += [w for kv in sets for w in ("--set", kv)]
        env = {**os.environ, "PYTHONPATH": str(checkout)}
        if placement == "process":  # udp_multicast: never outside a private namespace
            cmd, env = isolated_argv(cmd), {**env, ENV_FLAG: "1"}
        # ``-c`` and ``-m`` put the working directory first on sys.path
        beside = start_witness(rt, witness)
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=checkout, env=env)
        finally:
            ct_p99, ct_max = stop_witness(beside)
        reports = sorted(Path(out).glob("*/report.json"))
        if not reports:
            return {"placement": placement, "error": proc.stderr.strip()[-200:], "load": load}
        rep = json.loads(reports[0].read_text())
        paired = json.loads(counts_file.read_text()) if counts_file.exists() else {}
    t = rep["timing"]
    vs_floor = [c for c in rep.get("checks", []) if c["name"].endswith("_lateness_vs_floor")]
    ref = (t.get("reference") or {}).get("lateness_us") or {}
    lat = t["lateness_us"] or {}
    g = rep["host"]["realtime"]
    after = g.get("tick_after_deadline_us")  # absent before the tick's placement
    tick = "/".join(f"{x:g}" for x in after) if after else (g.get("tick_note") or "–")
    return {
        "placement": placement,
        "load": load,
        "granted": f"{g['policy'] or 'normal'} {g['priority'] or ''}".strip(),
        "cycles": t.get("cycles"),
        "p99": lat.get("p99"),
        "floor_p99": ref.get("p99"),
        "max": lat.get("max"),
        "floor_max": ref.get("max"),
        "raw_loop": paired.get("raw_loop"),
        "raw_floor": paired.get("raw_floor"),
        "late_loop": paired.get("loop"),
        "late_floor": paired.get("floor"),
        "stale": paired.get("stale"),
        "by4": paired.get("by4"),
        "floor_by4": paired.get("floor_by4"),
        "tick_cycle": paired.get("tick_cycle"),
        "tick": tick,
        "rtt_p50": (t.get("round_trip_us") or {}).get("p50"),
        "loop_p50": (t.get("loop_us") or {}).get("p50"),
        "missed": t["missed_deadlines"],
        "aborted": rep["abort_reason"],
        "ct_p99": ct_p99,
        "ct_max": ct_max,
        "vs_floor_failed": [
            c["name"].split(".")[1].split("_")[0] for c in vs_floor if not c["passed"]
        ]
        if vs_floor
        else None,
    }


def _ratio(a: object, b: object) -> str:
    if not isinstance(a, (int, float)) or not isinstance(b, (int, float)) or b <= 0:
        return "–"
    return f"{a / b:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument(
        "--duration", type=float, default=3.0, help="seconds per run (the scenario's duration_s)"
    )
    ap.add_argument("--rt", choices=["off", "try", "require"], default="try")
    ap.add_argument("--placement", choices=[*PLACEMENTS, *WRITERS, "bare", "all"], default="all")
    ap.add_argument("--checkout", type=Path, action="append", default=[])
    ap.add_argument(
        "--arm",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="also run this checkout with this scenario value set (repeat for one arm of several)",
    )
    ap.add_argument(
        "--witness",
        choices=["pinned", "loose", "off"],
        default="off",
        help="cyclictest beside each run: on another CPU than the loop's, anywhere, or none",
    )
    ap.add_argument(
        "--null",
        action="store_true",
        help="follow every run with one of the null (a bare sleep loop beside the floor)",
    )
    args = ap.parse_args()
    places = [*PLACEMENTS, *WRITERS] if args.placement == "all" else [args.placement]
    checkouts: list[tuple[Path, str, list[str]]] = [(ROOT, ROOT.name, [])]
    if args.arm:
        checkouts.append((ROOT, f"{ROOT.name} {' '.join(args.arm)}", list(args.arm)))
    checkouts += [(c.resolve(), c.resolve().name, []) for c in args.checkout]
    late = "/".join(str(t) for t in THRESHOLDS_US)
    print(
        f"`{' '.join(sys.argv)}`, {args.duration:g} s per run, --rt {args.rt}, "
        f"cyclictest {args.witness}:\n"
    )
    heads = [
        "checkout", "emulator", "run", "load avg", "granted", "cycles", "p99 µs",
        "floor p99 µs", "p99 / floor", "max µs", "floor max µs", f"loop cycles > {late} µs",
        f"floor ticks > {late} µs", "stale cycles", "round trip p50 µs", "loop p50 µs",
        "cyclictest p99 / max µs", "missed", "aborted", "loop cycles 5–50 µs late, by cycle mod 4",
        "floor ticks 5–50 µs late, by tick mod 4", "tick step after deadline µs",
        "tick in cycle mod 4, µs after its deadline",
    ]  # fmt: skip
    print("| " + " | ".join(heads) + " |")
    print("|---" * len(heads) + "|")
    rows: dict[tuple[str, str], list[dict[str, object]]] = {}
    for place in places:
        for k in range(args.runs):
            for path, name, sets in checkouts:
                r = (
                    bare_run(path, args.rt, args.duration, sets, args.witness)
                    if place == "bare"
                    else one_run(path, place, args.rt, args.duration, sets, args.witness)
                )
                rows.setdefault((name, place), []).append(r)
                _row(name, place, k, r)
            if args.null and place != "bare":  # the null of these minutes: this placement's
                r = bare_run(ROOT, args.rt, args.duration, [], args.witness)
                rows.setdefault((ROOT.name, f"bare/{place}"), []).append(r)
                _row(ROOT.name, f"bare/{place}", k, r)
    print(f"\n| checkout | emulator | runs | load avg | median p99 / floor | ≤ 1.1 × floor | "
          "pooled p99 / floor p99 µs (all runs' cycles and ticks) | "
          f"p99 ≤ 150 µs | loop cycles > {late} µs (sum) | floor ticks > {late} µs (sum) | "
          "stale cycles (sum) | median round trip p50 µs | median loop p50 µs | "
          "runs the scenario's checks against the floor fail |")  # fmt: skip
    print("|---" * 14 + "|")
    for (name, place), runs in rows.items():
        _summary(name, place, [r for r in runs if "error" not in r])
    _against_null(rows)
    return 0


def _num(v: object) -> float | None:
    return float(v) if isinstance(v, (int, float)) else None


def _median(values: list[float | None]) -> str:
    v = sorted(x for x in values if x is not None)
    return f"{statistics.median(v):.2f}" if v else "–"


def _counts(c: object) -> str:
    return "/".join(str(n) for n in c) if isinstance(c, list) else "–"


def _summed(runs: list[dict[str, object]], key: str) -> str:
    lists = [r[key] for r in runs if isinstance(r[key], list)]
    return _counts([sum(col) for col in zip(*lists, strict=True)]) if lists else "–"


def _pooled_p99s(runs: list[dict[str, object]]) -> tuple[float, float] | None:
    """The p99 of every run's cycles together, and the same of the floor's ticks. A 3 s
    run's p99 is its 30th-latest cycle, and at a p99 of 2 µs one cluster of 30 cycles a
    few microseconds late, which this VM gives the loop and the floor alike in different
    runs, decides a run's ratio; pooled, it does not."""
    pairs = [(r["raw_loop"], r["raw_floor"]) for r in runs if "error" not in r]
    loop = [x for a, b in pairs if isinstance(a, list) and isinstance(b, list) for x in a]
    ref = [x for a, b in pairs if isinstance(a, list) and isinstance(b, list) for x in b]
    if not loop or not ref:
        return None
    return float(np.percentile(loop, 99)), float(np.percentile(ref, 99))


def _pooled(runs: list[dict[str, object]]) -> str:
    """``_pooled_p99s`` and their ratio, for the summary."""
    pooled = _pooled_p99s(runs)
    if pooled is None:
        return "–"
    p, f = pooled
    return f"{p:.2f} / {f:.2f} = **{p / f:.2f}**" if f > 0 else f"{p:.2f} / {f:.2f}"


def _against_null(rows: dict[tuple[str, str], list[dict[str, object]]]) -> None:
    """Each placement's pooled ratio over that of the null run after each of its runs:
    what the bench adds beyond what a bench that does nothing gets, in the same minutes."""
    lines = []
    for (name, place), runs in rows.items():
        null, b = rows.get((ROOT.name, f"bare/{place}")), _pooled_p99s(runs)
        n = _pooled_p99s(null) if null else None
        if b is None or n is None or b[1] <= 0 or n[1] <= 0:
            continue
        bench, base = b[0] / b[1], n[0] / n[1]
        lines.append(f"| {name} | {place} | {bench:.2f} | {base:.2f} | **{bench / base:.2f}** |")
    if lines:  # ``--placement bare`` alone: nothing to set over it
        print("\n| checkout | emulator | pooled p99 / floor | the null's | over the null's |")
        print("|---" * 5 + "|")
        print("\n".join(lines))


def _summary(name: str, place: str, runs: list[dict[str, object]]) -> None:
    """One line per checkout and placement: the goals' counts, and the paired counts summed."""
    ratios = [
        p / f
        for p, f in ((_num(r["p99"]), _num(r["floor_p99"])) for r in runs)
        if p is not None and f is not None and f > 0
    ]
    p99s = [_num(r["p99"]) for r in runs]
    loads = [float(r["load"]) for r in runs]  # type: ignore[arg-type]
    span = f"{min(loads):.1f}–{max(loads):.1f}" if loads else "–"
    print(
        f"| {name} | {place} | {len(runs)} | {span} | {_median(list(ratios))} | "
        f"{sum(x <= 1.1 for x in ratios)} of {len(ratios)} | {_pooled(runs)} | "
        f"{sum(p is not None and p <= 150 for p in p99s)} of {len(runs)} | "
        f"{_summed(runs, 'late_loop')} | {_summed(runs, 'late_floor')} | "
        f"{sum(int(r['stale']) for r in runs if isinstance(r['stale'], int))} | "
        f"{_median([_num(r['rtt_p50']) for r in runs])} | "
        f"{_median([_num(r['loop_p50']) for r in runs])} | {_judged(runs)} |",
        flush=True,
    )


def _judged(runs: list[dict[str, object]]) -> str:
    """How many runs the scenario's own timing checks against the floor would fail
    (``expect.timing.*_lateness_vs_floor``, the floor taken as at least its resolution)."""
    failed = [r.get("vs_floor_failed") for r in runs]
    known = [f for f in failed if isinstance(f, list)]
    if not known:
        return "–"
    p99 = sum("p99" in f for f in known)
    top = sum("max" in f for f in known)
    return f"{sum(bool(f) for f in known)} of {len(known)} (p99 {p99}, max {top})"


def _row(name: str, place: str, k: int, r: dict[str, object]) -> None:
    head = f"| {name} | {place} | {k + 1} | {r['load']:.1f} |"
    if "error" in r:
        print(f"{head} error: {r['error']} " + "|" * 19, flush=True)
        return
    ct = "–" if r["ct_p99"] is None else f"{r['ct_p99']:g} / {r['ct_max']:g}"
    print(
        f"{head} {r['granted']} | {r['cycles']} | {r['p99']} | "
        f"{r['floor_p99']} | {_ratio(r['p99'], r['floor_p99'])} | {r['max']} | "
        f"{r['floor_max']} | {_counts(r['late_loop'])} | {_counts(r['late_floor'])} | "
        f"{r['stale']} | {r['rtt_p50']} | {r['loop_p50']} | {ct} | {r['missed']} | "
        f"{r['aborted'] or 'no'} | {_counts(r['by4'])} | {_counts(r['floor_by4'])} | "
        f"{r['tick']} | {_counts(r['tick_cycle'])} |",
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
