"""The run's stop policy: each cycle, should the loop go on, and if not, why.

The supervisor reads what the link knows (the DSP's state, the freshness of the
latest measurement) and what the host wants (interrupts, limits) and answers
with a typed ``StopDecision``. The loop raises it as ``Stop``; the CLI picks
its exit code from ``StopKind``, never from a message text.
"""

from __future__ import annotations

import signal
import threading
from dataclasses import dataclass
from enum import Enum

from hil_bench.bus.codec import DspState, fault_names
from hil_bench.control import Measurement
from hil_bench.core import transmission
from hil_bench.faults.injection import Injection
from hil_bench.run.link import Link
from hil_bench.scenario.schema import Scenario


class StopKind(Enum):
    """Why a run stopped."""

    END = "end"  # the scenario ran to its end
    EXPECTED_FAULT = "expected_fault"  # the DSP tripped, and the scenario expects that fault
    HOST_SAFE_STOP = "host_safe_stop"  # the host stopped on its own (hold limit, DSP left ENABLED)
    ABORT = "abort"  # an unexpected fault, a limit, a lost peer or bus
    INTERRUPTED = "interrupted"  # a signal, or a stop requested by the caller
    INTERNAL_ERROR = "internal_error"  # a bug in the bench


@dataclass(frozen=True)
class StopDecision:
    kind: StopKind
    reason: str
    expected: bool = False  # the scenario wanted this stop: a stop, not an abort
    signal: int | None = None  # INTERRUPTED by this signal

    @property
    def aborted(self) -> bool:
        return not self.expected and self.kind is not StopKind.END

    @property
    def exit_code(self) -> int | None:
        """The shell's convention for a signal death (128 + n); None if not interrupted."""
        if self.kind is not StopKind.INTERRUPTED:
            return None
        return 128 + (self.signal if self.signal is not None else signal.SIGINT)


END = StopDecision(StopKind.END, "end of scenario", expected=True)


class Stop(Exception):
    """Raised with the decision wherever a run must stop; the runner catches it."""

    def __init__(self, decision: StopDecision) -> None:
        super().__init__(decision.reason)
        self.decision = decision


class Interrupt:
    """A stop asked from outside the loop: a signal, or the caller's ``threading.Event``."""

    def __init__(self, stop: threading.Event | None = None) -> None:
        self.stop = stop if stop is not None else threading.Event()
        self.signum: int | None = None

    def signal(self, signum: int) -> None:
        """Called from a signal handler: only flags, never raises."""
        if self.signum is None:
            self.signum = signum
        self.stop.set()

    @property
    def requested(self) -> bool:
        return self.stop.is_set() or self.signum is not None

    def decision(self) -> StopDecision:
        if self.signum is not None:
            name = signal.Signals(self.signum).name
            return StopDecision(StopKind.INTERRUPTED, f"interrupted ({name})", signal=self.signum)
        return StopDecision(StopKind.INTERRUPTED, "stopped by request")

    def check(self) -> None:
        """Raise ``Stop`` if a stop was asked (waits and set-up phases call this)."""
        if self.requested:
            raise Stop(self.decision())


#: ``DspState.ENABLED`` as a module constant: on Python 3.11 an ``Enum.MEMBER`` lookup goes
#: through the enum class's descriptor, and the cycle's path made two dozen of them.
_ENABLED = DspState.ENABLED


class Supervisor:
    """The per-cycle stop policy of one run; see the module docstring."""

    def __init__(self, scenario: Scenario, link: Link, inj: Injection) -> None:
        host = scenario.host
        self.link = link
        self.inj = inj
        self.expected_faults = set(scenario.expect.faults)
        self.max_missing = host.max_missing_cycles
        self.torque_limit_nmm = host.torque_limit_nmm
        margin = host.joint_limit_margin_deg
        (lo1, hi1), (lo2, hi2) = transmission.JOINT_RANGE_DEG
        self.range_deg = (lo1 - margin, hi1 + margin, lo2 - margin, hi2 + margin)
        self.missing = 0  # cycles without a fresh answer, in all
        self.consecutive_missing = 0
        self.limited = 0  # cycles whose command the host limited

    def _host_stop(self, why: str, cycle: int, suffix: str = "") -> Stop:
        reason = self.inj.host_stop(why, cycle) + suffix
        return Stop(
            StopDecision(StopKind.HOST_SAFE_STOP, reason, expected=self.inj.host_stop_expected)
        )

    def dsp(self, k: int, t_s: float) -> None:
        """Stop unless the DSP is ENABLED without a fault."""
        link = self.link
        state = link.dsp_state
        if state is _ENABLED:  # every cycle but the last: one lookup (see ``_ENABLED``)
            return
        if state is DspState.FAULT:
            names = fault_names(link.dsp_faults)
            unexpected = [x for x in names if x not in self.expected_faults]
            if unexpected or not names:
                raise Stop(
                    StopDecision(
                        StopKind.ABORT, f"DSP fault: {', '.join(names) or 'unknown'} (not expected)"
                    )
                )
            raise Stop(
                StopDecision(
                    StopKind.EXPECTED_FAULT,
                    f"DSP in FAULT ({', '.join(names)}), as expected",
                    expected=True,
                )
            )
        # not ENABLED, e.g. a reset: motors off, unasked
        name = state.name if state is not None else "?"
        self.inj.detect("dsp_not_enabled", f"DSP {name} without a request", k, t_s)
        raise self._host_stop(f"DSP left ENABLED for {name} unasked", k)

    def freshness(self, k: int, t_s: float) -> bool:
        """Is the latest measurement an answer to the latest command? Stops at the hold limit."""
        link = self.link
        if link.fresh:
            self.consecutive_missing = 0
            return True
        self.missing += 1
        self.consecutive_missing += 1
        self.inj.detect(
            "stale_measurement", f"no fresh answer to command {link.cmd_counter}", k, t_s
        )
        if self.consecutive_missing > self.max_missing:
            raise self._host_stop(
                f"hold limit: no valid sensor data for {self.consecutive_missing} cycles",
                k,
                f" on {link.bus_name}",
            )
        return False

    def joint_range(self, meas: Measurement) -> None:
        lo1, hi1, lo2, hi2 = self.range_deg
        q1, q2 = meas.joint_deg
        if not (lo1 <= q1 <= hi1 and lo2 <= q2 <= hi2):
            raise Stop(
                StopDecision(
                    StopKind.ABORT, f"host joint-range limit: joints at ({q1:.2f}, {q2:.2f}) deg"
                )
            )

    def limit(self, u1: float, u2: float) -> tuple[float, float]:
        """The host's own torque limit on each actuator command."""
        lim = self.torque_limit_nmm
        if not (-lim <= u1 <= lim and -lim <= u2 <= lim):
            self.limited += 1
            u1 = min(max(u1, -lim), lim)
            u2 = min(max(u2, -lim), lim)
        return u1, u2


__all__ = ["END", "Interrupt", "Stop", "StopDecision", "StopKind", "Supervisor"]
