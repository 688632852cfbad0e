"""Real time: the OS policy (with a fake OS), the concurrent floor, the relative limits."""

from __future__ import annotations

import dataclasses
import errno
import gc
import itertools
import math
import os
import select
import shutil
import subprocess
import sys
from array import array
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil_bench.checks.timing import timing_checks
from hil_bench.cli import main
from hil_bench.output.sections import FloorReference, Lateness, Stats, TimingSummary
from hil_bench.run.floor import FloorError, FloorSamples, ReferenceFloor
from hil_bench.run.realtime import (
    RealtimeError,
    RtSettings,
    adopt,
    child_sched,
    emulator_cpu,
    measure_tick,
    plan_cpus,
    realtime_loop,
)
from hil_bench.run.runner import Runner, RunOptions, SetupError, run_scenario
from hil_bench.run.tick import LOOP_WINDOW_NS, TickGrid
from hil_bench.scenario.schema import ScenarioError, TimingExpect, load_scenario

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"
FIFO = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK  # threads started in the loop get normal
OTHER = os.SCHED_OTHER


class FakeOs:
    """The OS calls of ``hil_bench.run.realtime``, recorded; ``refuse`` names calls that fail."""

    def __init__(self, cpus: set[int] | None = None, refuse: set[str] | None = None) -> None:
        self.refuse = refuse or set()
        self.sched: dict[int, tuple[int, int]] = {0: (OTHER, 0)}
        self.cpus: dict[int, set[int]] = {0: set(cpus if cpus is not None else {0, 1})}
        self.locked = False
        self.rttime = (-1, -1)  # RLIM_INFINITY
        self.sigxcpu: Callable[[], None] | None = None
        self.calls: list[str] = []
        self.gone: set[int] = set()  # thread ids that have ended
        self.child_rttime: dict[int, tuple[int, int]] = {}  # other processes' RLIMIT_RTTIME
        self.tick: TickGrid | str = "no tick (a fake OS)"  # what ``tick_grid`` answers

    def _check(self, name: str, tid: int = 0) -> None:
        self.calls.append(name)
        if tid in self.gone:
            raise OSError(errno.ESRCH, "No such process")
        if name in self.refuse:
            raise OSError(errno.EPERM if name != "mlockall" else errno.ENOMEM, name + " refused")

    def get_scheduler(self, tid: int = 0) -> tuple[int, int]:
        self._check("get_scheduler", tid)
        return self.sched.setdefault(tid, (OTHER, 0))

    def set_scheduler(self, policy: int, priority: int, tid: int = 0) -> None:
        self._check("set_scheduler", tid)
        self.sched[tid] = (policy, priority)

    def get_affinity(self, tid: int = 0) -> set[int]:
        self._check("get_affinity", tid)
        return set(self.cpus.setdefault(tid, set(self.cpus[0])))

    def set_affinity(self, cpus: set[int], tid: int = 0) -> None:
        self._check("set_affinity", tid)
        self.cpus[tid] = set(cpus)

    def mlockall(self) -> None:
        self._check("mlockall")
        self.locked = True

    def munlockall(self) -> None:
        self._check("munlockall")
        self.locked = False

    def get_rttime(self, pid: int = 0) -> tuple[int, int]:
        return self.rttime if pid == 0 else self.child_rttime.get(pid, (-1, -1))

    def set_rttime(self, limits: tuple[int, int], pid: int = 0) -> None:
        self._check("set_rttime", pid)
        if pid == 0:
            self.rttime = limits
        else:
            self.child_rttime[pid] = limits

    def on_sigxcpu(self, handler: Callable[[], None]) -> Callable[[], None] | None:
        self.sigxcpu = handler

        def restore() -> None:
            self.sigxcpu = None

        return restore

    def tick_grid(self) -> TickGrid | str:
        self.calls.append("tick_grid")
        self.tick_sched = self.sched[0]  # the policy the measurement ran under
        return self.tick


TRY = RtSettings(request="try", priority=70)


