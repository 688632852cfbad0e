"""A ``can.BusABC`` between the runner and the bus that injects bus faults.

The runner talks to a ``FaultBus`` exactly as to any python-can bus; nothing
in the runner or the controller knows that faults exist. ``send`` is the
direction to the DSP (``to_dsp``), ``recv`` the direction to the host
(``to_host``). Each scheduled fault acts on the frames that pass while it is
active (``hil_bench.scenario.faults`` has the kinds):

- drop, delay, duplicate, reorder (swap consecutive pairs), corrupt a byte,
  wrong DLC: on the frame's bytes, as a broken transceiver or gateway would;
- stale alive counter: the frame is decoded and re-encoded by
  ``hil_bench.bus.codec`` with the previous counter and a *valid* CRC, so only
  the E2E counter check can catch it;
- flood: frames with an id outside the DBC at ``rate_hz``, handed to the host
  and/or sent to the DSP;
- silence: nothing passes (bus-off as seen from the host): sent frames are
  discarded without an error (a controller without acknowledgement keeps
  retrying, it does not raise), received frames never arrive.

Time comes from the runner's clock, relative to ``arm(t0_ns)`` (the first
cycle of the control loop); before ``arm`` every frame passes untouched.
Random choices (``percent`` drops, flood payloads) come from a generator
seeded with the scenario seed and the fault's index: a lock-step run with
faults is bit-for-bit repeatable.
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import random
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import can
from can.typechecking import CanFilters

from hil_bench.bus.codec import Check, Receiver, Sender
from hil_bench.bus.message import copy_message
from hil_bench.core.clock import Clock
from hil_bench.scenario.faults import (
    BusCorrupt,
    BusDelay,
    BusDrop,
    BusDuplicate,
    BusFlood,
    BusReorder,
    BusSilence,
    BusStaleCounter,
    BusWrongDlc,
    _BusFault,
)

#: Most flood frames generated in one call (after a stall, no unbounded burst).
MAX_FLOOD_BURST = 10_000


@dataclass
class _Active:
    index: int
    spec: _BusFault
    start_ns: int
    end_ns: int | None
    ids: frozenset[int] | None
    rng: random.Random
    remaining: int | None = None  # count-limited faults
    held: can.Message | None = None  # reorder
    emitted: int = 0  # flood
    affected: int = 0  # frames dropped, delayed, altered or generated
    first_ns: int | None = None  # when it first touched a frame (relative)
    last_counter: dict[int, int] = field(default_factory=dict)  # stale counter: before it
    stuck_counter: dict[int, int] = field(default_factory=dict)  # stale counter: the repeated one


class _Path:
    """One direction through the wrapper: the faults that act on it and their state."""

    def __init__(self, name: str, items: list[_Active], decode_as: str) -> None:
        self.name = name
        self.items = items
        self._receiver = Receiver(decode_as, max_counter_gap=15)
        self._sender = Sender("FAULT_INJECTOR")
        self._seq = itertools.count()
        self.delayed: list[tuple[int, int, can.Message]] = []  # (release_ns, seq, msg)

    def _matches(self, item: _Active, msg: can.Message) -> bool:
        return item.ids is None or msg.arbitration_id in item.ids

    def _take(self, item: _Active) -> bool:
        """Count one affected frame; False once a ``count`` is used up."""
        if item.remaining is not None:
            if item.remaining <= 0:
                return False
            item.remaining -= 1
        return True

    def process(self, msg: can.Message, rel_ns: int, abs_ns: int) -> list[can.Message]:
        """The frames that leave the wrapper now for ``msg`` entering it (delayed ones later)."""
        frames = [msg]
        for item in self.items:
            spec = item.spec
            active = item.start_ns <= rel_ns and (item.end_ns is None or rel_ns < item.end_ns)
            if not active:
                if item.held is not None:  # a reorder that ended: let its frame go
                    frames.append(item.held)
                    item.held = None
                if isinstance(spec, BusStaleCounter) and rel_ns < item.start_ns:
                    for f in frames:  # the counter that will get stuck
                        if self._matches(item, f):
                            self._note_counter(item, f)
                continue
            out: list[can.Message] = []
            for f in frames:
                if isinstance(spec, BusFlood) or not self._matches(item, f):
                    out.append(f)
                    continue
                out += self._apply(item, f, rel_ns, abs_ns)
            frames = out
        return frames

    def _touch(self, item: _Active, rel_ns: int) -> None:
        item.affected += 1
        if item.first_ns is None:
            item.first_ns = rel_ns

    def _apply(self, item: _Active, f: can.Message, rel_ns: int, abs_ns: int) -> list[can.Message]:
        spec = item.spec
        if isinstance(spec, BusSilence):
            self._touch(item, rel_ns)
            return []
        if isinstance(spec, BusDrop):
            hit = (
                self._take(item)
                if spec.count is not None
                else item.rng.random() * 100.0 < (spec.percent or 0.0)
            )
            if hit:
                self._touch(item, rel_ns)
                return []
            return [f]
        if isinstance(spec, BusDelay):
            self._touch(item, rel_ns)
            release = abs_ns + round(spec.delay_ms * 1e6)
            heapq.heappush(self.delayed, (release, next(self._seq), f))
            return []
        if isinstance(spec, BusDuplicate):
            if self._take(item):
                self._touch(item, rel_ns)
                return [f, copy_message(f)]
            return [f]
        if isinstance(spec, BusReorder):
            self._touch(item, rel_ns)
            if item.held is None:
                item.held = f
                return []
            held, item.held = item.held, None
            return [f, held]
        if isinstance(spec, BusCorrupt):
            if not f.data or not self._take(item):
                return [f]
            self._touch(item, rel_ns)
            data = bytearray(f.data)
            data[spec.byte % len(data)] ^= spec.xor
            return [copy_message(f, data=data)]
        if isinstance(spec, BusWrongDlc):
            if not self._take(item):
                return [f]
            self._touch(item, rel_ns)
            n = len(f.data)
            dlc = spec.dlc if spec.dlc != n else (n - 1 if n > 0 else 1)
            return [copy_message(f, data=bytes(f.data[:dlc]) + bytes(max(0, dlc - n)))]
        if isinstance(spec, BusStaleCounter):
            return [self._stale(item, f, rel_ns)]
        return [f]  # pragma: no cover - every bus kind is handled above

    def _decode(self, f: can.Message) -> Any:
        self._receiver.resync()
        rx = self._receiver.receive(f)
        return rx.frame if rx.check is Check.OK else None

    def _note_counter(self, item: _Active, f: can.Message) -> None:
        frame = self._decode(f)
        if frame is not None:
            item.last_counter[f.arbitration_id] = frame.counter

    def _stale(self, item: _Active, f: can.Message, rel_ns: int) -> can.Message:
        """The counter stops: every affected frame repeats the last one before the fault."""
        frame = self._decode(f)
        if frame is None:
            return f
        fid = f.arbitration_id
        stuck = item.stuck_counter.get(fid)
        if stuck is None:
            stuck = item.last_counter.get(fid)
            if stuck is None:  # no frame of this id seen yet: nothing to repeat
                item.last_counter[fid] = frame.counter
                return f
        if not self._take(item):
            return f
        item.stuck_counter[fid] = stuck
        self._touch(item, rel_ns)
        out = self._sender.encode(frame, counter=stuck)
        out.timestamp = f.timestamp
        out.channel = f.channel
        return out

    def due(self, abs_ns: int) -> list[can.Message]:
        out: list[can.Message] = []
        while self.delayed and self.delayed[0][0] <= abs_ns:
            out.append(heapq.heappop(self.delayed)[2])
        return out

    def next_release_ns(self) -> int | None:
        return self.delayed[0][0] if self.delayed else None


class FaultBus(can.BusABC):
    """Wraps ``inner`` (the runner's bus); see the module docstring."""

    def __init__(
        self,
        inner: can.BusABC,
        faults: Sequence[tuple[int, _BusFault]],
        clock: Clock,
        period_us: int,
        seed: int = 0,
    ) -> None:
        self.inner = inner
        self.clock = clock
        self.t0_ns: int | None = None
        self._rxq: deque[can.Message] = deque()
        self.items: list[_Active] = []
        self._twins: list[_Active] = []  # the to_dsp half of direction: both
        to_dsp: list[_Active] = []
        to_host: list[_Active] = []
        self.floods: list[_Active] = []
        for index, spec in faults:
            item = _Active(
                index,
                spec,
                spec.start_ns(period_us),
                spec.end_ns(period_us),
                spec.frame_ids(),
                random.Random(seed * 1_000_003 + index),
                remaining=getattr(spec, "count", None),
            )
            self.items.append(item)
            if isinstance(spec, BusFlood):
                self.floods.append(item)
                continue
            if spec.direction in ("to_dsp", "both"):
                twin = item if spec.direction == "to_dsp" else _clone(item)
                to_dsp.append(twin)
                if twin is not item:
                    self._twins.append(twin)
            if spec.direction in ("to_host", "both"):
                to_host.append(item)
        self._tx = _Path("to_dsp", to_dsp, decode_as="FINGER_DSP")
        self._rx = _Path("to_host", to_host, decode_as="HOST")
        self.channel_info = f"fault injection over {getattr(inner, 'channel_info', '?')}"
        self._init_done = False
        super().__init__(channel=getattr(inner, "channel", None) or "faultbus")
        self._init_done = True

    # -- schedule ---------------------------------------------------------------------------
    def arm(self, t0_ns: int) -> None:
        """Time zero of the schedule (the first control cycle, on the runner's clock)."""
        self.t0_ns = t0_ns

    def affected(self) -> dict[int, tuple[int, int | None]]:
        """Per fault index: (frames affected, first touch in ns from arm)."""
        out: dict[int, tuple[int, int | None]] = {}
        for item in [*self.items, *self._twins]:
            n, first = out.get(item.index, (0, None))
            firsts = [x for x in (first, item.first_ns) if x is not None]
            out[item.index] = (n + item.affected, min(firsts) if firsts else None)
        return out

    def _rel(self) -> tuple[int, int] | None:
        if self.t0_ns is None:
            return None
        now = self.clock.now_ns()
        return now - self.t0_ns, now

    def _silenced(self, rel_ns: int, direction: str) -> bool:
        path = self._tx if direction == "to_dsp" else self._rx
        return any(
            isinstance(i.spec, BusSilence)
            and i.start_ns <= rel_ns
            and (i.end_ns is None or rel_ns < i.end_ns)
            for i in path.items
        )

    def _flood(self, rel_ns: int, abs_ns: int) -> None:
        for item in self.floods:
            spec = item.spec
            assert isinstance(spec, BusFlood)
            if rel_ns < item.start_ns:
                continue
            until = rel_ns if item.end_ns is None else min(rel_ns, item.end_ns - 1)
            due = int((until - item.start_ns) * spec.rate_hz // 1_000_000_000) + 1
            n = min(due - item.emitted, MAX_FLOOD_BURST)
            if n <= 0:
                continue
            item.emitted = due
            for _ in range(n):
                data = bytes(item.rng.getrandbits(8) for _ in range(spec.dlc))
                msg = can.Message(
                    arbitration_id=spec.arbitration_id,
                    data=data,
                    is_extended_id=False,
                    timestamp=abs_ns / 1e9,
                )
                self._touch_flood(item, rel_ns)
                if spec.direction in ("to_host", "both") and not self._silenced(rel_ns, "to_host"):
                    self._rxq.append(msg)
                if spec.direction in ("to_dsp", "both") and not self._silenced(rel_ns, "to_dsp"):
                    with contextlib.suppress(can.CanError):
                        self.inner.send(msg)

    @staticmethod
    def _touch_flood(item: _Active, rel_ns: int) -> None:
        item.affected += 1
        if item.first_ns is None:
            item.first_ns = rel_ns

    def _tick(self) -> tuple[int, int] | None:
        t = self._rel()
        if t is None:
            return None
        rel, now = t
        if self.floods:
            self._flood(rel, now)
        for msg in self._tx.due(now):
            self.inner.send(msg)
        self._rxq.extend(self._rx.due(now))
        return t

    # -- BusABC -----------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t = self._tick()
        if t is None:
            self.inner.send(msg, timeout)
            return
        rel, now = t
        for out in self._tx.process(msg, rel, now):
            self.inner.send(out, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        t = self._tick()
        if t is None:
            return self.inner.recv(timeout)
        if self._rxq:
            return self._rxq.popleft()
        while True:  # everything already waiting, without blocking
            msg = self.inner.recv(0.0)
            if msg is None:
                break
            self._rxq.extend(self._rx.process(msg, *self._rel_now()))
            if self._rxq:
                return self._rxq.popleft()
        if timeout is not None and timeout <= 0:
            return None
        wait = timeout
        release = self._rx.next_release_ns()
        if release is not None:
            until = max(release - self.clock.now_ns(), 0) / 1e9
            wait = until if wait is None else min(wait, until)
        msg = self.inner.recv(wait)
        if msg is not None:
            self._rxq.extend(self._rx.process(msg, *self._rel_now()))
        else:
            self._tick()
        return self._rxq.popleft() if self._rxq else None

    def _rel_now(self) -> tuple[int, int]:
        t = self._rel()
        assert t is not None
        return t

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def _apply_filters(self, filters: CanFilters | None) -> None:
        if self._init_done:
            self.inner.set_filters(filters)

    def fileno(self) -> int:
        return self.inner.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def _clone(item: _Active) -> _Active:
    """The same fault on the other direction: its own state, one shared count of affected."""
    return _Active(
        item.index,
        item.spec,
        item.start_ns,
        item.end_ns,
        item.ids,
        random.Random(item.rng.random()),
        remaining=item.remaining,
    )


__all__ = ["FaultBus"]
