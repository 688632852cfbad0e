"""Fault injection: the schema of a scenario's ``faults:`` section.

Each fault is scheduled by time (``at_s``) or by cycle (``at_cycle``), lasts
``duration_s`` (omitted: to the end of the run) and has its own parameters.
Faults are injected where they would happen on a real bench: in the host's
loop (a stalled host), in a bus wrapper between the runner and the bus, or in
the emulated firmware, sensors and plant; never by branches in the controller.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from hil_bench.declared import Declared, param


class _Fault(Declared):
    at_s: float | None = param(None, unit="s", ge=0, doc="start time (or give at_cycle)")
    at_cycle: int | None = param(None, unit="cycles", ge=0, doc="start cycle (or give at_s)")
    duration_s: float | None = param(None, unit="s", gt=0, doc="omitted: to the end of the run")

    @model_validator(mode="after")
    def _one_start(self) -> _Fault:
        if (self.at_s is None) == (self.at_cycle is None):
            raise ValueError("give exactly one of at_s or at_cycle")
        return self

    def start_s(self, period_us: int) -> float:
        if self.at_s is not None:
            return self.at_s
        assert self.at_cycle is not None
        return self.at_cycle * period_us * 1e-6

    def end_s(self, period_us: int) -> float:
        if self.duration_s is None:
            return float("inf")
        return self.start_s(period_us) + self.duration_s


class HostStall(_Fault):
    """The host loop stops (no commands sent, nothing received) for ``duration_s``."""

    kind: Literal["host_stall"]


FaultSpec = Annotated[HostStall, Field(discriminator="kind")]
