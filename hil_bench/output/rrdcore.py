"""A run's recording written through rerun's core (``rerun_bindings``), without its SDK.

Importing rerun's Python SDK is about 860 modules, and in the main job it was the
recording writer's whole start (0.59-0.69 s in ``benchmarks/bench_command.py
--timeline``): as long as the command's own path to the end of the loop, so it set the
command's time. The SDK is a layer of archetype classes over ``rerun_bindings``, its
compiled core; ``CoreTrace`` makes the same core calls with the same arguments
(component descriptors, Arrow types, the default blueprint's entities) from numpy and
pyarrow alone: the writer's imports take 0.26-0.28 s there, numpy's and pyarrow's
included.

``RerunTrace`` (the SDK) stays the reference: a test writes one run both ways and
compares the two files' stores chunk by chunk with rerun's own reader, the blueprint
included, and it is used where this writer does not go: a viewer (``--spawn``,
``--connect``), several runs in one recording (``compare``), a rerun release outside
``CORE_RELEASES``, a process that cannot fork its writer (a thread writes there), or
``HIL_BENCH_RECORDING_WRITER=sdk``. ``rerun_bindings`` is not a documented interface, so
it is used only at the releases its output was compared on.
"""

from __future__ import annotations

import os
import re
import sys
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hil_bench.output.trace import (
    COL,
    EVENTS_ENTITY,
    MODE_ENTITY,
    RGB,
    SERIES,
    TITLES,
    ChunkedTrace,
    Event,
)

#: The variable choosing the recording's writer: ``sdk`` (rerun's SDK, the reference),
#: ``core`` (this module; an error where it cannot be used), unset or ``auto`` (this
#: module where it can be used).
WRITER_ENV = "HIL_BENCH_RECORDING_WRITER"
#: rerun releases (major.minor) whose SDK was seen to make these core calls with these
#: arguments: 0.41.0 and 0.46.1, compared call by call; the test suite compares the
#: files on the installed one. Releases in between are left to the SDK.
CORE_RELEASES = frozenset({"0.41", "0.46"})
APPLICATION_ID = "hil_bench"

__all__ = [
    "CORE_RELEASES",
    "WRITER_ENV",
    "CoreTrace",
    "WriterChoiceError",
    "choice_problem",
    "core_refusal",
    "wanted",
]


class WriterChoiceError(ValueError):
    """``HIL_BENCH_RECORDING_WRITER`` names no writer, or ``core`` where it cannot run."""


def wanted() -> str:
    """``sdk``, ``core`` or ``auto``, from ``WRITER_ENV``."""
    want = os.environ.get(WRITER_ENV, "").strip().lower() or "auto"
    if want not in ("auto", "sdk", "core"):
        raise WriterChoiceError(f"{WRITER_ENV}={want!r}: expected sdk, core or auto")
    return want


def choice_problem(
    path: Path | None, spawn: bool, connect: str | None, *, in_thread: bool = False
) -> str | None:
    """What is wrong with ``WRITER_ENV`` for this recording (a bad value, or ``core``
    where it cannot write), or None. Checked before a run starts. ``in_thread``: the
    run's process cannot fork its writer, so a thread writes, through the SDK."""
    try:
        want = wanted()
    except WriterChoiceError as exc:
        return str(exc)
    if want != "core":
        return None
    why = (
        "this process cannot fork the recording's writer (a thread writes it, through rerun's SDK)"
        if in_thread
        else core_refusal(path, spawn, connect)
    )
    return None if why is None else f"{WRITER_ENV}=core, but {why}"


def core_refusal(path: Path | None, spawn: bool, connect: str | None) -> str | None:
    """Why ``CoreTrace`` cannot write this recording (then the SDK does), or None.

    Never imports ``rerun_bindings`` here: its native threads would keep the calling
    process from forking its writers (``hil_bench.bus.isolation.forkable``). A writer
    that has imported it reads its own version; any other process reads the installed
    ``rerun-sdk``'s, the same build."""
    if path is None or spawn or connect:
        return "a viewer is fed live (--spawn, --connect): rerun's SDK starts and feeds it"
    bindings = sys.modules.get("rerun_bindings")
    if bindings is not None:
        version = str(bindings.version())
    else:
        import importlib.metadata
        import importlib.util

        try:
            found = importlib.util.find_spec("rerun_bindings") is not None
            version = importlib.metadata.version("rerun-sdk") if found else ""
        except (ImportError, ValueError):  # PackageNotFoundError is an ImportError
            found, version = False, ""
        if not found:
            return "rerun_bindings is not installed"
    release = _release(version)
    if release not in CORE_RELEASES:
        return f"rerun {release or '?'} is not one this writer was compared on"
    return None


