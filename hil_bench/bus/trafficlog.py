"""The raw traffic log: every frame the host sent and received, in a standard format.

The loop only appends ``(msg, is_rx, t_s)`` to a batch for a writer process's pipe
(``TrafficLog(process=True)``), or to a writer thread's queue where no process can be
forked in lock-step;
the writer writes a candump ``.log`` (the default) itself, line by line from the frames'
fields, byte for byte what python-can's ``CanutilsLogWriter`` writes, and hands ``.asc``
and ``.blf`` to python-can's writers. Timestamps come from the run's clock (simulated
time in lock-step, the monotonic clock in real time) offset to the wall-clock epoch at
the start of the run. Every frame is labelled with the channel of the bus the
run opened, so a log from ``vcan0`` reads ``vcan0`` in candump and Vector tools.

In lock-step the simulated clock stands still while a command and its answers
cross the bus, so they would all carry one microsecond, which no 1 Mbit/s wire
can do. ``WireTimeline`` places them on a modelled wire instead: frames logged
at one instant by one side are pending together and leave in arbitration order
(lowest identifier first); each occupies the bus for its worst-case stuffed
length (``busload.frame_bits``) at the bit rate, and the next starts only when
the bus is free. The timestamp is the end of the frame, when a receiver sees it.
"""

from __future__ import annotations

import locale
import math
import queue
import threading
from collections.abc import Iterator
from operator import itemgetter
from pathlib import Path
from typing import Any, Final

import can
from can.io.canutils import CAN_ERR_BUSERROR, CAN_ERR_FLAG, CANFD_BRS, CANFD_ESI

from hil_bench.bus.busload import frame_bits
from hil_bench.bus.codec import contract
from hil_bench.bus.spool import WriterProcess

SUFFIXES = (".log", ".asc", ".blf")
DEFAULT_CHANNEL = "can0"

#: A frame as the writer takes it (and as it crosses the pipe to a writer process):
#: ``can.Message``'s fields, then ``is_rx`` and the run's time of it.
Wire = tuple[int, bool, bool, bool, int, bytes, bool, bool, bool, bool, float]
_ID: Final = 0
_EXT: Final = 1
_RTR: Final = 2
_ERR: Final = 3
_DLC: Final = 4
_DATA: Final = 5
_FD: Final = 6
_BRS: Final = 7
_ESI: Final = 8
_RX: Final = 9
_T: Final = 10
#: A frame and its time in the log (the wire's end of it, in lock-step).
Placed = tuple[Wire, float]


#: Logged for a channel BLF cannot number: no trailing digits, so BLF's writer uses its default.
BLF_UNNUMBERED = "unnumbered"


def logged_channel(path: Path, channel: str) -> str:
    """The channel as the log's format can store it. BLF numbers a channel from its name's
    trailing digits (python-can's ``channel2int``) plus one, in an unsigned 16-bit field: a
    name whose digits do not fit (a virtual bus's random hex) is logged as a name without
    digits, which BLF's writer stores as its default channel, or every frame would fail.
    A name, not None: a frame keeps its own channel when the copy is given None."""
    number = can.util.channel2int(channel)
    if path.suffix == ".blf" and number is not None and not 0 <= number < 0xFFFF:
        return BLF_UNNUMBERED
    return channel


def dbc_bitrate() -> int:
    """The contract's bit rate (the DBC's ``Baudrate`` attribute), 1 Mbit/s without one."""
    bitrate = contract().table.bitrate
    return bitrate if bitrate is not None else 1_000_000


class WireTimeline:
    """Lock-step frame times on a modelled CAN wire (see the module docstring)."""

    def __init__(self, bitrate: int) -> None:
        if bitrate <= 0:
            raise ValueError(f"bit rate must be > 0, not {bitrate}")
        self.bit_s = 1.0 / bitrate
        # each DLC's time on the wire, as ``frame_bits(dlc) * bit_s`` (the same float)
        self._frame_s = [frame_bits(dlc) * self.bit_s for dlc in range(65)]
        self.busy_until_s = -math.inf
        self._pending: list[Wire] = []

    def add(self, w: Wire) -> list[Placed]:
        """Queue one frame; returns the frames whose wire time is now known, in wire order."""
        pending = self._pending
        if pending and (w[_T] != pending[0][_T] or w[_RX] != pending[0][_RX]):
            out = self.flush()
            self._pending.append(w)
            return out
        pending.append(w)
        return []

    def flush(self) -> list[Placed]:
        """Place the pending frames: arbitration order, one after the other."""
        group = self._pending
        if len(group) > 1:  # most groups are one frame: nothing to order
            group.sort(key=itemgetter(_ID))  # stable
        self._pending = []
        out: list[Placed] = []
        busy_s, frame_s = self.busy_until_s, self._frame_s
        for w in group:
            busy_s = max(w[_T], busy_s) + frame_s[w[_DLC]]
            out.append((w, busy_s))
        self.busy_until_s = busy_s
        return out


