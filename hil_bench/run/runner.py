"""The host runner: assembles one run from its pieces and owns its one safety exit.

- ``Link`` (``link``): frames in and out, the DSP's state, the latest measurement;
- ``Session`` (``session``): bring the DSP up, and ``shut_down``, which never raises;
- ``Supervisor`` (``supervisor``): each cycle's stop policy, a typed ``StopDecision``;
- ``Pacer`` (``pacer``) and ``ControlLoop`` (``loop``): the 1 kHz read/update/write;
- ``Recorder`` (``hil_bench.output.trace``): trace rows by column name, events;
- ``assess`` (``assess``): the ``Report`` from the finished record.

A run starts like a real bench (wait for the DSP to be READY, prime one
measurement, prepare, enable, wait for ENABLED) and always stops like one: at
the end, on an aborted expectation, on SIGINT, SIGTERM or SIGHUP in any phase,
or on an exception, it sends DISABLE, waits for the DSP to leave ENABLED,
flushes the recording and writes the report. ``run`` returns the result; it
raises only for set-up errors (``SetupError``), before anything moved.

Real time: the concurrent floor (``floor``) starts first and runs beside the
loop, its ticks in the loop's span are the run's reference; the OS policy
(``realtime``: SCHED_FIFO, mlock, CPU, GC) holds from before ENABLE to the end
of the loop, so ``--rt require`` refuses with the motors off; the report's
``host.realtime`` says what was granted.
"""

from __future__ import annotations

import dataclasses
import gc
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import can

from hil_bench.bus.canerror import explain
from hil_bench.bus.isolation import forkable
from hil_bench.bus.open import BusError, BusSpec, open_bus
from hil_bench.bus.proof import admit
from hil_bench.bus.replay import ReplayBus, ReplayError
from hil_bench.bus.trafficlog import FRAMES_PER_BATCH, TrafficLog, dbc_bitrate
from hil_bench.control import Measurement
from hil_bench.control import hybrid as controller
from hil_bench.core.clock import Clock, MonotonicClock, SimClock
from hil_bench.faults.injection import Injection, InjectionError
from hil_bench.output.report import RealtimeInfo, Report, try_write_report, with_artifact_errors
from hil_bench.output.rrdcore import choice_problem
from hil_bench.output.sections import FloorReference, ReplayInfo
from hil_bench.output.trace import (
    COLUMNS,
    Event,
    EventKind,
    ProcessTrace,
    Recorder,
    RerunTrace,
    TraceBuffer,
    rrd_problem,
)
from hil_bench.run.assess import Counters, RunRecord, assess
from hil_bench.run.floor import ConcurrentFloor
from hil_bench.run.link import Link, LinkError
from hil_bench.run.loop import ControlLoop, Plan, Samples
from hil_bench.run.pacer import Pacer
from hil_bench.run.peer import (
    InProcessEmulator,
    PassivePeer,
    Peer,
    Placement,
    ProcessEmulator,
    private_virtual_bus,
)
from hil_bench.run.realtime import (
    Granted,
    OsApi,
    RealtimeError,
    RtRequest,
    RtSettings,
    adopt,
    child_sched,
    emulator_cpu,
    loop_cpu,
    measure_tick,
    realtime_loop,
)
from hil_bench.run.session import Session, SetupError, shut_down
from hil_bench.run.supervisor import (
    END,
    Interrupt,
    Stop,
    StopDecision,
    StopKind,
    Supervisor,
)
from hil_bench.run.tick import TickGrid, place
from hil_bench.scenario.schema import Scenario, reference_arrays

#: Signals that stop a run safely (DISABLE, report kept); the CLI exits 128 + n.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: Lock-step hands its writers fewer, larger items: each pipe write wakes a writer that,
#: on a busy machine, preempts the loop (≈1 s of simulated time each; a killed run loses
#: at most that, and a stop of any other kind flushes everything).
LOCKSTEP_FLUSH_ROWS = 1000
LOCKSTEP_BATCH_FRAMES = 3072

