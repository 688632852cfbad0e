"""Per-cycle traces: a preallocated buffer and its Rerun recording.

The 1 kHz loop writes one row of floats per cycle into a preallocated numpy
array and nothing else. A writer (``RerunTrace``: a thread; ``ProcessTrace``: a
process of its own, forked in lock-step) turns finished row ranges into Rerun
column batches (``send_columns``, about 3.5 µs per cycle instead of ≈45 µs per
``log`` call) and logs events as text. ``set_time`` is
thread-local, but ``send_columns`` carries its own time columns, so the writer
thread is safe. The recording is timed on a ``sim_time`` timeline and a
``cycle`` sequence, and carries a default blueprint of useful panels.

Rows are sent in large batches (``chunk_rows``, a whole short run at once when
nothing watches live), because every ``send_columns`` call becomes one chunk in
the file and thousands of tiny chunks make ``rerun rrd stats`` call the file
unoptimized. Each signal kind has one colour in every view (``KIND_COLOURS``);
the control mode is also written as text on every change.
"""

from __future__ import annotations

import os
import queue
import sys
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import rerun.blueprint as rrb

    from hil_bench.control import ControlEvent, ControlOutput, Measurement
    from hil_bench.output.rrdcore import CoreTrace

# rerun is imported where a recording is written, not here: its SDK is most of a
# command's start-up (≈0.6 s of CPU), and a run writes its recording from a writer
# process (``ProcessTrace``), through rerun's core where it can
# (``hil_bench.output.rrdcore``), so the loop's process never needs either.

#: Columns of the per-cycle trace, in row order.
COLUMNS: tuple[str, ...] = (
    "t_s",
    "ref_pos1_deg",
    "ref_pos2_deg",
    "ref_vel1_deg_s",
    "ref_vel2_deg_s",
    "pos1_deg",
    "pos2_deg",
    "vel1_deg_s",
    "vel2_deg_s",
    "tmeas1_nmm",
    "tmeas2_nmm",
    "text1_nmm",
    "text2_nmm",
    "td1_nmm",
    "td2_nmm",
    "ujoint1_nmm",
    "ujoint2_nmm",
    "cmd1_nmm",
    "cmd2_nmm",
    "mode1",
    "mode2",
    "lateness_us",
    "ctrl_us",
    "loop_us",
    "fresh",
    "dsp_state",
)
COL = {name: i for i, name in enumerate(COLUMNS)}

#: Signal kind -> colour (RGB), the same in every view: what is measured is blue,
#: what is wanted is orange, what is commanded is green, wherever it appears.
KIND_COLOURS: dict[str, tuple[int, int, int]] = {
    "measured": (31, 119, 180),
    "desired": (255, 127, 14),
    "sensor": (127, 127, 127),
    "command": (44, 160, 44),
    "command_2": (140, 86, 75),
    "mode_abduction": (148, 103, 189),
    "mode_flexion": (214, 39, 40),
    "lateness": (227, 119, 194),
    "compute": (23, 190, 207),
    "loop": (188, 189, 34),
}

#: Rerun entity (below the run's root) -> series (name, column, kind).
SERIES: dict[str, tuple[tuple[str, str, str], ...]] = {
    "joints/abduction/position_deg": (
        ("measured", "pos1_deg", "measured"),
        ("desired", "ref_pos1_deg", "desired"),
    ),
    "joints/flexion/position_deg": (
        ("measured", "pos2_deg", "measured"),
        ("desired", "ref_pos2_deg", "desired"),
    ),
    "torque/abduction_nmm": (
        ("external (measured - gravity model)", "text1_nmm", "measured"),
        ("desired", "td1_nmm", "desired"),
        ("sensor (raw)", "tmeas1_nmm", "sensor"),
    ),
    "torque/flexion_nmm": (
        ("external (measured - gravity model)", "text2_nmm", "measured"),
        ("desired", "td2_nmm", "desired"),
        ("sensor (raw)", "tmeas2_nmm", "sensor"),
    ),
    "actuators/command_nmm": (
        ("command actuator 1", "cmd1_nmm", "command"),
        ("command actuator 2", "cmd2_nmm", "command_2"),
    ),
    "control/mode": (
        ("abduction (0 position, 1 torque)", "mode1", "mode_abduction"),
        ("flexion (0 position, 1 torque)", "mode2", "mode_flexion"),
    ),
    "timing/lateness_us": (("send lateness", "lateness_us", "lateness"),),
    "timing/compute_us": (("controller", "ctrl_us", "compute"), ("loop", "loop_us", "loop")),
}

