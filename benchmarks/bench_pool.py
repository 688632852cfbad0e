"""Start-up of a sweep/compare worker pool: ``spawn``, the preloaded fork server, ``fork``.

    python benchmarks/bench_pool.py            # 3 rounds, 2 workers, 4 tiny jobs each

Each job only imports what a sweep worker needs before its first run
(``hil_bench.experiments.sweep``), so the time is the pool's start-up. The fork
server is started by the first round and reused by the next ones, as in one
``compare`` command that opens more than one pool. ``fork`` (a sweep's pool) forks
this process, which has imported the bench by then (``pool_context(fork=True)``).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import time
from multiprocessing.context import BaseContext


def _job(_: int) -> int:
    import hil_bench.experiments.sweep  # noqa: F401 - what a worker needs before its first run

    return os.getpid()


def pool_s(ctx: BaseContext) -> float:
    t = time.perf_counter()
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        list(pool.map(_job, range(4)))
    return time.perf_counter() - t


def main() -> int:
    from hil_bench.experiments.sweep import pool_context

    print("| round | spawn s | fork server s | fork s | load avg |\n|---|---|---|---|---|")
    for k in range(3):
        a = pool_s(multiprocessing.get_context("spawn"))
        b = pool_s(pool_context())
        c = pool_s(pool_context(fork=True))
        load = os.getloadavg()[0]
        print(f"| {k + 1} | {a:.2f} | {b:.2f} | {c:.2f} | {load:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
