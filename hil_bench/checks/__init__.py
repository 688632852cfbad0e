"""Checks: pure functions from a finished run's trace and events to metrics and verdicts.

Every ``expect`` entry of a scenario becomes one named ``CheckResult`` with its
value, its limit and its verdict. A check that cannot be judged (the run was
shortened, or timing in lock-step) says so instead of passing silently.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class CheckResult:
    name: str
    value: Any
    limit: Any
    passed: bool
    judged: bool = True
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        d = {"name": self.name, "value": self.value, "limit": self.limit, "passed": self.passed}
        if not self.judged:
            d["judged"] = False
        if self.note:
            d["note"] = self.note
        return d


def at_most(name: str, value: float | int | None, limit: float | int | None) -> CheckResult | None:
    """``value <= limit``; a missing value (nothing to measure) fails."""
    if limit is None:
        return None
    if value is None:
        return CheckResult(name, None, limit, False, note="nothing to measure")
    return CheckResult(name, _r(value), limit, bool(value <= limit))


def _r(value: float | int) -> float | int:
    return round(float(value), 6) if isinstance(value, float) else value