def test_try_applies_everything_inside_and_restores_everything_after():
    fake = FakeOs()
    warnings: list[str] = []
    with realtime_loop(TRY, osapi=fake, warn=warnings.append) as g:
        assert fake.sched[0] == (FIFO, 70)
        assert fake.cpus[0] == {1} and g.loop_cpus == [1] and g.emulator_cpu == 0
        assert fake.locked and g.mlock
        assert not gc.isenabled() and g.gc_frozen and gc.get_freeze_count() > 0
        assert fake.rttime == (200_000, -1) and fake.sigxcpu is not None
        assert g.policy == "SCHED_FIFO" and g.priority == 70 and g.refused == []
    assert warnings == []
    assert fake.sched[0] == (OTHER, 0)
    assert fake.cpus[0] == {0, 1}
    assert not fake.locked
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert fake.rttime == (-1, -1) and fake.sigxcpu is None


def test_threads_started_during_the_loop_do_not_inherit_fifo():
    """multiprocessing's queue feeder starts on first use, inside the loop: with
    SCHED_RESET_ON_FORK it (like every writer) runs at normal priority."""
    fake = FakeOs()
    with realtime_loop(TRY, osapi=fake):
        assert fake.sched[0][0] & os.SCHED_RESET_ON_FORK


def test_off_makes_no_os_call():
    fake = FakeOs()
    with realtime_loop(RtSettings(), osapi=fake) as g:
        assert gc.isenabled()
    assert fake.calls == [] and g.policy is None


def test_refusals_are_said_once_and_the_loop_goes_on():
    fake = FakeOs(refuse={"set_scheduler", "mlockall"})
    warnings: list[str] = []
    ran = False
    with realtime_loop(TRY, osapi=fake, warn=warnings.append) as g:
        ran = True
        assert fake.sched[0] == (OTHER, 0)
    assert ran and len(warnings) == 1
    assert "SCHED_FIFO 70 refused" in warnings[0] and "CAP_SYS_NICE" in warnings[0]
    assert "mlockall refused" in warnings[0] and "RLIMIT_MEMLOCK" in warnings[0]
    assert g.policy is None and not g.mlock and len(g.refused) == 2
    assert fake.cpus[0] == {0, 1} and gc.isenabled()


def test_require_refused_raises_with_the_reason_and_leaves_nothing_applied():
    fake = FakeOs(refuse={"set_scheduler"})
    req = RtSettings(request="require", priority=70)
    with (
        pytest.raises(RealtimeError, match=r"SCHED_FIFO 70 refused.*CAP_SYS_NICE"),
        realtime_loop(req, osapi=fake),
    ):
        pytest.fail("the body must not run")
    assert fake.cpus[0] == {0, 1} and not fake.locked and gc.isenabled()


def test_an_exception_in_the_loop_still_restores_the_policy():
    fake = FakeOs()
    with pytest.raises(ZeroDivisionError), realtime_loop(TRY, osapi=fake):
        _ = 1 / 0
    assert fake.sched[0] == (OTHER, 0) and fake.cpus[0] == {0, 1} and gc.isenabled()


def test_sigxcpu_demotes_the_loop_and_its_companions_to_their_old_policy():
    """RLIMIT_RTTIME's SIGXCPU: a loop spinning under SCHED_FIFO is put back to normal."""
    fake = FakeOs()
    with realtime_loop(TRY, osapi=fake, companions=[77]) as g:
        assert fake.sigxcpu is not None and fake.sched[77] == (FIFO, 69)
        fake.sigxcpu()
        assert fake.sched[0] == (OTHER, 0) and fake.sched[77] == (OTHER, 0) and g.demoted
    assert fake.sched[0] == (OTHER, 0)


def test_companion_thread_gets_the_policy_on_the_loop_cpu_and_an_ended_one_is_harmless():
    """The in-process DSP thread shares the loop's GIL: on the loop's CPU, not the other."""
    fake = FakeOs()
    with realtime_loop(TRY, osapi=fake, companions=[4242]) as g:
        assert g.loop_cpus == [1] and g.emulator_cpu == 1  # the report says where it ran
        # one below the loop: a DSP thread that spins cannot keep the loop off its CPU
        assert fake.sched[4242] == (FIFO, 69) and fake.cpus[4242] == {1}
        assert g.companions == 1
        fake.gone.add(4242)  # the emulator thread ends before the loop does
    assert fake.sched[0] == (OTHER, 0) and fake.cpus[0] == {0, 1} and gc.isenabled()