def _release(version: str) -> str:
    """``0.46`` from ``rerun_bindings.version()`` (``rerun_py 0.46.1 (...) ...``) or from
    the package's version (``0.46.1``)."""
    m = re.search(r"\b(\d+)\.(\d+)\.\d+", version)
    return f"{m.group(1)}.{m.group(2)}" if m else ""


def _descriptor(archetype: str, field: str, component: str) -> Any:
    import rerun_bindings as rb

    package = "blueprint." if archetype.startswith("blueprint.") else ""
    name = archetype.removeprefix("blueprint.")
    return rb.ComponentDescriptor(
        f"{name}:{field}",
        archetype=f"rerun.{package}archetypes.{name}",
        component_type=f"rerun.{component}",
    )


class _Descriptors:
    """The component descriptors the SDK's archetypes give the core (rerun 0.41-0.46)."""

    def __init__(self) -> None:
        d = _descriptor
        self.scalars = d("Scalars", "scalars", "components.Scalar")
        self.series_names = d("SeriesLines", "names", "components.Name")
        self.series_colours = d("SeriesLines", "colors", "components.Color")
        self.text = d("TextLog", "text", "components.Text")
        self.level = d("TextLog", "level", "components.TextLogLevel")
        self.query = d("blueprint.ViewContents", "query", "blueprint.components.QueryExpression")
        self.view_class = d(
            "blueprint.ViewBlueprint", "class_identifier", "blueprint.components.ViewClass"
        )
        self.view_name = d("blueprint.ViewBlueprint", "display_name", "components.Name")
        self.view_origin = d(
            "blueprint.ViewBlueprint", "space_origin", "blueprint.components.ViewOrigin"
        )
        self.kind = d(
            "blueprint.ContainerBlueprint", "container_kind", "blueprint.components.ContainerKind"
        )
        self.contents = d(
            "blueprint.ContainerBlueprint", "contents", "blueprint.components.IncludedContent"
        )
        self.col_shares = d(
            "blueprint.ContainerBlueprint", "col_shares", "blueprint.components.ColumnShare"
        )
        self.root = d(
            "blueprint.ViewportBlueprint", "root_container", "blueprint.components.RootContainer"
        )
        self.panel = d("blueprint.PanelBlueprint", "state", "blueprint.components.PanelState")
        self.time_panel = d(
            "blueprint.TimePanelBlueprint", "state", "blueprint.components.PanelState"
        )


_HORIZONTAL, _VERTICAL = 2, 3  # ContainerKind
_COLLAPSED = 2  # PanelState


def _rgba(rgb: RGB) -> int:
    """A colour as the SDK packs it for the core: 0xRRGGBBAA, opaque."""
    return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF


def blueprint_messages(root: str, d: _Descriptors) -> list[tuple[str, dict[Any, Any]]]:
    """``trace.blueprint([root])`` as the core messages the SDK logs for it: four series
    views on the left, the rest and the event log on the right (3 : 2), panels collapsed."""
    import pyarrow as pa

    msgs: list[tuple[str, dict[Any, Any]]] = []

    def text(*values: str) -> Any:
        return pa.array(values, pa.string())

    def view(kind: str, name: str, query: str) -> str:
        path = f"view/{uuid.uuid4()}"
        msgs.append((f"{path}/ViewContents", {d.query: text(query)}))
        msgs.append(
            (path, {d.view_class: text(kind), d.view_name: text(name), d.view_origin: text("/")})
        )
        return path

    def series(entity: str) -> str:
        return view("TimeSeries", TITLES[entity], f"+ {f'/{root}' if root else ''}/{entity}/**")

    def container(
        kind: int, contents: list[str], shares: Sequence[float] | None = None
    ) -> uuid.UUID:
        cid = uuid.uuid4()
        comps = {d.kind: pa.array([kind], pa.uint8()), d.contents: text(*contents)}
        if shares is not None:
            comps[d.col_shares] = pa.array(shares, pa.float32())
        msgs.append((f"container/{cid}", comps))
        return cid

    entities = list(TITLES)
    left = container(_VERTICAL, [series(e) for e in entities[:4]])
    right = container(
        _VERTICAL,
        [
            *(series(e) for e in entities[4:]),
            view("TextLog", "events and mode changes", "$origin/**"),
        ],
    )
    top = container(_HORIZONTAL, [f"container/{left}", f"container/{right}"], [3.0, 2.0])
    uuid_type = pa.list_(pa.field("item", pa.uint8(), nullable=False), 16)
    top_id = pa.FixedSizeListArray.from_arrays(
        pa.array(list(top.bytes), pa.uint8()), type=uuid_type
    )
    msgs.append(("viewport", {d.root: top_id}))
    for panel in ("blueprint_panel", "selection_panel"):
        msgs.append((panel, {d.panel: pa.array([_COLLAPSED], pa.uint8())}))
    msgs.append(("time_panel", {d.time_panel: pa.array([_COLLAPSED], pa.uint8())}))
    return msgs


