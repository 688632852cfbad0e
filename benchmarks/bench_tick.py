"""What the kernel's scheduler tick costs a real-time deadline, by where the deadline falls.

    python benchmarks/bench_tick.py                  # 16 s on the last CPU, SCHED_FIFO 81
    python benchmarks/bench_tick.py --cpu 0 --cycles 8000 --spin-us 200

A sleep-then-spin loop on the bench's own clock (``MonotonicClock``: the loop's and
the floor's) runs at a period a little longer than 1 ms (1003 µs), so that its
deadlines sweep every phase of the tick (``hil_bench.run.tick.measure`` gives the
tick's grid, measured before and after). Each deadline's lateness is binned by
where it falls relative to the tick's start: a bin far above the others is the
phase ``hil_bench.run.tick`` keeps the loop's deadlines away from. Lateness here is
what the loop's ``lateness_us`` is: the wake-up after the deadline, once spun to.
Prints a Markdown table; a benchmark, not a test: nothing here asserts.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
from typing import Any

import numpy as np

from hil_bench.core.clock import MonotonicClock
from hil_bench.run.tick import measure


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cpu", type=int, default=None, help="default: the last allowed CPU")
    ap.add_argument("--period-us", type=int, default=1003)
    ap.add_argument("--cycles", type=int, default=16000)
    ap.add_argument("--spin-us", type=int, default=200)
    ap.add_argument("--priority", type=int, default=81, help="SCHED_FIFO priority; 0: normal")
    ap.add_argument("--fine-us", type=int, default=10, help="bin width near the tick's start")
    ap.add_argument("--wide-us", type=int, default=50, help="bin width over the whole period")
    args = ap.parse_args()
    cpu = args.cpu if args.cpu is not None else sorted(os.sched_getaffinity(0))[-1]
    os.sched_setaffinity(0, {cpu})
    policy = "normal"
    if args.priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            policy = f"SCHED_FIFO {args.priority}"
        except OSError as exc:
            print(f"SCHED_FIFO refused ({exc}): at normal priority", file=sys.stderr)
    gc.disable()
    tick = measure()
    if isinstance(tick, str):
        print(f"no tick to measure against: {tick}")
        return 1
    clock = MonotonicClock(spin_ns=args.spin_us * 1000)
    period = args.period_us * 1000
    deadline = np.zeros(args.cycles, np.int64)
    woke = np.zeros(args.cycles, np.int64)
    t0 = clock.now_ns() + period
    for k in range(args.cycles):
        d = t0 + k * period
        clock.sleep_until(d)
        woke[k] = clock.now_ns()
        deadline[k] = d
    after = measure()
    late_us = (woke - deadline) / 1000
    moved = (
        None if isinstance(after, str) else _circ(after.start_ns - tick.start_ns, tick.period_ns)
    )
    drift = "?" if moved is None else f"{moved / 1000:+.1f}"
    print(
        f"CPU {cpu}, {policy}, period {args.period_us} µs, spin {args.spin_us} µs, "
        f"{args.cycles} cycles; tick every {tick.period_ns / 1000:g} µs, its phase "
        f"moved {drift} µs over the run (samples {tick.spread_ns / 1000:.0f} µs apart)"
    )
    # where each deadline falls after the tick's start, in (-period/2, period/2]
    rel_us = _circ(deadline - tick.start_ns, tick.period_ns) / 1000
    p50, p99 = np.percentile(late_us, 50), np.percentile(late_us, 99)
    print(f"\noverall: p50 {p50:.1f} µs, p99 {p99:.1f} µs\n")
    print(
        "| deadline − tick start (µs) | cycles | 5–50 µs late | > 50 µs late | median (µs) "
        "| p90 (µs) |"
    )
    print("|---|---|---|---|---|---|")
    edges = list(range(-200, 100, args.fine_us))
    for lo in edges:
        _row(f"{lo} … {lo + args.fine_us}", late_us[(rel_us >= lo) & (rel_us < lo + args.fine_us)])
    far = (rel_us < -200) | (rel_us >= 100)
    _row("elsewhere (outside -200 … 100)", late_us[far])
    # every phase of the tick's period, coarser: another periodic disturbance shows too
    width = args.wide_us
    print(f"\nAll phases, {width} µs bins: deadline − tick start (µs): 5–50 µs late / cycles")
    phase_us = ((deadline - tick.start_ns) % tick.period_ns) / 1000
    cells = []
    for lo in range(0, tick.period_ns // 1000, width):
        s = late_us[(phase_us >= lo) & (phase_us < lo + width)]
        hits = int(np.sum((s > 5) & (s <= 50)))
        cells.append(f"{lo:>5}:{hits:>3}/{s.size:<3}")
    for i in range(0, len(cells), 8):
        print("    " + " ".join(cells[i : i + 8]))
    return 0


def _circ(x: Any, period: int) -> Any:
    """``x`` (ns, an int or an array) on the circle of ``period``, in [-period/2, period/2)."""
    return (x + period // 2) % period - period // 2


def _row(label: str, s: np.ndarray) -> None:
    if not s.size:
        return
    mid = int(np.sum((s > 5) & (s <= 50)))
    high = int(np.sum(s > 50))
    print(
        f"| {label} | {s.size} | {mid} ({100 * mid / s.size:.0f} %) | {high} | "
        f"{np.median(s):.1f} | {np.percentile(s, 90):.1f} |"
    )


if __name__ == "__main__":
    raise SystemExit(main())