def test_a_companion_thread_is_not_pinned_when_the_loop_is_not():
    fake = FakeOs(refuse={"set_affinity"})
    with realtime_loop(TRY, osapi=fake, companions=[4243]) as g:
        assert g.loop_cpus is None and g.emulator_cpu is None and fake.sched[4243] == (FIFO, 69)
        assert fake.cpus[4243] == {0, 1}


def test_a_child_process_is_adopted_with_its_own_rttime_limit_and_undone_after():
    """A ``--emulator process`` child gets the policy through ``adopt`` (once it is up),
    and first the loop's RLIMIT_RTTIME: the limit is per process, and a child's inherited
    one is unlimited, so a spinning FIFO child would hold its CPU for good."""
    fake = FakeOs()
    with realtime_loop(TRY, osapi=fake) as g:
        assert 555 not in fake.sched  # not at the loop's start: the child is still starting
        adopt(g, [555])
        assert fake.sched[555] == (FIFO, 70) and g.companions == 1
        assert fake.cpus[555] == {0}  # a child process: the other CPU than the loop's
        assert fake.child_rttime[555] == (int(TRY.rttime_limit_ms * 1000), -1)
        assert fake.sigxcpu is not None
        fake.sigxcpu()
        assert fake.sched[555] == (OTHER, 0)  # demoted with the loop
    assert fake.child_rttime[555] == (-1, -1) and fake.sched[555] == (OTHER, 0)


def test_a_child_whose_rttime_limit_cannot_be_set_gets_no_policy():
    fake = FakeOs()
    warnings: list[str] = []
    with realtime_loop(TRY, osapi=fake, warn=warnings.append) as g:
        fake.gone.add(556)  # ended before it was adopted
        adopt(g, [556])
        assert fake.sched.get(556, (OTHER, 0)) == (OTHER, 0) and g.companions == 0
    assert any("process 556" in w for w in warnings)


def test_cpu_plan():
    assert plan_cpus(RtSettings(), {0, 1}) == (1, 0)
    assert plan_cpus(RtSettings(), {3}) == (3, None)
    assert plan_cpus(RtSettings(loop_cpu=0, emulator_cpu=1), {0, 1}) == (0, 1)
    assert plan_cpus(RtSettings(loop_cpu=5), {0, 1}) == (None, None)
    assert emulator_cpu(RtSettings(), FakeOs()) is None  # off: the child is not pinned
    assert emulator_cpu(TRY, FakeOs({0, 1, 2, 3})) == 2
    assert child_sched(RtSettings()) is None and child_sched(TRY) == (os.SCHED_FIFO, 70)


def test_a_cpu_not_allowed_is_refused_by_name():
    fake = FakeOs()
    req = RtSettings(request="require", loop_cpu=5)
    with pytest.raises(RealtimeError, match="CPU 5 is not allowed"), realtime_loop(req, osapi=fake):
        pass


# -- the runner with the policy --------------------------------------------------------


def _realtime_scenario(*extra: str):
    return load_scenario(
        SC / "glass_plate_contact.yaml",
        ["mode=realtime", "dsp.watchdog_ms=200", "host.max_missing_cycles=200", *extra],
    )


def test_runner_require_refused_is_a_setup_error_before_enabling():
    fake = FakeOs(refuse={"set_scheduler"})
    opts = RunOptions(
        recording=False, handle_sigint=False, duration_s=0.05, measure_floor=False,
        rt="require", realtime_os=fake,
    )  # fmt: skip
    with pytest.raises(SetupError, match="SCHED_FIFO 80 refused"):
        run_scenario(_realtime_scenario(), opts)
    assert "set_scheduler" in fake.calls and fake.sched[0] == (OTHER, 0)