def _blueprint_storage(root: str, d: _Descriptors) -> Any:
    """What the SDK's ``create_in_memory_blueprint`` does: the messages, memory-sunk."""
    import rerun_bindings as rb

    bp = rb.new_blueprint(
        application_id=APPLICATION_ID,
        make_default=False,
        make_thread_default=False,
        default_enabled=True,
    )
    rb.set_time_sequence("blueprint", 0, recording=bp)
    for entity, comps in blueprint_messages(root, d):
        rb.log_arrow_msg(entity, components=comps, static_=False, recording=bp)
    storage = rb.memory_recording(bp)
    rb.flush(timeout_sec=0.0, recording=bp)  # as the SDK's stream does when it is dropped
    del bp
    rb.disconnect_orphaned_recordings()
    return storage


class CoreTrace(ChunkedTrace):
    """The recording writer's side of ``RerunTrace``, to a file, through rerun's core.

    The same rows, chunks, series styles, events and mode changes, sent as the SDK
    sends them (``_write_recording`` in ``hil_bench.output.trace`` feeds either)."""

    def __init__(
        self,
        path: Path,
        *,
        root: str = "",
        chunk_rows: int | None = None,
        modes: dict[int, str],
        recording_id: str | None = None,
    ) -> None:
        import rerun_bindings as rb

        super().__init__(root, None, chunk_rows or 16384, modes)  # RerunTrace's file default
        self.error: BaseException | None = None
        self.flush_timeout_s = 5.0
        self._d = _Descriptors()
        self.rec = rb.new_recording(
            application_id=APPLICATION_ID,
            recording_id=recording_id or uuid.uuid4().hex,
            make_default=False,
            make_thread_default=False,
            default_enabled=True,
            send_properties=True,
            batcher_config=None,
        )
        storage = _blueprint_storage(self.root, self._d)
        rb.set_sinks([rb.FileSink(str(path))], default_blueprint=storage, recording=self.rec)

    def _send_static(self, root: str | None) -> None:
        import pyarrow as pa
        import rerun_bindings as rb

        for entity, names, colours in self._series_styles(root):
            comps = {
                self._d.series_colours: pa.array([_rgba(c) for c in colours], pa.uint32()),
                self._d.series_names: pa.array(names, pa.string()),
            }
            rb.log_arrow_msg(entity, components=comps, static_=True, recording=self.rec)

    def _send_block(self, block: npt.NDArray[np.float64], start: int, root: str | None) -> None:
        """Rows ``block`` (cycles ``start``...) as one column batch per entity."""
        import pyarrow as pa
        import rerun_bindings as rb

        self._send_static(root)
        n = len(block)
        t_ns = np.round(block[:, COL["t_s"]] * 1e9).astype(np.int64)
        timelines = {
            "sim_time": pa.array(t_ns.astype("timedelta64[ns]"), pa.duration("ns")),
            "cycle": pa.array(np.arange(start, start + n, dtype=np.int64), pa.int64()),
        }
        for entity, series in SERIES.items():
            cols = [COL[c] for _, c, _ in series]
            values = np.ascontiguousarray(block[:, cols]).reshape(-1)
            offsets = pa.array(np.arange(0, len(values) + 1, len(cols), dtype=np.int32))
            rb.send_arrow_chunk(
                self._entity(entity, root),
                timelines=timelines,
                components={self._d.scalars: pa.ListArray.from_arrays(offsets, pa.array(values))},
                recording=self.rec,
            )
        for i, text in self._mode_changes(block, start, root):
            t = round(block[i, 0] * 1e9)
            self._text(self._entity(MODE_ENTITY, root), text, "INFO", t, start + i)

    def _text(self, entity: str, text: str, level: str, t_ns: int, cycle: int) -> None:
        import pyarrow as pa
        import rerun_bindings as rb

        rb.set_time_duration_nanos("sim_time", t_ns, recording=self.rec)
        rb.set_time_sequence("cycle", cycle, recording=self.rec)
        comps = {
            self._d.text: pa.array([text], pa.string()),
            self._d.level: pa.array([level], pa.string()),
        }
        rb.log_arrow_msg(entity, components=comps, static_=False, recording=self.rec)

    def _send_event(self, ev: Event, root: str | None) -> None:
        entity = self._entity(f"{EVENTS_ENTITY}/{ev.kind}", root)
        self._text(entity, ev.text, ev.level, round(ev.t_s * 1e9), ev.cycle)

    def close(self) -> None:
        """Flush and write the footer."""
        import rerun_bindings as rb

        try:
            rb.flush(timeout_sec=self.flush_timeout_s, recording=self.rec)
        except RuntimeError as exc:
            self.error = exc
        finally:
            rb.disconnect(recording=self.rec)
