"""The concurrent floor measures on the loop's CPU, with its deadlines clear of the loop's.

Left free, the floor migrated between the CPUs (hundreds of times in a 3 s run) and
measured whichever was free; on the loop's CPU at the same FIFO priority, a floor
whose spin overlapped the loop's would delay it and be delayed by it.
"""

from __future__ import annotations

import os
import select
from pathlib import Path

from hil_bench.run.floor import ReferenceFloor, beside_ns
from hil_bench.run.realtime import RtSettings, loop_cpu

US = 1_000
MS = 1_000_000


def test_floor_deadlines_sit_half_a_period_after_the_loops():
    t0 = 1_000 * MS
    # grid: t0 + (1000 + 200) / 2 µs; the first whose spin has not begun
    assert beside_ns(t0, MS, 200 * US, t0) == t0 + 600 * US
    assert beside_ns(t0, MS, 200 * US, t0 + 401 * US) == t0 + 1600 * US
    assert beside_ns(t0, MS, 200 * US, t0 - 5 * MS) == t0 + 600 * US  # before the loop
    assert beside_ns(t0, MS, 0, t0 + 7 * MS + 1) == t0 + 7500 * US


def test_the_floor_is_pinned_to_the_loops_cpu_and_takes_its_phase():
    cpu = loop_cpu(RtSettings(request="try"))
    assert cpu is not None and cpu == max(os.sched_getaffinity(0))  # the loop's default
    floor = ReferenceFloor(period_us=1000, cpu=cpu).start()
    try:
        assert floor.proc is not None and floor.proc.stdout is not None
        assert os.sched_getaffinity(floor.proc.pid) == {cpu}
        t0 = 123 * MS + 456  # the loop's first deadline: any phase
        floor.phase(t0)
        ready, _, _ = select.select([floor.proc.stdout], [], [], 60)  # a safety net only
        assert ready
        word, first = floor.proc.stdout.readline().split()  # the floor's answer, an event
        assert word == b"phased" and (int(first) - t0) % MS == 600 * US
        samples = floor.stop()
    finally:
        floor.close()
    assert samples is not None
    after = [d for d in samples.deadline_ns if d >= int(first)]
    assert after and all((d - t0) % MS == 600 * US for d in after)


def test_loop_cpu_is_none_without_real_time():
    assert loop_cpu(RtSettings(request="off")) is None


def test_the_emulator_child_starts_at_normal_priority(tmp_path):
    """Its interpreter's start-up (imports: 0.4 s, up to 15 s on a busy VM) ran at the
    loop's SCHED_FIFO on the DSP's CPU, unguarded by RLIMIT_RTTIME, holding that CPU
    against every thread of that priority. The policy is the run's to give once the
    child is up (``rt_tid``, a companion of the loop)."""
    from hil_bench.run import peer
    from hil_bench.scenario.schema import load_scenario

    sc = load_scenario(Path(__file__).parents[2] / "scenarios" / "realtime_contact.yaml")
    emu = peer.ProcessEmulator(sc, peer.private_virtual_bus(), tmp_path, sched=(os.SCHED_FIFO, 80))
    try:
        # Popen has returned: the child has exec'd, its policy is the one it starts with
        assert os.sched_getscheduler(emu.proc.pid) == os.SCHED_OTHER
        assert emu.rt_tid == emu.proc.pid
    finally:
        emu.close()


def test_the_floor_runs_one_above_the_loop():
    """At the loop's own priority on its CPU, the loop's cycle delayed the floor."""
    from hil_bench.run.floor import ConcurrentFloor

    def cmd(policy: str, priority: int) -> list[str]:
        f = ConcurrentFloor(
            period_us=1000, policy=policy, priority=priority, spin_ns=0, enabled=True
        )
        return f._floor.cmd

    fifo = cmd("fifo", 80)
    assert fifo[fifo.index("--priority") + 1] == "81"
    top = cmd("fifo", 99)
    assert top[top.index("--priority") + 1] == "99"  # the highest there is
    normal = cmd("normal", 0)
    assert normal[normal.index("--priority") + 1] == "0"