def test_runner_records_what_was_granted_and_gives_the_dsp_thread_the_policy():
    fake = FakeOs(refuse={"mlockall"})
    opts = RunOptions(
        recording=False, handle_sigint=False, duration_s=0.05, measure_floor=False,
        realtime_os=fake,
    )  # fmt: skip
    sc = _realtime_scenario("host.realtime.request=try", "host.realtime.priority=60")
    rep = run_scenario(sc, opts).report
    g = rep.host.realtime
    assert g.request == "try" and g.policy == "SCHED_FIFO" and g.priority == 60
    assert not g.mlock and "mlockall refused" in g.refused[0]
    assert g.companions == 1  # the in-process emulator's DSP thread
    assert [e.kind for e in rep.events].count("realtime") == 1
    assert all(v == (OTHER, 0) for v in fake.sched.values())  # all restored


def test_the_tick_is_measured_under_the_loops_policy_and_normal_priority_after():
    """At normal priority the writers' start-up beside the spin hid the tick's steps."""
    fake = FakeOs()
    fake.tick = TickGrid(period_ns=4_000_000, start_ns=0, spread_ns=0)
    assert measure_tick(TRY, fake) is fake.tick
    assert fake.tick_sched == (FIFO, TRY.priority) and fake.sched[0] == (OTHER, 0)
    refused = FakeOs(refuse={"set_scheduler"})
    assert measure_tick(TRY, refused) == "no tick (a fake OS)"  # measured all the same
    assert refused.tick_sched == (OTHER, 0)


def _short_realtime(fake: FakeOs) -> RunOptions:
    return RunOptions(
        recording=False, handle_sigint=False, duration_s=0.05, measure_floor=False,
        rt="try", realtime_os=fake,
    )  # fmt: skip


def test_the_loop_is_placed_clear_of_the_kernel_tick_and_the_report_says_where():
    """The first deadline moves so that the tick falls in the middle of the span the loop
    leaves free (no floor here: the loop's own span only), and the report's figure is
    where it really falls after the pacer's deadlines."""
    period = 1_000_000
    fake = FakeOs()
    fake.tick = TickGrid(period_ns=4_000_000, start_ns=123_456_789, spread_ns=0)
    runner = Runner(_realtime_scenario(), _short_realtime(fake))
    rep = runner.run().report
    g = rep.host.realtime
    assert runner.pacer is not None and "tick_grid" in fake.calls
    after_us = ((fake.tick.start_ns - runner.pacer.t0_ns) % period) / 1000
    assert g.tick_after_deadline_us == [pytest.approx(after_us, abs=0.1)]
    assert g.tick_period_us == 4000 and g.tick_note is None
    assert g.tick_shift_us is not None and g.tick_shift_us > -1000  # the bound: test_tick
    lo, hi = LOOP_WINDOW_NS[1] / 1000, period / 1000 + LOOP_WINDOW_NS[0] / 1000
    assert abs(after_us - (lo + hi) / 2) <= 5.0  # the middle of the free span, ±1 step


def test_the_terminal_summary_says_what_was_granted_and_where_the_tick_fell():
    from hil_bench.output.report import summary

    fake = FakeOs()
    fake.tick = TickGrid(period_ns=4_000_000, start_ns=123_456_789, spread_ns=0)
    rep = run_scenario(_realtime_scenario(), _short_realtime(fake)).report
    (line,) = [x for x in summary(rep).splitlines() if x.startswith("  real time:")]
    g = rep.host.realtime
    assert g.tick_after_deadline_us is not None
    assert line == (
        f"  real time: SCHED_FIFO 80 on CPU {g.loop_cpus[0] if g.loop_cpus else '?'}; "
        f"the kernel's tick {g.tick_after_deadline_us[0]:g} us after each deadline"
    )
    refused = FakeOs(refuse={"set_scheduler"})
    rep = run_scenario(_realtime_scenario(), _short_realtime(refused)).report
    text = summary(rep)
    assert "real time: normal priority (the policy was refused); the kernel's tick not " in text
    assert "no tick (a fake OS)" in text
    lockstep = run_scenario(load_scenario(SC / "glass_plate_contact.yaml"), _short_realtime(fake))
    assert "real time:" not in summary(lockstep.report)