#: Entity -> view title, with the unit.
TITLES: dict[str, str] = {
    "joints/abduction/position_deg": "abduction position [deg]",
    "joints/flexion/position_deg": "flexion position [deg]",
    "torque/flexion_nmm": "flexion torque [N·mm]",
    "torque/abduction_nmm": "abduction torque [N·mm]",
    "actuators/command_nmm": "actuator commands [N·mm]",
    "control/mode": "control mode [0 = position, 1 = torque]",
    "timing/lateness_us": "send lateness [µs]",
    "timing/compute_us": "compute time per cycle [µs]",
}
#: The control mode as text, one entry per change (``Mode`` names).
MODE_ENTITY = "control/mode_changes"
DOFS = ("abduction", "flexion")
EVENTS_ENTITY = "events"


def mode_names() -> dict[int, str]:
    """``Mode``'s names by value, from where the run is: a writer process is given them and
    never imports the controller (and the schemas and numpy code it pulls in)."""
    from hil_bench.control.hybrid import Mode

    return {m.value: m.name.lower() for m in Mode}


def _mode_name(value: float, names: dict[int, str]) -> str:
    try:
        return names[int(value)]
    except (ValueError, KeyError):
        return f"mode {value:g}"


class TraceBuffer:
    """One preallocated row of floats per cycle; NaN where nothing was recorded."""

    def __init__(self, cycles: int) -> None:
        self.data: npt.NDArray[np.float64] = np.full((cycles, len(COLUMNS)), np.nan)
        self.rows = 0

    def column(self, name: str) -> npt.NDArray[np.float64]:
        return self.data[: self.rows, COL[name]]


class EventKind(StrEnum):
    """What happened; the report and the recording's entity paths use the value."""

    START = "start"
    NOTE = "note"
    DSP_STATE = "dsp_state"
    FAULT = "fault"
    ENABLE = "enable"
    DISABLE = "disable"
    ABORT = "abort"
    STOP = "stop"
    FAULT_INJECTED = "fault_injected"
    DETECTION = "detection"
    SWITCH = "switch"
    CONTACT_LOSS = "contact_loss"
    SATURATION = "saturation"
    CAN_ERROR = "can_error"
    REALTIME = "realtime"  # what the OS refused of a real-time policy (--rt try)


@dataclass(frozen=True)
class Event:
    """A run event for the report and the recording's text log.

    ``text`` is for people; code reads the typed fields (``dsp_from``/``dsp_to``
    are the DSP state names of a ``DSP_STATE`` event, ``dsp_from`` None for the
    first status of the run).
    """

    t_s: float
    cycle: int
    kind: EventKind
    text: str
    level: str = "INFO"
    dsp_from: str | None = None
    dsp_to: str | None = None


