"""Real-time writers: a non-blocking pipe to a writer process, drops counted, never waited for."""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from hil_bench.bus.spool import PipeSender, read_items
from hil_bench.bus.trafficlog import TrafficLog


@pytest.fixture
def pipe() -> Iterator[tuple[int, int]]:
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        with contextlib.suppress(OSError):
            os.close(fd)


def _collect(r: int, sender: PipeSender) -> list[object]:
    """Read the pipe dry while the sender pumps its backlog in; then decode it all."""
    os.set_blocking(r, False)
    raw = bytearray()
    while True:
        sender.pump()
        try:
            chunk = os.read(r, 1 << 16)
        except BlockingIOError:
            if not sender._pending:
                break
            continue
        raw += chunk
    with tempfile.TemporaryFile() as f:
        f.write(raw)
        f.seek(0)
        return list(read_items(f.fileno()))


def _item(k: int) -> bytes:
    import pickle

    return pickle.dumps((k, bytes(1000)))


def test_every_item_arrives_in_order_when_the_reader_keeps_up(pipe):
    r, w = pipe
    sender = PipeSender(w)
    for k in range(500):
        assert sender.send(_item(k))
    assert sender.dropped == 0
    assert [k for k, _ in _collect(r, sender)] == list(range(500))


def test_a_full_pipe_and_backlog_drop_and_count_items_instead_of_blocking(pipe):
    r, w = pipe
    sender = PipeSender(w, backlog_bytes=20_000)
    accepted = [k for k in range(3000) if sender.send(_item(k))]  # ≈3 MB, nobody reads
    assert sender.dropped > 0
    assert sender.dropped + len(accepted) == 3000
    # what was accepted is exactly what the reader gets, in order: nothing torn or lost
    assert [k for k, _ in _collect(r, sender)] == accepted


def test_a_reader_that_is_gone_counts_drops_without_raising(pipe):
    r, w = pipe
    os.close(r)
    sender = PipeSender(w)
    assert not sender.send(_item(0))
    assert not sender.send(_item(1))
    assert sender.broken and sender.dropped == 2


def _frame(k: int) -> can.Message:
    return can.Message(
        arbitration_id=0x100 + k % 3, data=k.to_bytes(4, "little"), is_extended_id=False
    )


def test_the_writer_process_logs_every_frame_with_the_bus_channel(tmp_path: Path):
    log = TrafficLog(tmp_path / "traffic.log", epoch_s=0.0, process=True)
    log.set_bus(channel="vcan7", wire_bitrate=None)
    for k in range(1000):
        log.add(_frame(k), is_rx=k % 3 != 0, t_s=k * 1e-3)
    log.close()
    assert log.error is None and log.dropped == 0
    frames = list(can.LogReader(str(tmp_path / "traffic.log")))
    assert [int.from_bytes(m.data, "little") for m in frames] == list(range(1000))
    assert {m.channel for m in frames} == {"vcan7"}
    assert [m.is_rx for m in frames] == [k % 3 != 0 for k in range(1000)]


def test_frames_the_stalled_writer_cannot_take_are_dropped_counted_and_reported(tmp_path: Path):
    log = TrafficLog(tmp_path / "traffic.log", epoch_s=0.0, process=True)
    assert log._proc is not None
    log._proc.sender.backlog_bytes = 0  # only the pipe's own buffer
    os.kill(log._proc.proc.pid, signal.SIGSTOP)  # the writer falls behind: it does not read
    try:
        k = 0
        while log.dropped == 0:
            assert k < 2_000_000, "a 1 MiB pipe never filled"
            log.add(_frame(k), is_rx=False, t_s=k * 1e-3)
            k += 1
        dropped = log.dropped
    finally:
        os.kill(log._proc.proc.pid, signal.SIGCONT)
    log.close()
    assert dropped > 0
    assert isinstance(log.error, RuntimeError) and f"{dropped} of {k} frames" in str(log.error)
    assert len(list(can.LogReader(str(tmp_path / "traffic.log")))) == k - dropped


def test_a_writer_process_that_died_is_reported_and_never_blocks_the_loop(tmp_path: Path):
    log = TrafficLog(tmp_path / "traffic.log", epoch_s=0.0, process=True)
    assert log._proc is not None
    log._proc.proc.kill()
    log._proc.proc.join()  # gone: its end of the pipe is closed
    for k in range(200):  # a few batches: every write now meets a broken pipe
        log.add(_frame(k), is_rx=False, t_s=k * 1e-3)
    log.close()
    log.close()  # idempotent
    assert log.dropped >= 128  # the full batches; the last one goes at close
    assert isinstance(log.error, RuntimeError)
    assert "writer process did not finish" in str(log.error)
    assert f"{log.dropped} of 200 frames not logged" in str(log.error)


def _stuck_after_the_last_item(items: Iterator[object]) -> None:
    """A writer that takes every item but never answers (a stalled disk, a blocked viewer)."""
    for _ in items:
        pass
    while True:  # its SIGTERM handler returns while the runner lives: only SIGKILL ends it
        signal.pause()


def test_a_writer_that_never_answers_is_killed_at_close_and_reported() -> None:
    """Regression: close sent SIGTERM, which a writer ignores while its runner lives, so a
    stuck writer outlived the close and hung the command's exit (multiprocessing joins its
    children at exit without a timeout)."""
    from hil_bench.bus.spool import WriterProcess

    writer = WriterProcess(_stuck_after_the_last_item, (), name="stuck", fork=True)
    assert writer.send(("frames", []))
    error = writer.close_error("the stuck writer", lambda: None, timeout_s=0.5)
    assert isinstance(error, RuntimeError)
    assert "the stuck writer did not finish" in str(error)
    assert not writer.proc.is_alive()
    assert writer.proc.exitcode == -signal.SIGKILL


def test_a_lossless_sender_waits_for_a_stuck_writer_once_then_drops(pipe):
    """Review: each send that found the backlog full waited the whole timeout again (60 s
    in lock-step), so a writer alive but stuck stalled the loop a minute per batch, with
    the motors enabled. After one timed-out wait the sender drops, counted."""
    r, w = pipe
    sender = PipeSender(w, backlog_bytes=20_000, lossless_wait_s=0.1)
    accepted = [k for k in range(3000) if sender.send(_item(k))]  # nobody reads
    assert sender.waits == 1
    assert sender.dropped > 0 and sender.dropped + len(accepted) == 3000
    assert [k for k, _ in _collect(r, sender)] == accepted


def test_a_lossless_sender_wakes_its_idle_writer_before_it_waits_for_it(pipe):
    """A lock-step writer runs SCHED_IDLE until waited for: a full backlog must raise it
    first, or a busy machine could starve it for the whole wait and lose the batches."""
    _, w = pipe
    woken: list[int] = []
    sender = PipeSender(
        w, backlog_bytes=20_000, lossless_wait_s=0.1, on_wait=lambda: woken.append(sender.waits)
    )
    for k in range(3000):  # nobody reads: pipe and backlog fill
        sender.send(_item(k))
    assert woken == [1]  # once, before the one wait