def test_no_tick_or_tick_clearance_off_leaves_the_deadline_and_says_why():
    fake = FakeOs()
    fake.tick = TickGrid(period_ns=4_000_000, start_ns=0, spread_ns=0)
    opts = _short_realtime(fake)
    g = run_scenario(_realtime_scenario("host.realtime.tick_clearance=false"), opts).report
    rt = g.host.realtime
    assert "tick_grid" not in fake.calls  # not even measured
    assert rt.tick_shift_us is None and rt.tick_note == "host.realtime.tick_clearance is false"
    fake = FakeOs()  # answers why there is no tick
    rt = run_scenario(_realtime_scenario(), dataclasses.replace(opts, realtime_os=fake)).report
    assert rt.host.realtime.tick_note == "no tick (a fake OS)"
    assert rt.host.realtime.tick_after_deadline_us is None


def test_lockstep_ignores_rt_with_a_note():
    fake = FakeOs()
    rep = run_scenario(
        load_scenario(SC / "glass_plate_contact.yaml"),
        RunOptions(recording=False, handle_sigint=False, duration_s=0.05, rt="try",
                   realtime_os=fake),
    ).report  # fmt: skip
    assert fake.calls == [] and rep.host.realtime.request == "off"
    assert any("ignored" in n for n in rep.host.notes)


# -- the concurrent floor ---------------------------------------------------------------


def test_floor_runs_beside_and_returns_its_ticks_on_the_run_clock():
    with ReferenceFloor(period_us=1000) as floor:
        assert floor.proc is not None and floor.proc.poll() is None  # looping once started
        samples = floor.stop()
    assert samples is not None and floor.proc is None
    assert samples.policy == "normal"
    d = samples.deadline_ns
    assert len(d) == len(samples.lateness_ns) >= 1  # "ready" comes after the first tick
    assert all(b - a == 1_000_000 for a, b in itertools.pairwise(d))
    assert all(x >= 0 for x in samples.lateness_ns)


def test_a_frozen_floor_does_not_hang_the_end_of_the_run():
    import signal

    floor = ReferenceFloor(period_us=1000).start()
    assert floor.proc is not None
    proc = floor.proc
    os.kill(proc.pid, signal.SIGSTOP)  # it cannot answer SIGTERM
    assert floor.stop(timeout_s=0.2) is None
    floor.close()
    assert proc.poll() is not None  # killed, reaped


def test_floor_window_keeps_only_the_loops_span():
    s = FloorSamples(array("q", [10, 20, 30, 40]), array("q", [1000, 2000, 3000, 4000]), "n", 0)
    assert s.window_us(20, 30) == [2.0, 3.0]
    assert s.window_us(41, 50) == []


def test_floor_that_cannot_start_says_why():
    floor = ReferenceFloor(period_us=1000)
    floor.cmd.append("--no-such-option")
    with pytest.raises(FloorError, match="no-such-option"):
        floor.start()
    assert floor.proc is None