class Recorder:
    """The run's record as the loop makes it: trace rows by column name, events.

    Rows go into the preallocated ``TraceBuffer`` (one list assignment per row,
    columns found by name in ``COL``); finished rows and events are handed to
    the recording's writer, which runs elsewhere.
    """

    def __init__(
        self,
        cycles: int,
        trace: RerunTrace | ProcessTrace | None = None,
        root: str | None = None,
    ) -> None:
        self.buf = TraceBuffer(cycles)
        self.trace = trace
        self.root = root
        self.events: list[Event] = []
        self.ctrl_events: list[tuple[int, ControlEvent]] = []
        self.cycle = 0
        self.t_s = 0.0

    def at(self, cycle: int, t_s: float) -> None:
        """The cycle and reference time that events from now on belong to."""
        self.cycle = cycle
        self.t_s = t_s

    def event(
        self,
        kind: EventKind,
        text: str,
        level: str = "INFO",
        *,
        dsp_from: str | None = None,
        dsp_to: str | None = None,
    ) -> None:
        ev = Event(self.t_s, self.cycle, kind, text, level, dsp_from, dsp_to)
        self.events.append(ev)
        if self.trace is not None:
            self.trace.event(ev, self.root)

    def dsp_state_event(self, old: str | None, new: str, *, error: bool) -> None:
        self.event(
            EventKind.DSP_STATE,
            f"DSP {old if old is not None else '?'} -> {new}",
            "ERROR" if error else "INFO",
            dsp_from=old,
            dsp_to=new,
        )

    def control_events(self, cycle: int, events: Sequence[ControlEvent]) -> None:
        for ev in events:
            self.ctrl_events.append((cycle, ev))
            self.event(
                EventKind(ev.kind),
                f"{ev.kind} {ev.dof}: {ev.from_mode} -> {ev.to_mode} at "
                f"{ev.torque_nmm:.1f} N·mm {ev.detail}".rstrip(),
                "WARN" if ev.kind == "contact_loss" else "INFO",
            )

    # -- rows ---------------------------------------------------------------------------
    def _done(self, k: int) -> None:
        self.buf.rows = k + 1
        if self.trace is not None:
            self.trace.rows_ready(self.buf, self.root)

    def skipped_row(self, k: int, t_s: float, lateness_us: float) -> None:
        """A cycle the host skipped (it woke more than a period late): no command."""
        data = self.buf.data
        data[k, COL["t_s"]] = t_s
        data[k, COL["lateness_us"]] = lateness_us
        self.buf.rows = k + 1

    def stalled_row(self, k: int, t_s: float) -> None:
        """A cycle of a frozen command task: only the time."""
        self.buf.data[k, COL["t_s"]] = t_s
        self.buf.rows = k + 1

    def cycle_row(
        self,
        k: int,
        t_s: float,
        ref_pos: Sequence[float],
        ref_vel: Sequence[float],
        meas: Measurement,
        out: ControlOutput,
        cmd_nmm: tuple[float, float],
        *,
        lateness_us: float,
        ctrl_us: float,
        loop_us: float,
        fresh: bool,
        dsp_state: float,
    ) -> None:
        """One full cycle: what was measured, computed and sent (after the host limit).

        The row is one list in ``COLUMNS`` order, not 26 look-ups by name: this runs every
        cycle (tests/output/test_trace_view.py checks each column by name)."""
        q, tm = meas.joint_deg, meas.joint_torque_nmm
        v, te, td, uj, modes = (
            out.velocity_deg_s,
            out.torque_external_nmm,
            out.torque_desired_nmm,
            out.joint_nmm,
            out.modes,
        )
        r = [
            t_s,
            ref_pos[0], ref_pos[1], ref_vel[0], ref_vel[1],
            q[0], q[1], v[0], v[1], tm[0], tm[1], te[0], te[1], td[0], td[1], uj[0], uj[1],
            cmd_nmm[0], cmd_nmm[1], float(modes[0]), float(modes[1]),
            lateness_us, ctrl_us, loop_us, 1.0 if fresh else 0.0, dsp_state,
        ]  # fmt: skip
        self.buf.data[k] = r
        self._done(k)


@dataclass(frozen=True)
class _Rows:
    buf: TraceBuffer
    start: int
    end: int
    root: str | None


@dataclass(frozen=True)
class _Ev:
    ev: Event
    root: str | None


RGB = tuple[int, int, int]


def _shade(rgb: RGB, index: int) -> RGB:
    """The first run in the kind's colour; a second one overlaid in a darker shade of it."""
    factor = 1.0 if index == 0 else 0.55
    return (round(rgb[0] * factor), round(rgb[1] * factor), round(rgb[2] * factor))


def headless() -> bool:
    """No display to open a viewer on (Linux: neither X11 nor Wayland)."""
    if not sys.platform.startswith("linux"):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


#: Entity root -> how a view or a legend names the run (``compare``'s two controllers).
ROOT_LABELS = {"controller1": "Controller 1", "controller2": "Controller 2"}


def root_label(root: str) -> str:
    return ROOT_LABELS.get(root, root)


#: Entities shown when several runs share one recording (compare): the control quality.
OVERLAID = (
    "joints/abduction/position_deg",
    "joints/flexion/position_deg",
    "torque/flexion_nmm",
    "torque/abduction_nmm",
    "actuators/command_nmm",
    "control/mode",
)


