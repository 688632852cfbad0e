"""A writer in a process of its own, fed by the loop through a non-blocking pipe.

A writer *thread* in the real-time loop's process shares its GIL: preempted by a
neighbour while it holds the GIL, a normal-priority thread stalls the SCHED_FIFO
loop for as long as it waits for a CPU (measured under two CPU hogs: p99 lateness
of 0.25–12 ms with either writer thread, 14–21 µs with none); a
``multiprocessing.Queue``'s feeder thread is one too. Here the loop's own thread pickles an
item and writes it to a pipe with ``O_NONBLOCK``: nothing else in its process
runs Python for it. What the pipe cannot take at once waits in a bounded backlog
that the next ``send`` retries; past the bound an item is dropped and counted,
never waited for. The writer process reads until the ``None`` sentinel or EOF
(the runner died: the pipe closes with it, and what was written is kept).

A forked writer can be *prestarted* (``prestart``): forked at the command's entry, before
its imports, it imports what its target needs (rerun, a large import) on the other core
while the command imports its own, and waits for its target and arguments, the first
item on its pipe. A ``WriterProcess`` of that name adopts it; one nobody adopts is
killed unused (``discard_prestarted``) before it has opened any file.
"""

from __future__ import annotations

import fcntl
import gc
import importlib
import os
import pickle
import select
import signal
import struct
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import suppress
from typing import Any

from hil_bench.bus.isolation import children_shielded, die_with_parent

_LEN = struct.Struct("<I")
_F_SETPIPE_SZ = 1031  # Linux fcntl
PIPE_BYTES = 1 << 20  # the pipe's own buffer: ≈5 s of trace rows, ≈4 s of traffic at 1 kHz
BACKLOG_BYTES = 8 << 20  # what may wait in the loop's process on top of the pipe
#: Stop signals sent to the whole process group are the runner's: it stops safely, then
#: closes its writers. A writer starts with them blocked, then ignores them.
GROUP_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
ORPHAN_GRACE_S = 10  # a writer whose runner died drains the pipe, then this at most
LOSSLESS_WAIT_S = 60.0  # lock-step: how long a send waits for a stuck writer before dropping
RECORDING_WRITER = (
    "rerun-writer"  # the recording's writer (``ProcessTrace``), prestarted by the CLI
)


