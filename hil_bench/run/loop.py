"""The 1 kHz control loop: read, update, write, record; the stop policy is elsewhere.

Each cycle: wait for the deadline (``Pacer``), let the ``Supervisor`` judge
what the ``Link`` knows, step the controller (a pure function), send the
limited command, let a lock-step peer answer, collect the answer, write the
trace row (``Recorder``). Any reason to stop is raised as ``Stop``; the runner
owns the one safety exit (``session.shut_down``) for all of them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hil_bench.bus.codec import ActuatorCommand
from hil_bench.control import ControllerState, Reference
from hil_bench.control import hybrid as controller
from hil_bench.control.params import ControllerParams
from hil_bench.core.clock import Clock
from hil_bench.faults.injection import Injection
from hil_bench.output.trace import EventKind, Recorder
from hil_bench.run.link import Link
from hil_bench.run.pacer import Pacer
from hil_bench.run.peer import Peer
from hil_bench.run.supervisor import Interrupt, Stop, StopDecision, StopKind, Supervisor

Pair = tuple[float, float]

#: Real time: the wait for an answer ends this long before the next deadline, so that a
#: wait that times out returns before the next cycle's spin (the clock's 200 µs) begins;
#: ending 50 µs before it, a timed-out wait ran into the next cycle and made it late.
#: Never more than half the period: at a short period (the schema allows 250 µs) the wait
#: keeps half of it. A later answer is not lost: the next cycle's poll takes it, and it
#: still answers the latest command.
ANSWER_MARGIN_NS = 300_000


@dataclass
class Plan:
    """Everything the loop needs that costs time, made while the motors are off."""

    ref_pos: Sequence[Sequence[float]]
    ref_vel: Sequence[Sequence[float]]
    t_s: Sequence[float]
    stalled: Sequence[bool]  # per cycle: the command task is frozen (host_stall)
    params: ControllerParams
    state: ControllerState
    cycles: int


@dataclass
class Samples:
    """Per-cycle timing samples the report summarises (real time only)."""

    latency_us: list[float] = field(default_factory=list)  # answer received -> cycle woke
    rtt_us: list[float] = field(default_factory=list)  # command sent -> answer received
    # the loop's own span on the stopwatch, first cycle's start to the last one's end: the
    # run's wall time also holds the set-up, the bring-up and the stop
    loop_ns: int = 0


@dataclass
class ControlLoop:
    plan: Plan
    link: Link
    peer: Peer
    supervisor: Supervisor
    recorder: Recorder
    inj: Injection
    interrupt: Interrupt
    clock: Clock
    wall_now: Callable[[], int]
    stopwatch: Callable[[], int]
    period_s: float
    period_ns: int
    answer_timeout_ns: int
    lockstep: bool
    progress: Callable[[int, int], None] | None = None
    on_first_cycle: Callable[[], None] | None = None
    samples: Samples = field(default_factory=Samples)

    def run(self, pacer: Pacer) -> None:
        """All cycles, or until a ``Stop`` is raised."""
        start_ns = self.stopwatch()
        try:
            self._cycles(pacer, self.plan.cycles)
        finally:
            self.samples.loop_ns = self.stopwatch() - start_ns
        self.link.poll()  # the answers to the last command, and any status, before stopping

    def _cycles(self, pacer: Pacer, n: int) -> None:
        plan, link, sup, rec, peer = self.plan, self.link, self.supervisor, self.recorder, self.peer
        rp, rv, tt, stalled = plan.ref_pos, plan.ref_vel, plan.t_s, plan.stalled
        cstate, params, dt_s, stopwatch = plan.state, plan.params, self.period_s, self.stopwatch
        # the per-cycle calls as locals: each attribute lookup is paid every cycle
        wait, skip, at, cycle_row, control_events = (
            pacer.wait,
            pacer.skip,
            rec.at,
            rec.cycle_row,
            rec.control_events,
        )
        check_interrupt, peer_failure, observe, exchange = (
            self.interrupt.check,
            peer.failure,
            self.inj.observe,
            self._exchange,
        )
        sup_dsp, freshness, joint_range, limit = (
            sup.dsp,
            sup.freshness,
            sup.joint_range,
            sup.limit,
        )
        step, poll_first = controller.step, not peer.pumped  # pumped: all came in the last pump
        timed = not self.lockstep
        stepped = -1  # the last cycle the controller ran: skipped and stalled cycles do not
        for k in range(n):
            deadline, woke = wait(k)
            w0 = stopwatch()
            t_s = tt[k]
            at(k, t_s)
            if skip(k, n, woke - deadline):
                rec.skipped_row(k, t_s, (woke - deadline) / 1000.0)
                continue
            check_interrupt()
            failure = peer_failure()
            if failure:
                raise Stop(StopDecision(StopKind.ABORT, failure))
            if stalled[k]:
                self._stalled(k, stalled)
                continue
            if poll_first:
                link.poll()
            sup_dsp(k, t_s)
            fresh = freshness(k, t_s)
            if fresh and timed:
                self.samples.latency_us.append((woke - link.meas_rx_ns) / 1000.0)
            meas = link.meas
            assert meas is not None  # primed before ENABLE
            joint_range(meas)
            pos, vel = rp[k], rv[k]
            ref = Reference(t_s, (pos[0], pos[1]), (vel[0], vel[1]))
            c0 = stopwatch()
            # the controller's time step is the time since its last step: after skipped or
            # stalled cycles a one-period dt would turn the angle moved meanwhile into a
            # velocity spike, and the D term into a saturated command
            # (× 1 is exact, so lock-step stays bit for bit)
            step_dt_s = dt_s * (k - stepped if stepped >= 0 else 1)
            stepped = k
            cstate, out, cevents = step(cstate, meas, ref, step_dt_s, params)
            c1 = stopwatch()
            observe(cstate.phase, ref)
            u = limit(*out.actuator_nmm)
            modes = out.modes
            exchange(ActuatorCommand(u, (int(modes[0]), int(modes[1]))), deadline)
            if cevents:
                control_events(k, cevents)
            w1 = stopwatch()
            dsp_state = link.dsp_state
            cycle_row(
                k,
                t_s,
                pos,
                vel,
                meas,
                out,
                u,
                lateness_us=(woke - deadline) / 1000.0,
                ctrl_us=(c1 - c0) / 1000.0,
                loop_us=(w1 - w0) / 1000.0,
                fresh=fresh,
                dsp_state=float(dsp_state if dsp_state is not None else -1),
            )
            if k == 0 and self.on_first_cycle is not None:
                self.on_first_cycle()
            if self.progress is not None and k % 500 == 0:
                self.progress(k, n)

    def _stalled(self, k: int, stalled: Sequence[bool]) -> None:
        """The command task is frozen; frames still arrive and are time-stamped,
        as a CAN controller's hardware timestamps would be."""
        self.peer.pump()
        self.link.poll()
        self.recorder.stalled_row(k, self.plan.t_s[k])
        if k == 0 or not stalled[k - 1]:
            self.recorder.event(EventKind.FAULT_INJECTED, "host stall: no commands sent", "WARN")

    def _exchange(self, cmd: ActuatorCommand, deadline_ns: int) -> None:
        """Send the command, let the peer answer, and wait for the answer if it runs apart."""
        link, peer = self.link, self.peer
        seq = link.command(cmd)
        sent_ns = link.last_cmd_ns
        peer.pump()
        link.poll()
        if peer.pumped or link.answered(seq):
            return
        # lock-step: wait for the remote DSP (wall time); real time: until shortly before
        # the next deadline (``ANSWER_MARGIN_NS``), after which a late answer is missing
        if self.lockstep:
            link.await_answer(seq, self.wall_now() + self.answer_timeout_ns, self.wall_now)
        else:
            limit = deadline_ns + self.period_ns - min(ANSWER_MARGIN_NS, self.period_ns // 2)
            if link.await_answer(seq, limit, self.clock.now_ns):
                self.samples.rtt_us.append((link.meas_rx_ns - sent_ns) / 1000.0)


__all__ = ["ANSWER_MARGIN_NS", "ControlLoop", "Plan", "Samples"]