def blueprint(roots: list[str]) -> rrb.Blueprint:
    """Panels with units: positions, torques, commands and modes, timing, and the event log.

    Several roots (``compare``) are overlaid on the same axes, one view per signal,
    rather than one small view per run.
    """
    import rerun.blueprint as rrb

    def view(entity: str) -> rrb.TimeSeriesView:
        paths = [f"/{r}/{entity}" if r else f"/{entity}" for r in roots]
        name = TITLES[entity]
        if len(roots) > 1:
            name += ": " + " vs ".join(map(root_label, roots))
        return rrb.TimeSeriesView(origin="/", contents=[f"+ {p}/**" for p in paths], name=name)

    if len(roots) > 1:
        left = [view(e) for e in OVERLAID[:4]]
        right = [view(e) for e in OVERLAID[4:]]
    else:
        left = [view(e) for e in list(TITLES)[:4]]
        right = [view(e) for e in list(TITLES)[4:]]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*left),
            rrb.Vertical(*right, rrb.TextLogView(origin="/", name="events and mode changes")),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class ChunkedTrace:
    """What both recording writers share: rows gathered into one chunk per entity and
    root (``chunk_rows``), each root's series styles once, and the control mode's
    changes as text. ``RerunTrace`` sends them through rerun's SDK,
    ``hil_bench.output.rrdcore.CoreTrace`` through its core without the SDK."""

    root: str
    roots: list[str]
    chunk_rows: int
    modes: dict[int, str]
    _pending: dict[str | None, list[tuple[int, npt.NDArray[np.float64]]]]
    _last_modes: dict[str | None, tuple[float, float]]
    _static_logged: set[str]

    def __init__(
        self, root: str, roots: list[str] | None, chunk_rows: int, modes: dict[int, str]
    ) -> None:
        self.root = root.strip("/")
        self.roots = [r.strip("/") for r in roots] if roots else [self.root]
        self.chunk_rows = chunk_rows
        self.modes = modes
        self._pending = {}
        self._last_modes = {}
        self._static_logged = set()

    def _entity(self, name: str, root: str | None = None) -> str:
        r = self.root if root is None else root.strip("/")
        return f"/{r}/{name}" if r else f"/{name}"

    def _add_block(self, block: npt.NDArray[np.float64], start: int, root: str | None) -> None:
        """Collect rows; send them once ``chunk_rows`` have gathered (see the module doc)."""
        if len(block) == 0:
            return
        pending = self._pending.setdefault(root, [])
        pending.append((start, block))
        if sum(len(b) for _, b in pending) >= self.chunk_rows:
            self._flush_root(root)

    def _flush_root(self, root: str | None) -> None:
        pending = self._pending.pop(root, [])
        if pending:
            start = pending[0][0]
            self._send_block(np.concatenate([b for _, b in pending]), start, root)

    def _flush_pending(self) -> None:
        for root in list(self._pending):
            self._flush_root(root)

    def _send_block(self, block: npt.NDArray[np.float64], start: int, root: str | None) -> None:
        raise NotImplementedError

    def _series_styles(self, root: str | None) -> list[tuple[str, list[str], list[RGB]]]:
        """(entity, names, colours) of each series view, the first time ``root`` is sent."""
        key = root if root is not None else self.root
        if key in self._static_logged:
            return []
        self._static_logged.add(key)
        index = self.roots.index(key) if key in self.roots else 0
        prefix = f"{root_label(key)}: " if len(self.roots) > 1 else ""
        return [
            (
                self._entity(entity, root),
                [prefix + name for name, _, _ in series],
                [_shade(KIND_COLOURS[kind], index) for _, _, kind in series],
            )
            for entity, series in SERIES.items()
        ]

    def _mode_changes(
        self, block: npt.NDArray[np.float64], start: int, root: str | None
    ) -> list[tuple[int, str]]:
        """The control mode by name, once at the start and at every change: (row, text)."""
        modes = block[:, [COL["mode1"], COL["mode2"]]]
        last = self._last_modes.get(root)
        prev = np.vstack([modes[:1] if last is None else np.array([last]), modes[:-1]])
        changed = np.flatnonzero(np.any(modes != prev, axis=1) & ~np.isnan(modes).any(axis=1))
        if last is None and len(modes) and not np.isnan(modes[0]).any():
            changed = np.unique(np.concatenate([[0], changed]))
        out = []
        for i in changed:
            names = [_mode_name(v, self.modes) for v in modes[i]]
            was = [_mode_name(v, self.modes) for v in prev[i]]
            first = last is None and i == 0
            text = ", ".join(
                f"{dof}: {m}" if first else f"{dof}: {w} -> {m}"
                for dof, w, m in zip(DOFS, was, names, strict=True)
                if first or w != m
            )
            out.append((int(i), text))
        if len(modes):
            self._last_modes[root] = (float(modes[-1, 0]), float(modes[-1, 1]))
        return out