class PipeSender:
    """The loop's end of the pipe: ``send`` never blocks (see the module docstring)."""

    def __init__(
        self,
        fd: int,
        *,
        backlog_bytes: int = BACKLOG_BYTES,
        lossless_wait_s: float | None = None,
        on_wait: Callable[[], None] | None = None,
    ) -> None:
        """``lossless_wait_s``: where no deadline is at stake (lock-step), a full backlog
        makes ``send`` wait for the writer, up to this long, instead of dropping; once a
        wait has timed out, the sender drops (counted) like a real-time one. ``on_wait``:
        called before such a wait."""
        self.fd = fd
        self.on_wait = on_wait
        self.backlog_bytes = backlog_bytes
        self.lossless_wait_s = lossless_wait_s
        self.waits = 0  # sends that waited for the writer (lossless only)
        self.sent = 0  # items in the pipe or its backlog (lost ones move to ``dropped``)
        self.dropped = 0  # items refused: backlog full, or the reader gone
        self.broken = False
        self.peak_backlog_bytes = 0  # the most that ever waited here for the pipe
        self._pending: deque[memoryview] = deque()
        self._pending_bytes = 0
        os.set_blocking(fd, False)
        with suppress(OSError):  # above /proc/sys/fs/pipe-max-size: the default 64 KiB
            fcntl.fcntl(fd, _F_SETPIPE_SZ, PIPE_BYTES)

    def send(self, payload: bytes, *, bounded: bool = True) -> bool:
        """Queue one item; False (and counted) when it is dropped. The backlog bounds what
        waits behind an item already started (a started item is never cut: the stream
        would tear). ``bounded=False``: the end-of-stream sentinel, always taken."""
        size = _LEN.size + len(payload)
        full = bool(self._pending) and self._pending_bytes + size > self.backlog_bytes
        if full and bounded and self.lossless_wait_s is not None and not self.broken:
            self.waits += 1
            if self.on_wait is not None:
                self.on_wait()
            full = not self._wait_for_room(size, self.lossless_wait_s)
            if full:  # a writer alive but stuck: wait once, never again (the loop must go on)
                self.lossless_wait_s = None
        if self.broken or (full and bounded):
            self.dropped += 1
            return False
        self._pending.append(memoryview(_LEN.pack(len(payload)) + payload))
        self._pending_bytes += size
        self.sent += 1
        self.pump()
        if self._pending_bytes > self.peak_backlog_bytes:
            self.peak_backlog_bytes = self._pending_bytes
        return not self.broken

    def _wait_for_room(self, size: int, timeout_s: float) -> bool:
        """Pump until ``size`` more bytes fit the backlog (False: not within the timeout)."""
        waited = 0.0
        while self._pending and self._pending_bytes + size > self.backlog_bytes:
            if self.broken or waited >= timeout_s:
                return False
            select.select([], [self.fd], [], 0.05)
            waited += 0.05
            self.pump()
        return not self.broken

    def pump(self) -> None:
        """Write what the pipe takes now."""
        while self._pending:
            head = self._pending[0]
            try:
                n = os.write(self.fd, head)
            except BlockingIOError:
                return
            except BrokenPipeError:  # the writer process is gone: all of it is lost
                self._lose_pending()
                return
            self._pending_bytes -= n
            if n < len(head):
                self._pending[0] = head[n:]
                return
            self._pending.popleft()

    def _lose_pending(self) -> None:
        self.broken = True
        self.dropped += len(self._pending)  # whole items: a started one is lost too
        self.sent -= len(self._pending)
        self._pending.clear()
        self._pending_bytes = 0

    def drain(self, timeout_s: float) -> bool:
        """Out of the loop: wait until the backlog is in the pipe (False: it was not)."""
        waited = 0.0
        while self._pending and not self.broken and waited < timeout_s:
            select.select([], [self.fd], [], 0.05)
            waited += 0.05
            self.pump()
        if self._pending:
            self._lose_pending()
            return False
        return not self.broken


def read_items(fd: int) -> Iterator[Any]:
    """The writer's end: the unpickled items, up to the ``None`` sentinel or EOF."""
    buf = bytearray()
    while True:
        while len(buf) >= _LEN.size:
            (n,) = _LEN.unpack_from(buf)
            if len(buf) < _LEN.size + n:
                break
            item = pickle.loads(buf[_LEN.size : _LEN.size + n])
            del buf[: _LEN.size + n]
            if item is None:
                return
            yield item
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            return
        buf += chunk