#: The phases a run reports through ``RunOptions.on_phase``, in order.
PHASES = (
    "starting the real-time floor",  # real time: the concurrent floor's process
    "opening the bus",
    "waiting for the DSP",
    "running",  # told after the first cycle's command was sent
    "stopping",
)


@dataclass
class RunOptions:
    out_dir: Path | None = None  # the run's own folder; None: no files at all
    emulator: Placement = "thread"
    bus: BusSpec | None = None  # None: the in-process emulator's private virtual channel
    duration_s: float | None = None  # shorten the run (smoke tests)
    spawn: bool = False
    connect: str | None = None
    recording: bool = True
    root: str = ""  # entity root in the recording (compare puts two runs in one)
    trace: RerunTrace | None = None  # share one recording between runs
    clock: Clock | None = None  # None: SimClock in lock-step, MonotonicClock in real time
    stopwatch: Callable[[], int] = time.perf_counter_ns  # compute-time measurement only
    handle_sigint: bool = True  # catch SIGINT, SIGTERM and SIGHUP (main thread only)
    progress: Callable[[int, int], None] | None = None
    measure_floor: bool = True  # real time: a bare sleep-loop process alongside the run
    rt: RtRequest | None = None  # real-time OS policy; None: the scenario's host.realtime.request
    realtime_os: OsApi | None = None  # the OS calls of that policy (tests pass a fake)
    hardware: bool = False  # --emulator none drives a real hand: it must be confirmed
    canlog: str | None = ".log"  # traffic log suffix (.log candump, .asc, .blf); None: none
    replay: Path | None = None  # judge a recorded traffic log instead of a live bus
    stop: threading.Event = field(default_factory=threading.Event)  # set to interrupt
    on_phase: Callable[[str], None] | None = None  # told each phase as it starts (PHASES)


@dataclass
class RunResult:
    report: Report
    trace: TraceBuffer
    events: list[Event]
    run_dir: Path | None
    stop: StopDecision = END

    @property
    def passed(self) -> bool:
        return self.report.passed