class RerunTrace(ChunkedTrace):
    """Streams a ``TraceBuffer`` and events to a Rerun recording from a writer thread."""

    def __init__(
        self,
        path: Path | None,
        *,
        root: str = "",
        roots: list[str] | None = None,
        spawn: bool = False,
        connect: str | None = None,
        recording_id: str | None = None,
        flush_rows: int = 100,
        chunk_rows: int | None = None,
        modes: dict[int, str] | None = None,
    ) -> None:
        """``chunk_rows``: rows per ``send_columns`` batch (one chunk in the file).

        Default: 1000 (one second at 1 kHz) when a viewer watches live, else 16384.
        ``modes``: ``mode_names()``, given by a process that has them.
        """
        import rerun as rr

        self.path = path
        self.rec = rr.RecordingStream("hil_bench", recording_id=recording_id)
        self.notice: str | None = None
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if path is not None:
            sinks.append(rr.FileSink(str(path)))
        if spawn and headless():
            spawn = False
            self.notice = (
                "--spawn: no display (neither DISPLAY nor WAYLAND_DISPLAY is set), so no viewer; "
                + (f"the recording goes to {path}" if path else "nothing is recorded")
            )
        super().__init__(
            root,
            roots,
            chunk_rows or (1000 if spawn or connect else 16384),
            modes if modes is not None else mode_names(),
        )
        if spawn:
            rr.spawn(port=9876, connect=False, hide_welcome_screen=True)
            sinks.append(rr.GrpcSink("rerun+http://127.0.0.1:9876/proxy"))
        if connect:
            sinks.append(rr.GrpcSink(connect))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint(self.roots))
        self.flush_rows = flush_rows
        self.flush_timeout_s = 5.0
        self._queue: queue.SimpleQueue[_Rows | _Ev | None] = queue.SimpleQueue()
        self._flushed = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="rerun-writer", daemon=True)
        self._thread.start()

    # -- called from the loop (cheap) ---------------------------------------------------
    def rows_ready(self, buf: TraceBuffer, root: str | None = None) -> None:
        """Hand rows ``[flushed, buf.rows)`` to the writer when enough have accumulated."""
        if buf.rows - self._flushed >= self.flush_rows:
            self._queue.put(_Rows(buf, self._flushed, buf.rows, root))
            self._flushed = buf.rows

    def send_pending(self, buf: TraceBuffer, root: str | None = None) -> None:
        """Hand over the rows not yet handed over, now: the run's last, so that they are
        written while the run is assessed (``finish`` then has none left to send)."""
        if buf.rows > self._flushed:
            self._queue.put(_Rows(buf, self._flushed, buf.rows, root))
            self._flushed = buf.rows

    def event(self, ev: Event, root: str | None = None) -> None:
        self._queue.put(_Ev(ev, root))

    # -- writer thread --------------------------------------------------------------------
    def _main(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    self._flush_pending()
                    return
                if isinstance(item, _Rows):
                    self._add_block(item.buf.data[item.start : item.end], item.start, item.root)
                else:
                    self._send_event(item.ev, item.root)
            except BaseException as exc:  # keep the loop alive; the error goes in the report
                self.error = exc
                if item is None:
                    return

    def _send_static(self, root: str | None) -> None:
        import rerun as rr

        for entity, names, colours in self._series_styles(root):
            self.rec.log(entity, rr.SeriesLines(names=names, colors=colours), static=True)

    def _send_block(self, block: npt.NDArray[np.float64], start: int, root: str | None) -> None:
        """Rows ``block`` (cycles ``start``...) as one column batch per entity."""
        import rerun as rr

        self._send_static(root)
        n = len(block)
        end = start + n
        t_ns = np.round(block[:, COL["t_s"]] * 1e9).astype(np.int64)
        indexes = [
            rr.TimeColumn("sim_time", duration=t_ns.astype("timedelta64[ns]")),
            rr.TimeColumn("cycle", sequence=np.arange(start, end, dtype=np.int64)),
        ]
        for entity, series in SERIES.items():
            cols = [COL[c] for _, c, _ in series]
            values = np.ascontiguousarray(block[:, cols]).reshape(-1)
            self.rec.send_columns(
                self._entity(entity, root),
                indexes=indexes,
                columns=rr.Scalars.columns(scalars=values).partition([len(cols)] * n),
            )
        self._send_mode_changes(block, start, root)

    def _send_mode_changes(
        self, block: npt.NDArray[np.float64], start: int, root: str | None
    ) -> None:
        import rerun as rr

        for i, text in self._mode_changes(block, start, root):
            self.rec.set_time("sim_time", duration=np.timedelta64(round(block[i, 0] * 1e9), "ns"))
            self.rec.set_time("cycle", sequence=start + i)
            self.rec.log(self._entity(MODE_ENTITY, root), rr.TextLog(text, level="INFO"))

    def _send_event(self, ev: Event, root: str | None) -> None:
        import rerun as rr

        self.rec.set_time("sim_time", duration=np.timedelta64(round(ev.t_s * 1e9), "ns"))
        self.rec.set_time("cycle", sequence=ev.cycle)
        self.rec.log(
            self._entity(f"{EVENTS_ENTITY}/{ev.kind}", root), rr.TextLog(ev.text, level=ev.level)
        )

    # -- end ---------------------------------------------------------------------------------
    def finish(self, buf: TraceBuffer, root: str | None = None) -> None:
        """Send the rows not yet sent (for this buffer)."""
        if buf.rows > self._flushed:
            self._queue.put(_Rows(buf, self._flushed, buf.rows, root))
        self._flushed = 0

    def close(self) -> None:
        """Drain the writer, write the footer. Safe to call twice."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
            # Bounded: an unreachable viewer (--connect) must not hang the end of a run;
            # the file sink is written by then either way.
            try:
                self.rec.flush(timeout_sec=self.flush_timeout_s)
            except RuntimeError as exc:  # e.g. "Flush timed out": the viewer never answered
                self.error = exc
            finally:
                self.rec.disconnect()


#: The end of a complete .rrd file (rerun-sdk 0.41): its footer, then a 4-byte version.
RRD_FOOTER = b"RRF2FOOT"


def rrd_problem(path: Path) -> str | None:
    """Why the recording at ``path`` is not complete, or None.

    Rerun's file sink reports a write failure (disk full) only in its own log, so
    the file is checked instead: a complete one ends with the footer.
    """
    try:
        with path.open("rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 64))
            tail = f.read()
    except OSError as exc:
        return f"{path.name}: cannot read back: {exc.strerror or exc}"
    if RRD_FOOTER not in tail:
        return f"{path.name}: truncated ({size} bytes, no end-of-file footer; disk full?)"
    return None


def _write_recording(
    items: Iterator[Any], path: Path | None, kwargs: dict[str, Any]
) -> str | None:  # pragma: no cover - runs in the writer process
    """The recording's writer, in a process of its own (see ``ProcessTrace``)."""
    trace = _open_writer(path, kwargs)
    error: str | None = None
    for item in items:
        try:
            if item[0] == "rows":
                trace._add_block(item[1], item[2], item[3])
            else:
                trace._send_event(item[1], item[2])
        except Exception as exc:
            error = error or repr(exc)
    try:
        trace._flush_pending()
    except Exception as exc:
        error = error or repr(exc)
    trace.close()
    return error or (repr(trace.error) if trace.error else None)


def _open_writer(path: Path | None, kwargs: dict[str, Any]) -> RerunTrace | CoreTrace:
    """The file written through rerun's core where it can be (``hil_bench.output.rrdcore``:
    no import of rerun's SDK, most of this process's CPU), else through the SDK."""
    from hil_bench.output import rrdcore

    kwargs = dict(kwargs)
    want = kwargs.pop("writer", "auto")
    refused = rrdcore.core_refusal(path, kwargs.get("spawn", False), kwargs.get("connect"))
    if want != "sdk" and path is not None and refused is None:
        return rrdcore.CoreTrace(
            path,
            root=kwargs.get("root", ""),
            chunk_rows=kwargs.get("chunk_rows"),
            modes=kwargs["modes"],
        )
    return RerunTrace(path, **kwargs)


class ProcessTrace:
    """``RerunTrace`` with its writer in a separate process, for real-time runs.

    Rerun's ``send_columns`` holds the GIL for ≈0.9 ms a batch (≈100 µs fixed
    per entity), which a writer *thread* passes on to the 1 kHz loop as
    lateness: measured p99 49 µs without the recording against 501 µs with it.
    Here the loop only copies finished rows into a non-blocking pipe
    (``hil_bench.bus.spool``: no feeder thread); a batch the writer cannot take is
    dropped, counted, and reported as the recording's error.

    ``fork`` (lock-step, where ``forkable``): the writer is forked, so it starts at
    once; the one the CLI prestarted before its imports is adopted (``spool.prestart``:
    it has imported rerun by the time the loop runs), else one forked now imports rerun
    beside the run. Otherwise it is spawned.
    """

    def __init__(
        self,
        path: Path | None,
        *,
        root: str = "",
        spawn: bool = False,
        connect: str | None = None,
        flush_rows: int = 100,
        chunk_rows: int | None = 1000,
        fork: bool = False,
        lossless: bool = False,
    ) -> None:
        """``lossless`` (lock-step): a writer that falls behind is waited for, not dropped
        from (``WriterProcess``). ``chunk_rows`` is smaller than ``RerunTrace``'s file
        default: rows still in the writer are lost if the runner is killed, so a real-time
        run keeps that to ≈1 s.
        None: ``RerunTrace``'s default (a lock-step run's file the same as from a thread)."""
        from hil_bench.bus.spool import RECORDING_WRITER, WriterProcess

        self.root = root.strip("/")
        self.flush_rows = flush_rows
        self.error: BaseException | None = None
        self._flushed = 0
        from hil_bench.output.rrdcore import WriterChoiceError, choice_problem, wanted

        problem = choice_problem(path, spawn, connect)  # the runner checks it first
        if problem is not None:
            raise WriterChoiceError(problem)
        writer = wanted()
        kwargs = {
            "root": root,
            "spawn": spawn,
            "connect": connect,
            "chunk_rows": chunk_rows,
            "modes": mode_names(),
            "writer": writer,
        }
        self._writer = WriterProcess(
            _write_recording,
            (path, kwargs),
            name=RECORDING_WRITER,
            fork=fork,
            lossless=lossless,
            idle_ok=not (spawn or connect),  # a viewer it starts would inherit SCHED_IDLE
        )

    @property
    def dropped(self) -> int:
        """Items (row batches, events) the writer could not take in time: not recorded."""
        return self._writer.dropped

    def rows_ready(self, buf: TraceBuffer, root: str | None = None) -> None:
        if buf.rows - self._flushed >= self.flush_rows:
            self._send_rows(buf, root)

    def _send_rows(self, buf: TraceBuffer, root: str | None) -> None:
        self._writer.send(("rows", buf.data[self._flushed : buf.rows], self._flushed, root))
        self._flushed = buf.rows

    def send_pending(self, buf: TraceBuffer, root: str | None = None) -> None:
        """Hand over the rows not yet handed over, and give the writer its normal share of
        the CPU: the loop is over, and the rows are written while the run is assessed."""
        if buf.rows > self._flushed:
            self._send_rows(buf, root)
        self._writer.wake()

    def event(self, ev: Event, root: str | None = None) -> None:
        self._writer.send(("event", ev, root))

    def finish(self, buf: TraceBuffer, root: str | None = None) -> None:
        if buf.rows > self._flushed:
            self._send_rows(buf, root)
        self._flushed = 0

    def close(self) -> None:
        """Idempotent. Drops, a writer that did not answer, or its own error: ``error``."""

        def lost() -> str | None:
            n = self.dropped
            return f"{n} row batches or events not recorded (the writer fell behind)" if n else None

        error = self._writer.close_error("the recording's writer process", lost)
        if error is not None:
            self.error = error