def test_floor_dies_with_its_parent(tmp_path):
    """PR_SET_PDEATHSIG: a parent killed without cleanup leaves no floor behind."""
    code = (
        "import os, sys\n"
        "from hil_bench.run.floor import ReferenceFloor\n"
        "f = ReferenceFloor(period_us=1000).start()\n"
        "print(f.proc.pid, flush=True)\n"
        "sys.stdin.read()\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert parent.stdout is not None
    pid = int(parent.stdout.readline())
    fd = os.pidfd_open(pid)
    try:
        parent.kill()
        parent.wait()
        ready, _, _ = select.select([fd], [], [], 30.0)  # the floor's exit is the event
        assert ready, "the floor outlived its parent"
    finally:
        os.close(fd)


def test_realtime_run_has_a_concurrent_floor_over_the_loop():
    rep = run_scenario(
        _realtime_scenario(), RunOptions(recording=False, handle_sigint=False, duration_s=0.2)
    ).report
    ref = rep.timing.reference
    assert ref is not None and ref.kind == "concurrent" and ref.policy == "normal"
    # paired: only the floor's ticks inside the loop, about as many as the loop's cycles;
    # the loop's span ends after its last cycle's lateness (≈5 ms with two CPU hogs)
    late = rep.timing.lateness.lateness_us
    assert late is not None
    assert 0 < ref.cycles <= rep.timing.cycles + math.ceil(late.max / rep.timing.period_us) + 5
    assert ref.lateness.lateness_us is not None


# -- relative limits --------------------------------------------------------------------


def _late(p99: float, max_us: float) -> Lateness:
    return Lateness(Stats(p50=0.0, p99=p99, p999=p99, max=max_us, mean=0.0), 0, None)


def _timing(
    bench_p99: float, floor_p99: float | None, bench_max: float = 0, floor_max: float = 0
) -> TimingSummary:
    ref = (
        None
        if floor_p99 is None
        else FloorReference("concurrent", "normal", 0, 1, _late(floor_p99, floor_max))
    )
    return TimingSummary(
        cycles=1,
        period_us=1000,
        lateness=_late(bench_p99, bench_max),
        latency_us=None,
        round_trip_us=None,
        compute_us=None,
        loop_us=None,
        dsp_max_cmd_interval_us=None,
        reference=ref,
        wall_s=0.0,
        realtime_factor=None,
    )


def test_vs_floor_ratio_passes_and_fails_on_the_ratio():
    ex = TimingExpect(p99_lateness_vs_floor=1.1, max_lateness_vs_floor=2.0)
    ok = {c.name: c for c in timing_checks(_timing(210, 200, 900, 500), ex, realtime=True)}
    assert ok["timing.p99_lateness_vs_floor"].passed
    assert ok["timing.p99_lateness_vs_floor"].value == pytest.approx(1.05)
    assert ok["timing.max_lateness_vs_floor"].passed
    bad = {c.name: c for c in timing_checks(_timing(300, 200, 1100, 500), ex, realtime=True)}
    assert not bad["timing.p99_lateness_vs_floor"].passed
    assert not bad["timing.max_lateness_vs_floor"].passed


def test_vs_floor_divides_by_at_least_the_resolution():
    ex = TimingExpect(p99_lateness_vs_floor=1.1, floor_resolution_us=50)
    (c,) = timing_checks(_timing(40, 3), ex, realtime=True)
    assert c.passed and c.value == pytest.approx(0.8)  # 40 / 50, not 40 / 3


def test_vs_floor_without_a_floor_fails_and_lockstep_is_not_judged():
    ex = TimingExpect(p99_lateness_vs_floor=1.1)
    (c,) = timing_checks(_timing(40, None), ex, realtime=True)
    assert not c.passed and "no concurrent floor" in c.note
    (c,) = timing_checks(_timing(40, None), ex, realtime=False)
    assert c.passed and not c.judged


@pytest.mark.parametrize(
    "override, key",
    [
        ("expect.timing.p99_lateness_vs_floor=.nan", "expect.timing.p99_lateness_vs_floor"),
        ("expect.timing.max_lateness_vs_floor=.inf", "expect.timing.max_lateness_vs_floor"),
        ("host.realtime.priority=99", "host.realtime.priority"),
        ("host.realtime.request=always", "host.realtime.request"),
    ],
)
def test_bad_realtime_fields_name_their_key(override, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario(SC / "glass_plate_contact.yaml", [override])


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare (util-linux)")
def test_cli_rt_require_without_cap_sys_nice_exits_2_with_one_line(tmp_path):
    """Inside a user namespace the kernel refuses SCHED_FIFO: a real refusal, no fake."""
    probe = subprocess.run(["unshare", "-r", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("user namespaces are not allowed here")
    proc = subprocess.run(
        ["unshare", "-r", sys.executable, "-m", "hil_bench", "run",
         str(SC / "glass_plate_contact.yaml"), "--mode", "realtime", "--rt", "require",
         "--duration", "0.05", "--out", str(tmp_path), "-q"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "SCHED_FIFO 80 refused" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_rt_choice_is_checked():
    res = CliRunner().invoke(main, ["run", str(SC / "glass_plate_contact.yaml"), "--rt", "x"])
    assert res.exit_code == 2 and "--rt" in res.output


def test_absolute_limits_without_a_floor_are_judged_not_a_crash():
    """Regression: a real-time run without a floor (``measure_floor=False``) and with
    absolute timing limits raised AttributeError on ``reference: None`` in the report."""
    ex = TimingExpect(p99_lateness_us=100, max_missed_deadlines=0)
    t = _timing(40.0, None, 90.0)  # missed_deadlines 0, reference None
    checks = {c.name: c for c in timing_checks(t, ex, realtime=True)}
    assert checks["timing.p99_lateness_us"].passed
    assert checks["timing.missed_deadlines"].passed


@pytest.mark.parametrize("euid, user_ns", [(0, False), (1000, True)])
def test_isolate_keeps_root_out_of_a_user_namespace(monkeypatch, euid, user_ns):
    """Regression: ``--isolate --rt`` got no SCHED_FIFO as root, because ``unshare -r``
    put the bench in a user namespace without the init namespace's CAP_SYS_NICE."""
    from hil_bench.bus import isolation

    monkeypatch.setattr(isolation.os, "geteuid", lambda: euid)
    argv = isolation.isolated_argv(["true"])
    assert "--net" in argv and ("--map-root-user" in argv) is user_ns


def test_a_bare_yaml_off_is_off():
    """Regression: ``request: off`` (YAML 1.1 reads it as false) was rejected."""
    sc = load_scenario(SC / "glass_plate_contact.yaml", ["host.realtime.request=off"])
    assert sc.host.realtime.request == "off"


def test_a_floor_that_cannot_start_is_a_note_and_the_run_goes_on(monkeypatch):
    monkeypatch.setattr(sys, "executable", shutil.which("false") or "/bin/false")
    rep = run_scenario(
        _realtime_scenario(), RunOptions(recording=False, handle_sigint=False, duration_s=0.05)
    ).report
    assert rep.timing.reference is None and not rep.aborted
    notes = [e.text for e in rep.events if e.kind == "note"]
    assert any("no reference floor in this run" in t for t in notes), notes


def test_what_was_granted_is_in_report_json_and_reads_back(tmp_path):
    """``host.realtime`` in the typed Report, in report.json (its JSON Schema) and back."""
    import json

    import jsonschema

    from hil_bench.output.report import Report, report_schema

    opts = RunOptions(
        out_dir=tmp_path, recording=False, handle_sigint=False, duration_s=0.05,
        measure_floor=False, rt="try", realtime_os=FakeOs(refuse={"mlockall"}),
    )  # fmt: skip
    rep = run_scenario(_realtime_scenario(), opts).report
    doc = json.loads((tmp_path / "report.json").read_text())
    jsonschema.Draft202012Validator(report_schema()).validate(doc)
    assert doc["host"]["realtime"]["policy"] == "SCHED_FIFO"
    back = Report.from_json(doc).host.realtime
    assert back == rep.host.realtime and back.request == "try" and not back.mlock


def test_at_priority_1_the_companion_thread_keeps_off_the_loop_cpu() -> None:
    """Nothing is below priority 1: at the loop's priority, on the other CPU."""
    fake = FakeOs()
    with realtime_loop(RtSettings(request="try", priority=1), osapi=fake, companions=[7]) as g:
        assert g.loop_cpus == [1] and fake.sched[7] == (FIFO, 1) and fake.cpus[7] == {0}
        assert g.emulator_cpu == 0


def test_an_unscheduled_thread_run_names_no_emulator_cpu() -> None:
    """Without the policy the DSP thread is never pinned; the report must not name a CPU."""
    fake = FakeOs(refuse={"set_scheduler"})
    with realtime_loop(TRY, osapi=fake, companions=[4244]) as g:
        assert g.policy is None and g.emulator_cpu is None and 4244 not in fake.cpus