class CandumpWriter:
    """A candump ``-L`` log (``.log``) written from the frames' fields, no ``can.Message``.

    Byte for byte python-can's ``CanutilsLogWriter`` (4.x), quirks included: a time
    before the first frame's is written as the first frame's; a channel of digits only
    gets ``can`` in front; an error frame is the bus-error id with no direction."""

    def __init__(self, path: Path) -> None:
        self.file = path.open("w", encoding=locale.getpreferredencoding(False))
        self.first_s: float | None = None

    def on_wire(self, w: Wire, timestamp: float, channel: str) -> None:
        if self.first_s is None:
            self.first_s = timestamp
        elif timestamp < self.first_s:
            timestamp = self.first_s
        if channel.isdigit():
            channel = f"can{channel}"
        if w[_ERR]:
            head = f"({timestamp:f}) {channel} {CAN_ERR_FLAG | CAN_ERR_BUSERROR:08X}#"
            eol = "\n"
        else:
            ident = f"{w[_ID]:08X}" if w[_EXT] else f"{w[_ID]:03X}"
            head = f"({timestamp:f}) {channel} {ident}#"
            eol = " R\n" if w[_RX] else " T\n"
        if w[_RTR]:
            self.file.write(f"{head}R{eol}")
        elif w[_FD]:
            flags = (CANFD_BRS if w[_BRS] else 0) | (CANFD_ESI if w[_ESI] else 0)
            self.file.write(f"{head}#{flags:X}{w[_DATA].hex().upper()}{eol}")
        else:
            self.file.write(f"{head}{w[_DATA].hex().upper()}{eol}")

    def stop(self) -> None:
        self.file.close()


class _MessageWriter:
    """python-can's writer for the suffix (``.asc``, ``.blf``), fed a ``can.Message`` a frame."""

    def __init__(self, path: Path) -> None:
        self._writer = can.Logger(str(path))

    def on_wire(self, w: Wire, timestamp: float, channel: str) -> None:
        msg = can.Message(
            timestamp=timestamp, arbitration_id=w[_ID], is_extended_id=w[_EXT],
            is_remote_frame=w[_RTR], is_error_frame=w[_ERR], channel=channel, dlc=w[_DLC],
            data=w[_DATA], is_fd=w[_FD], is_rx=w[_RX], bitrate_switch=w[_BRS],
            error_state_indicator=w[_ESI], check=False,
        )  # fmt: skip
        self._writer.on_message_received(msg)

    def stop(self) -> None:
        self._writer.stop()