class WriterProcess:
    """``target(items, *args)`` in a child process; its return value comes back on ``close``.

    ``fork``: a forked child (no imports, starts at once; only where this process has
    no other thread); otherwise a spawned one.
    """

    def __init__(
        self,
        target: Callable[..., Any],
        args: tuple[Any, ...],
        *,
        name: str,
        fork: bool = False,
        backlog_bytes: int = BACKLOG_BYTES,
        lossless: bool = False,
        idle_ok: bool = True,
    ) -> None:
        """``lossless``: ``send`` waits for a writer that fell behind instead of dropping
        (lock-step: no deadline is at stake, and a recording must not depend on the load).
        ``fork``: a writer of this ``name`` prestarted by this process is adopted, if any.

        A lossless forked writer (lock-step) gets only idle CPU (SCHED_IDLE) until it is
        waited for, at ``close`` or by a full backlog: the loop never shares a core with
        its own writers, which catch up on the other core or once the loop is done.
        ``idle_ok=False``: never idle (a writer that starts a viewer, which would inherit
        SCHED_IDLE for its whole life, or streams to one)."""
        early = _PRESTARTED.pop(name, None) if fork else None
        if early is not None and not early[0].is_alive():  # died before (OOM): a new one
            early[1].close()
            early[2].close()
            early[0].join()
            early = None
        if early is not None:
            self.proc, self._data_w, self._result = early
        else:
            self.proc, self._data_w, self._result = _start(_child, (target, args), name, fork)
        self._idle = fork and lossless and idle_ok
        if self._idle:
            _set_policy(self.proc.pid, "SCHED_IDLE")
        elif early is not None:  # prestarted idle, adopted by a writer that is waited for
            _set_policy(self.proc.pid, "SCHED_OTHER")
        self.sender = PipeSender(
            self._data_w.fileno(),
            backlog_bytes=backlog_bytes,
            lossless_wait_s=LOSSLESS_WAIT_S if lossless else None,
            on_wait=self.wake if self._idle else None,
        )
        if early is not None:  # its first item: what to run (``_adopted``)
            self.send((target, args))

    def send(self, item: Any) -> bool:
        """From the loop: pickle and queue; never blocks (False: dropped, counted)."""
        return self.sender.send(pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL))

    @property
    def dropped(self) -> int:
        return self.sender.dropped

    def wake(self) -> None:
        """From now on the writer, every thread of it, competes for CPU as any process: it
        is waited for (``_set_policy``)."""
        if self._idle:
            self._idle = False
            _set_policy(self.proc.pid, "SCHED_OTHER")

    def close(self, timeout_s: float = 60.0) -> tuple[bool, Any]:
        """Send the sentinel, wait for the result: (True, result), or (False, why not)."""
        if self._data_w.closed:
            return False, "closed twice"
        self.wake()
        self.sender.send(pickle.dumps(None), bounded=False)
        self.sender.drain(timeout_s)
        self._data_w.close()  # EOF as well, should the sentinel have been dropped
        try:
            ok = self._result.poll(timeout_s)
            answer: tuple[bool, Any] = (True, self._result.recv()) if ok else (False, None)
        except (EOFError, OSError):  # it died without an answer
            answer = (False, None)
        if not answer[0]:  # SIGTERM would not do: a writer ignores it while its runner lives
            self.proc.kill()
        self.proc.join(5.0)
        self._result.close()
        return answer

    def close_error(
        self, what: str, lost: Callable[[], str | None], timeout_s: float = 60.0
    ) -> RuntimeError | None:
        """``close``, then what went wrong as one error for the report, or None (also when
        closed before): ``what`` names the writer, ``lost()`` says what was dropped. It is
        asked after the close: the last items can be lost there (a drain that timed out)."""
        answered, message = self.close(timeout_s)
        if not answered and message == "closed twice":
            return None
        if not answered:
            message = f"{what} did not finish"
        lost_text = lost()
        if lost_text:
            message = f"{message}; {lost_text}" if message else lost_text
        return RuntimeError(message) if message else None


def _start(
    child: Callable[..., None], what: tuple[Any, ...], name: str, fork: bool
) -> tuple[Any, Any, Any]:
    """Start ``child(*what, data_r, result_w, ...)``: (the process, its data pipe's write
    end, its result pipe's read end)."""
    import multiprocessing

    ctx: Any = multiprocessing.get_context("fork" if fork else "spawn")
    data_r, data_w = ctx.Pipe(duplex=False)
    result_r, result_w = ctx.Pipe(duplex=False)
    # Blocked, not ignored, here: a signal meanwhile is the runner's, once started. A
    # spawned writer needs the resource tracker, whose first start unblocks SIGINT and
    # SIGTERM: ``children_shielded`` starts it inside the block and renews it.
    try:
        with children_shielded(GROUP_SIGNALS, tracker=not fork):
            proc = ctx.Process(
                target=child,
                name=name,
                args=(*what, data_r, result_w, (data_w, result_r), os.getpid()),
                daemon=True,
            )
            proc.start()
    except BaseException:  # no child (EAGAIN): no pipe ends left open either
        for end in (data_r, data_w, result_r, result_w):
            end.close()
        raise
    data_r.close()
    result_w.close()
    return proc, data_w, result_r