@contextmanager
def _signals(interrupt: Interrupt, enabled: bool) -> Iterator[None]:
    """Turn the stop signals into a flag the run polls (never an exception mid-frame)."""
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        interrupt.signal(signum)

    old = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class Runner:
    def __init__(self, scenario: Scenario, options: RunOptions) -> None:
        self.sc = scenario
        self.opt = options
        self.lockstep = scenario.mode == "lockstep"
        self.clock: Clock = options.clock or (SimClock() if self.lockstep else MonotonicClock())
        self.period_ns = scenario.period_us * 1000
        full = scenario.cycles
        n = full
        if options.duration_s is not None:
            n = min(full, max(1, round(options.duration_s * 1e6 / scenario.period_us)))
        self.cycles = n
        self.shortened = n < full
        self.interrupt = Interrupt(options.stop)
        self.rec = Recorder(n, None, options.root or None)
        self.inj = Injection(scenario, self.clock, self.rec.event)  # faults and detections
        self.trace: RerunTrace | ProcessTrace | None = None
        self.canlog: TrafficLog | None = None
        self.link: Link | None = None
        self.session: Session | None = None
        self.supervisor: Supervisor | None = None
        self.pacer: Pacer | None = None
        self.loop: ControlLoop | None = None
        self.notes: list[str] = []
        self._bus_spec: BusSpec | None = None
        self._bus_opened: str | None = None  # interface:channel of the bus object opened
        self._replay: ReplayBus | None = None
        self._t0_ns = self.clock.now_ns()
        self._frozen = False
        self._plan: tuple[list[Any], list[Any], list[float]] = ([], [], [])
        self._stalled: list[bool] = []
        self.rt = self._rt_settings()
        self.rt_granted = Granted(self.rt.request)
        self._tick: TickGrid | str = "the tick was not measured"  # its grid, or why none
        fifo = self.rt.request != "off"
        self.floor = ConcurrentFloor(  # real time: started with the run, judged beside it
            period_us=scenario.period_us,
            policy=self.rt.policy if fifo else "normal",
            priority=self.rt.priority if fifo else 0,
            spin_ns=self.clock.spin_ns if isinstance(self.clock, MonotonicClock) else 0,
            enabled=not self.lockstep and options.measure_floor,
            cpu=loop_cpu(self.rt, self.opt.realtime_os),  # measured where the loop runs
        )

    @property
    def bus_name(self) -> str:
        if self._bus_opened is not None:
            return self._bus_opened
        return self._bus_spec.describe() if self._bus_spec is not None else "?"

    # -- set-up ------------------------------------------------------------------------
    def _peer(self) -> tuple[BusSpec, Peer] | tuple[ReplayBus, Peer]:
        opt = self.opt
        spec = opt.bus
        if opt.replay is not None:
            try:
                rbus = ReplayBus(opt.replay)
            except ReplayError as exc:
                raise SetupError(str(exc)) from None
            self._bus_spec = BusSpec("replay", str(opt.replay))
            self._replay = rbus
            self._label_canlog("replay")
            return rbus, PassivePeer(f"replay of {opt.replay}", pumped=True)
        if opt.emulator == "thread":
            spec = spec or private_virtual_bus()
            self._bus_spec = spec
            try:
                return spec, InProcessEmulator(self.sc, self.clock, spec, hardware=opt.hardware)
            except BusError as exc:
                raise SetupError(str(exc)) from None
        if opt.emulator == "process":
            spec = spec or BusSpec("virtual", "hil-bench")
            self._bus_spec = spec
            if spec.interface == "virtual":
                raise SetupError(
                    "--emulator process needs a bus shared between processes (socketcan on "
                    "vcan0, or udp_multicast under --isolate); python-can's 'virtual' bus "
                    "exists only inside one process"
                )
            if opt.out_dir is None:
                raise SetupError("--emulator process needs an output folder for its log")
            if self.lockstep:
                self.notes.append(
                    "lock-step with a child-process emulator: while ENABLED its clock "
                    "advances one period per command (simulated time), so its watchdog "
                    "counts commands, not the wall time between them"
                )
            try:
                return spec, ProcessEmulator(
                    self.sc,
                    spec,
                    opt.out_dir,
                    hardware=opt.hardware,
                    cpu=emulator_cpu(self.rt, opt.realtime_os),
                    sched=child_sched(self.rt),
                )
            except BusError as exc:
                raise SetupError(str(exc)) from None
        if not opt.hardware:
            raise SetupError(
                "--emulator none drives a real hand on the bus; add --hardware to confirm "
                "that motors may move"
            )
        if spec is None:
            raise SetupError("--emulator none needs the hand's bus (--interface/--channel)")
        self._bus_spec = spec
        self.notes.append("real hardware: the scenario's plant: section is ignored")
        return spec, PassivePeer(f"real hand on {spec.describe()}")

    def _open(self) -> tuple[can.BusABC, Peer]:
        """The one place the run's bus is opened."""
        target, peer = self._peer()
        if isinstance(target, ReplayBus):
            return target, peer
        try:
            bus = open_bus(target)
            # The one gate: only a provably virtual bus without --hardware (hil_bench.bus.proof).
            self._bus_opened = admit(bus, hardware=self.opt.hardware).description
        except BusError as exc:
            peer.close()
            raise SetupError(str(exc)) from None
        self._label_canlog(target.effective_channel or target.interface, target.bitrate)
        self.rec.event(EventKind.START, f"bus {self.bus_name}, peer: {peer.description}")
        for note in self.notes:
            self.rec.event(EventKind.NOTE, note, "WARN")
        return bus, peer

    def _label_canlog(self, channel: str, bitrate: int | None = None) -> None:
        """The traffic log names the bus opened; lock-step frames get modelled wire times."""
        if self.canlog is not None:
            rate = (bitrate or dbc_bitrate()) if self.lockstep else None
            self.canlog.set_bus(channel=channel, wire_bitrate=rate)

    def _connect(self, bus: can.BusABC, peer: Peer) -> Session:
        link = Link(
            bus, self.clock, self.rec, self.inj, bus_name=self.bus_name, canlog=self.canlog,
            t0_ns=self._t0_ns,
        )  # fmt: skip
        self.link = link
        self.session = Session(
            link, peer, self.clock, self.sc.host, self.rec, self.interrupt, self.period_ns
        )
        try:
            link.bus = self.inj.attach(bus, peer)  # bus wrapper, emulator-side faults
        except InjectionError as exc:
            raise SetupError(str(exc)) from None
        self.supervisor = Supervisor(self.sc, link, self.inj)
        return self.session

    def _prepare(self) -> None:
        """Everything the loop needs that costs time, made while the motors are off."""
        sc = self.sc
        t_ref, ref_pos, ref_vel = reference_arrays(sc, self.cycles)
        self._plan = (ref_pos.tolist(), ref_vel.tolist(), t_ref.tolist())
        self._stalled = self.inj.stall_mask(self.cycles)
        if not self.lockstep:
            # The plan is millions of objects on a long run; a full collection of them
            # between ENABLE and the first command outlasts the DSP's watchdog. Collect
            # now, and keep them out of the collections the loop triggers.
            gc.collect()
            gc.freeze()
            self._frozen = True

    def _ready(self, meas: Measurement) -> None:
        """The primed measurement is in: the controller's first state, the loop."""
        assert self.link is not None and self.session is not None and self.supervisor is not None
        sc = self.sc
        ref_pos, ref_vel, t_s = self._plan
        plan = Plan(
            ref_pos,
            ref_vel,
            t_s,
            self._stalled,
            sc.controller,
            controller.initial_state(sc.controller, meas),
            self.cycles,
        )
        self.loop = ControlLoop(
            plan,
            self.link,
            self.session.peer,
            self.supervisor,
            self.rec,
            self.inj,
            self.interrupt,
            self.clock,
            wall_now=self.session.wall.now_ns,
            stopwatch=self.opt.stopwatch,
            period_s=sc.period_us * 1e-6,
            period_ns=self.period_ns,
            answer_timeout_ns=int(sc.host.answer_timeout_ms * 1e6),
            lockstep=self.lockstep,
            progress=self.opt.progress,
            on_first_cycle=lambda: self._phase("running"),
        )

    def _start_floor(self) -> None:
        """Real time: the concurrent floor's process, looping before anything moves.

        A stop signal during its start-up ends the wait for it; the run then stops
        here, before the bus is opened."""
        if not self.floor.enabled:
            return
        self._phase("starting the real-time floor")
        self.floor.start(
            warn=lambda text: self.rec.event(EventKind.NOTE, text, "WARN"),
            stop=self.interrupt.stop,
        )
        self.interrupt.check()

    # -- real time: the OS policy (the floor is ``self.floor``) -------------------------
    def _rt_settings(self) -> RtSettings:
        rt = self.sc.host.realtime
        request = self.opt.rt or rt.request
        if self.lockstep and request != "off":
            # a lock-step loop never blocks: under SCHED_FIFO it would starve its CPU
            self.notes.append(f"--rt={request} ignored: real-time policy is for realtime mode")
            request = "off"
        return RtSettings.of(rt, request)

    @contextmanager
    def _realtime(self, peer: Peer) -> Iterator[None]:
        """ENABLE and the loop under the requested OS policy (SCHED_FIFO, mlock, CPU, GC
        off), undone after; ``require`` refused raises ``SetupError`` before ENABLE.

        The emulator's DSP gets the policy too, since the loop waits for it: an in-process
        DSP thread here, on the loop's CPU one priority below the loop (they share one GIL;
        ``realtime`` says why below), a child process once it is up, on the other CPU at
        the loop's priority (``_adopt_child``)."""
        tid = peer.rt_tid if isinstance(peer, InProcessEmulator) else None
        try:
            with realtime_loop(
                self.rt,
                osapi=self.opt.realtime_os,
                warn=lambda text: self.rec.event(EventKind.REALTIME, text, "WARN"),
                companions=[tid] if tid is not None else [],
            ) as granted:
                self.rt_granted = granted
                yield
        except RealtimeError as exc:
            raise SetupError(f"{exc} (--rt=require)") from None

    def _measure_tick(self) -> None:
        """The kernel tick's grid, at the start of a real-time run: before the floor runs
        (its spin, one priority above, would hide the tick's steps) and before the loop's
        policy and its RLIMIT_RTTIME are applied (``measure_tick``: about six tick
        periods of spinning, under the policy only for that)."""
        if self.rt.request == "off":
            return
        if not self.rt.tick_clearance:
            self._tick = "host.realtime.tick_clearance is false"
        else:
            self._tick = measure_tick(self.rt, self.opt.realtime_os)

    def _first_deadline(self, enabled_ns: int) -> int:
        """The loop's first deadline: a period after ENABLE, or placed clear of the tick
        (``hil_bench.run.tick.first_deadline``: at most ``FIRST_LEAD_NS`` later than that)."""
        base = enabled_ns + self.period_ns
        g, tick = self.rt_granted, self._tick
        if self.rt.request == "off":
            return base
        if not isinstance(tick, TickGrid):
            g.tick_note = tick
            return base
        g.tick_period_us = tick.period_ns / 1000
        t0, placed = place(base, self.period_ns, tick, self.floor.offset_ns, self.clock.now_ns())
        if isinstance(placed, str):
            g.tick_note = placed
            return base
        g.tick_shift_us = round((t0 - base) / 1000, 1)
        g.tick_after_deadline_us = [round(x / 1000, 1) for x in placed.after_deadline_ns]
        return t0

    def _adopt_child(self, peer: Peer) -> None:
        """A ``--emulator process`` child gets the loop's policy only now that its DSP has
        answered: its interpreter's start-up at SCHED_FIFO held its CPU for up to 726 ms
        beside a cyclictest there (6.2 ms at normal priority; measured)."""
        pid = peer.rt_tid if isinstance(peer, ProcessEmulator) else None
        if pid is not None and self.rt_granted is not None:
            adopt(self.rt_granted, [pid])

    def _start_trace(self, run_dir: Path | None) -> bool:
        opt = self.opt
        self.trace = opt.trace
        own = False
        if (
            self.trace is None
            and opt.recording
            and (run_dir is not None or opt.spawn or opt.connect)
        ):
            # Real time: the writer gets its own process, so it cannot hold the loop's GIL.
            # Lock-step: a forked writer imports rerun and writes beside the run (start-up);
            # where it cannot be forked, a thread (a spawned process would start slower).
            path = run_dir / "trace.rrd" if run_dir else None
            in_thread = self.lockstep and not forkable()
            problem = choice_problem(path, opt.spawn, opt.connect, in_thread=in_thread)
            if problem is not None:  # HIL_BENCH_RECORDING_WRITER
                raise SetupError(problem)
            if in_thread:
                self.trace = RerunTrace(path, root=opt.root, spawn=opt.spawn, connect=opt.connect)
            else:
                self.trace = ProcessTrace(
                    path, root=opt.root, spawn=opt.spawn, connect=opt.connect,
                    chunk_rows=None if self.lockstep else 1000, fork=self.lockstep,
                    lossless=self.lockstep,
                    flush_rows=LOCKSTEP_FLUSH_ROWS if self.lockstep else 100,
                )  # fmt: skip
            own = True
        self.rec.trace = self.trace
        if run_dir is not None and opt.canlog:
            # A writer process: no thread of this process may hold the GIL (real time: the
            # deadlines; lock-step: a thread formatting every frame costs the loop a third).
            # Lock-step forks it, losslessly; where it cannot fork, a thread.
            fork = self.lockstep and forkable()
            self.canlog = TrafficLog(
                run_dir / f"traffic{opt.canlog}",
                epoch_s=time.time(),
                process=fork or not self.lockstep,
                fork=fork,
                lossless=self.lockstep,
                batch_frames=LOCKSTEP_BATCH_FRAMES if self.lockstep else FRAMES_PER_BATCH,
            )
        return own

    # -- the run -----------------------------------------------------------------------
    def run(self) -> RunResult:
        opt = self.opt
        run_dir = opt.out_dir
        with _signals(self.interrupt, opt.handle_sigint):
            if run_dir is not None:
                run_dir.mkdir(parents=True, exist_ok=True)
            own_trace = False
            decision = END
            setup_error: SetupError | None = None
            peer: Peer | None = None
            reference: FloorReference | None = None
            wall0 = time.perf_counter()
            try:
                try:
                    own_trace = self._start_trace(run_dir)
                    self._measure_tick()  # before the floor, whose spin would hide it
                    self._start_floor()  # its start-up overlaps the bench's own
                    self._prepare()  # before the peer runs, and long before ENABLE
                    self.interrupt.check()  # a signal before the bus opens: nothing opened
                    self._phase("opening the bus")
                    bus, peer = self._open()
                    session = self._connect(bus, peer)
                    self._phase("waiting for the DSP")
                    with self._realtime(peer):  # from before ENABLE: --rt=require refuses unmoved
                        enabled_ns = session.bring_up(self._ready)
                        self._adopt_child(peer)
                        assert self.loop is not None
                        self.pacer = Pacer(
                            self.clock, self.period_ns,
                            self._first_deadline(enabled_ns),
                            realtime=not self.lockstep,
                        )  # fmt: skip
                        self.inj.arm(self.pacer.t0_ns)  # time zero of the faults; plausibility
                        with self.floor.beside(self.pacer.t0_ns):
                            self.loop.run(self.pacer)
                except Stop as exc:
                    decision = exc.decision
                except LinkError as exc:
                    decision = StopDecision(StopKind.ABORT, str(exc))
                except can.CanError as exc:  # the bus failed under the loop (interface down)
                    decision = StopDecision(
                        StopKind.ABORT, f"CAN bus error on {self.bus_name}: {explain(exc)}"
                    )
                except SetupError as exc:
                    setup_error = exc
                except Exception as exc:  # a bug must still leave the hand safe and the data saved
                    decision = StopDecision(StopKind.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}")
                if decision is not END:
                    self._stop_event(decision)
            finally:
                wall_s = time.perf_counter() - wall0
                self._phase("stopping")
                stop_info = shut_down(self.session, self.rec)  # always, even on BaseException
                if self._frozen:
                    gc.unfreeze()
                reference = self.floor.reference()  # its ticks beside the loop
                if setup_error is not None:
                    self._close(peer, own_trace)
            if setup_error is not None:
                raise setup_error
            first_write: str | None = None
            if self.trace is not None:  # written while the run is assessed
                try:
                    self.trace.send_pending(self.rec.buf, self.opt.root or None)
                except Exception as exc:  # as at close: the report says so
                    self.trace.error = exc
            try:
                record = self._record(decision, stop_info, reference, wall_s)
                report = assess(self.sc, record)
                if run_dir is not None:  # first, so nothing at close time can lose it
                    first_write = try_write_report(run_dir, report)
            finally:
                self._close(peer, own_trace)
            late_error = repr(self.trace.error) if self.trace and self.trace.error else None
            artifact_errors = self._artifact_errors(own_trace)
            if late_error is None:  # a truncated file is a recording error, whatever it said
                late_error = next((e for e in artifact_errors if e.startswith("trace.rrd")), None)
            if run_dir is not None and (
                first_write or artifact_errors or late_error != report.recording_error
            ):
                report = with_artifact_errors(
                    dataclasses.replace(report, recording_error=late_error), artifact_errors
                )
                last_write = try_write_report(run_dir, report)
                if last_write is not None:  # the caller says so on stderr
                    report = with_artifact_errors(report, [last_write])
        if self.interrupt.signum is not None and decision.kind is not StopKind.INTERRUPTED:
            # A signal while stopping for another reason: still the caller's to act on.
            decision = dataclasses.replace(
                self.interrupt.decision(), reason=decision.reason, expected=decision.expected
            )
        return RunResult(report, self.rec.buf, self.rec.events, run_dir, decision)

    def _phase(self, name: str) -> None:
        if self.opt.on_phase is not None:
            try:
                self.opt.on_phase(name)
            except Exception as exc:  # a broken observer must not stop a safe stop
                self.notes.append(f"phase observer failed: {exc!r}")

    def _stop_event(self, d: StopDecision) -> None:
        if d.kind is StopKind.INTERNAL_ERROR:
            self.rec.event(EventKind.ABORT, f"internal error: {d.reason}", "ERROR")
        elif d.expected:
            self.rec.event(EventKind.STOP, d.reason, "INFO")
        else:
            self.rec.event(EventKind.ABORT, d.reason, "ERROR")

    def _record(
        self,
        decision: StopDecision,
        stop_info: Any,
        reference: FloorReference | None,
        wall_s: float,
    ) -> RunRecord:
        link, sup = self.link, self.supervisor
        counters = Counters()
        if link is not None:
            counters = Counters(
                sent=link.frames_sent,
                received=link.frames_received,
                rejected=link.receiver.rejected,
                missing=sup.missing if sup is not None else 0,
                dsp_rejected=link.dsp_rejected,
                status=link.status_count,
                error_frames=dict(link.error_frames),
                skipped_cycles=self.pacer.skipped if self.pacer is not None else 0,
                torque_limited_cycles=sup.limited if sup is not None else 0,
            )
        return RunRecord(
            buf=self.rec.buf,
            events=self.rec.events,
            ctrl_events=self.rec.ctrl_events,
            decision=decision,
            stop=stop_info,
            inj=self.inj,
            shortened=self.shortened,
            cycles=self.cycles,
            lockstep=self.lockstep,
            bus=self.bus_name,
            placement=self.opt.emulator,
            counters=counters,
            samples=self.loop.samples if self.loop is not None else Samples(),
            faults_seen=dict(link.faults_seen) if link is not None else {},
            dsp_intervals_us=list(link.dsp_intervals_us) if link is not None else [],
            fault_rx_ns=link.fault_rx_ns if link is not None else None,
            last_cmd_ns=link.last_cmd_ns if link is not None else 0,
            reference=reference,
            realtime=RealtimeInfo(**self.rt_granted.as_dict()),
            wall_s=wall_s,
            notes=self.notes,
            traffic_log=self.canlog.path.name if self.canlog is not None else None,
            replay=ReplayInfo(**self._replay.command_differences())
            if self._replay is not None
            else None,
            recording="trace.rrd" if self.trace is not None and self.opt.out_dir else None,
            recording_error=repr(self.trace.error) if self.trace and self.trace.error else None,
        )

    def _artifact_errors(self, own_trace: bool) -> list[str]:
        """What could not be written (traffic log, recording): the evidence is incomplete."""
        out = []
        if self.canlog is not None and self.canlog.error is not None:
            out.append(f"{self.canlog.path.name}: {self.canlog.error}")
        if own_trace and self.opt.out_dir is not None:
            problem = rrd_problem(self.opt.out_dir / "trace.rrd")
            if problem is not None:
                out.append(problem)
        return out

    def _close(self, peer: Peer | None, own_trace: bool) -> None:
        self.floor.close()
        if self.canlog is not None:
            try:
                self.canlog.close()
            except Exception as exc:  # the trace, the bus and the peer must still be closed
                self.canlog.error = self.canlog.error or exc
        if self.trace is not None:
            try:
                self.trace.finish(self.rec.buf, self.opt.root or None)
                if own_trace:
                    self.trace.close()
            except Exception as exc:  # the bus and the peer must still be closed
                self.trace.error = exc
        if self.link is not None:
            self.link.bus.shutdown()
        if peer is not None:
            peer.close()


def run_scenario(scenario: Scenario, options: RunOptions | None = None) -> RunResult:
    """Run one scenario; see ``Runner``."""
    return Runner(scenario, options or RunOptions()).run()


__all__ = [
    "COLUMNS",
    "PHASES",
    "STOP_SIGNALS",
    "RunOptions",
    "RunResult",
    "Runner",
    "SetupError",
    "StopKind",
    "run_scenario",
]