class _LogFile:
    """The writing side, wherever it runs (the log's thread, or its writer process)."""

    def __init__(self, path: Path, epoch_s: float, channel: str, wire_bitrate: int | None):
        self.path = path
        self.epoch_s = epoch_s
        self.error: BaseException | None = None  # the first write failure, for the report
        self._writer: CandumpWriter | _MessageWriter | None = None
        self.set_bus(channel, wire_bitrate)
        try:
            self._writer = CandumpWriter(path) if path.suffix == ".log" else _MessageWriter(path)
        except OSError as exc:  # the run goes on; the report says the log is missing
            self.error = exc

    def set_bus(self, channel: str, wire_bitrate: int | None) -> None:
        self._log_channel = logged_channel(self.path, channel)
        self.timeline = WireTimeline(wire_bitrate) if wire_bitrate else None

    def add(self, w: Wire) -> None:
        self._write(self.timeline.add(w) if self.timeline is not None else [(w, w[_T])])

    def finish(self) -> BaseException | None:
        if self.timeline is not None:
            self._write(self.timeline.flush())
        self._stop_writer()
        return self.error

    def _write(self, placed: list[Placed]) -> None:
        for w, t_s in placed:
            if self._writer is None:
                return  # a write failed (disk full?): the rest would fail too
            try:
                self._writer.on_wire(w, self.epoch_s + t_s, self._log_channel)
            except OSError as exc:  # disk full, I/O error: stop writing, the report says so
                self.error = self.error or exc
                self._stop_writer()
            except Exception as exc:  # one odd frame: keep logging the rest, the report says so
                self.error = self.error or exc

    def _stop_writer(self) -> None:
        """Flush and close; a failure here (the last buffer, on a full disk) is recorded too."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.stop()
        except Exception as exc:
            self.error = self.error or exc


FRAMES_PER_BATCH = 64  # ≈20 cycles of traffic per pipe write


def to_wire(msg: can.Message, is_rx: bool, t_s: float) -> Wire:
    return (
        msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.dlc,
        bytes(msg.data), msg.is_fd, msg.bitrate_switch, msg.error_state_indicator, is_rx, t_s,
    )  # fmt: skip


def _write_log(
    items: Iterator[Any], path: Path, epoch_s: float, channel: str, wire_bitrate: int | None
) -> str | None:
    """The writer process (``TrafficLog(process=True)``): frame batches and bus changes."""
    log = _LogFile(path, epoch_s, channel, wire_bitrate)
    for kind, payload in items:
        if kind == "bus":
            log.set_bus(*payload)
        else:
            for w in payload:
                log.add(w)
    error = log.finish()
    return repr(error) if error is not None else None


class TrafficLog:
    """The loop's handle on the log: ``add`` is O(1) and does no I/O.

    ``process=False``: a writer thread of this process. ``process=True``: a writer
    process, fed frame batches through a non-blocking pipe (``hil_bench.bus.spool``), so
    no thread of the loop's process holds its GIL (formatting every frame in a thread
    costs the loop a third of its time, and each of its syscalls a GIL hand-over).
    Real time: a spawned one, and frames it could not take in time are dropped and
    counted in ``error``. ``fork`` (lock-step): forked, so it starts at once;
    ``lossless``: a writer that falls behind is waited for, never dropped from.
    """

    def __init__(
        self,
        path: Path,
        *,
        epoch_s: float,
        channel: str = DEFAULT_CHANNEL,
        wire_bitrate: int | None = None,
        process: bool = False,
        fork: bool = False,
        lossless: bool = False,
        batch_frames: int = FRAMES_PER_BATCH,
    ) -> None:
        """``wire_bitrate``: model wire times at this rate (lock-step); None: times as given."""
        if path.suffix not in SUFFIXES:
            raise ValueError(f"{path}: traffic log must end in one of {', '.join(SUFFIXES)}")
        self.path = path
        self.epoch_s = epoch_s
        self.channel = channel
        self.count = 0
        self.dropped = 0  # frames the writer process could not take in time (not logged)
        self._refused = 0  # the sends of those frames (each one batch)
        self.error: BaseException | None = None  # the first write failure, for the report
        self._batch: list[Wire] = []
        self.batch_frames = batch_frames  # frames per pipe write (a writer process)
        self._proc: WriterProcess | None = None
        self._file: _LogFile | None = None
        self._queue: queue.SimpleQueue[tuple[can.Message, bool, float] | None] = queue.SimpleQueue()
        if process:
            args = (path, epoch_s, channel, wire_bitrate)
            self._proc = WriterProcess(
                _write_log, args, name="can-log", fork=fork, lossless=lossless
            )
            self._thread: threading.Thread | None = None
        else:
            self._file = _LogFile(path, epoch_s, channel, wire_bitrate)
            self._thread = threading.Thread(target=self._main, name="can-log", daemon=True)
            self._thread.start()

    def set_bus(self, *, channel: str, wire_bitrate: int | None) -> None:
        """The bus actually opened; call before the first ``add``."""
        self.channel = channel or DEFAULT_CHANNEL
        if self._proc is not None:
            self._proc.send(("bus", (self.channel, wire_bitrate)))
        elif self._file is not None:
            self._file.set_bus(self.channel, wire_bitrate)

    def add(self, msg: can.Message, *, is_rx: bool, t_s: float) -> None:
        """Called from the loop: O(1), no I/O (a batch of frames is one pipe write)."""
        self.count += 1
        if self._proc is None:
            self._queue.put((msg, is_rx, t_s))
            return
        self._batch.append(to_wire(msg, is_rx, t_s))
        if len(self._batch) >= self.batch_frames:
            self._send_batch()

    def _send_batch(self) -> None:
        assert self._proc is not None
        batch, self._batch = self._batch, []
        if batch and not self._proc.send(("frames", batch)):
            self.dropped += len(batch)
            self._refused += 1

    def _main(self) -> None:
        assert self._file is not None
        while True:
            item = self._queue.get()
            if item is None:
                break
            self._file.add(to_wire(*item))
        self.error = self._file.finish()

    def close(self) -> None:
        """Idempotent: the rest of the frames written, the file closed, ``error`` set."""
        if self._thread is not None and self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if self._proc is None or self.error is not None:
            return
        self._send_batch()
        refused = self._refused

        def lost() -> str | None:
            assert self._proc is not None
            out = []
            if self.dropped:
                out.append(f"{self.dropped} of {self.count} frames not logged")
            if self._proc.dropped > refused:  # batches lost at the close itself
                out.append(f"{self._proc.dropped - refused} last items (frame batches) not logged")
            return f"{', '.join(out)} (the writer fell behind)" if out else None

        error = self._proc.close_error("the traffic log's writer process", lost)
        if error is not None:
            self.error = error
