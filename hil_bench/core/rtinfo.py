"""``host.realtime``: what a real-time loop asked of the OS and what the OS granted.

Declared once, below the two layers that use it: ``hil_bench.run.realtime``
fills one in while the loop runs (a SIGXCPU may still set ``demoted``), and
``hil_bench.output.report`` carries it in the report and reads it back.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

RtRequest = Literal["off", "try", "require"]


@dataclass
class RealtimeInfo:
    """The policy asked for and granted; ``request`` "off": nothing was asked."""

    request: RtRequest = "off"
    policy: str | None = None  # "SCHED_FIFO" when granted
    priority: int | None = None
    loop_cpus: list[int] | None = None
    emulator_cpu: int | None = None
    mlock: bool = False
    gc_frozen: bool = False
    rttime_limit_ms: float | None = None
    demoted: bool = False  # SIGXCPU: the loop ran without blocking past the limit
    companions: int = 0  # threads given the same policy (the in-process emulator's DSP)
    refused: list[str] = field(default_factory=list)
    # the kernel's scheduler tick (``hil_bench.run.tick``): its period, where it falls after
    # the loop's deadlines once placed, how far the first deadline moved for it (negative:
    # earlier) from a period after ENABLE
    tick_period_us: float | None = None
    tick_after_deadline_us: list[float] | None = None
    tick_shift_us: float | None = None
    tick_note: str | None = None  # why the loop was not placed clear of the tick

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    as_dict = to_json