#: Name -> a prestarted writer not yet adopted: (process, data write end, result read end).
_PRESTARTED: dict[str, tuple[Any, Any, Any]] = {}


def prestart(name: str, warm: tuple[str, ...]) -> None:
    """Fork a writer for a later ``WriterProcess(name=name, fork=True)``; it imports
    ``warm`` meanwhile. Only in a process ``forkable`` allows (see the module docstring)."""
    if name in _PRESTARTED:
        return
    try:
        _PRESTARTED[name] = _start(_child, (_adopted, (warm,)), name, True)
    except OSError:  # no fork now (EAGAIN, ENOMEM): the writer starts when it is needed
        return
    # Until adopted, only idle CPU: the command's own imports are the critical path.
    # Set here, not in the child, which could undo the adoption's change.
    _set_policy(_PRESTARTED[name][0].pid, "SCHED_IDLE")


def _set_policy(pid: int, policy: str) -> None:
    """Linux's ``policy`` at priority 0 for every thread of process ``pid`` (0: this one).

    ``sched_setscheduler`` sets one thread, and a thread starts with its creator's
    policy: rerun's worker threads, started while the writer was idle, would stay idle
    after it is woken, and they encode and write the recording. A second pass takes the
    threads started meanwhile. Unprivileged, SCHED_IDLE back to SCHED_OTHER is allowed
    at nice 0 (RLIMIT_NICE). Elsewhere nothing."""
    value = getattr(os, policy, None)
    if value is None or not hasattr(os, "sched_setscheduler"):
        return
    pid = pid or os.getpid()
    for _ in range(2):
        try:
            tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        except OSError:  # gone, or no /proc: the process itself, as the call allows
            tids = [pid]
        for tid in tids:
            with suppress(OSError):  # a thread that ended meanwhile
                os.sched_setscheduler(tid, value, os.sched_param(0))


def discard_prestarted() -> None:
    """Kill the prestarted writers nobody adopted: they have opened nothing yet."""
    while _PRESTARTED:
        _, (proc, data_w, result_r) = _PRESTARTED.popitem()
        data_w.close()
        result_r.close()
        proc.kill()
        proc.join()  # no zombie left for a caller that runs several commands


def _adopted(items: Iterator[Any], warm: tuple[str, ...]) -> Any:  # pragma: no cover - child
    """A prestarted writer: ``warm`` imported, then the target named by the first item
    (EOF first: never adopted, its runner gone; nothing is written)."""
    for module in warm:
        with suppress(ImportError):  # the target's own import says so, as unprestarted
            importlib.import_module(module)
    gc.freeze()  # what it imported lives as long as it does (``cli.resume_collector``)
    gc.enable()
    first = next(items, None)
    if first is None:
        return None
    target, args = first
    return target(items, *args)


def _child(
    target: Callable[..., Any],
    args: tuple[Any, ...],
    data_r: Any,
    result_w: Any,
    parents_ends: tuple[Any, ...],
    parent: int,
) -> None:  # pragma: no cover - runs in the writer process
    """A forked child holds the parent's ends too: closed, or EOF would never come."""
    for end in parents_ends:
        end.close()

    def on_term(signum: int, frame: Any) -> None:
        if os.getppid() != parent:  # the runner died: drain the pipe to EOF, then end
            _set_policy(0, "SCHED_OTHER")  # an idle writer too: nobody will wake it now
            signal.alarm(ORPHAN_GRACE_S)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, on_term)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, GROUP_SIGNALS)
    die_with_parent(parent)
    result = target(read_items(data_r.fileno()), *args)
    with suppress(OSError):  # an unused prestarted writer's parent may have gone
        result_w.send(result)


__all__ = [
    "RECORDING_WRITER",
    "PipeSender",
    "WriterProcess",
    "discard_prestarted",
    "prestart",
    "read_items",
]
