"""The recording written through rerun's core against the same written through its SDK.

``hil_bench.output.rrdcore.CoreTrace`` makes the core calls the SDK makes for
``RerunTrace``; here one run's rows and events go through both, and the two files are
read back with rerun's own reader and compared store by store: every chunk of the
recording (entity, columns, Arrow types, field metadata, values) in file order, and the
blueprint's chunks as a set, its random view and container ids replaced by labels made
from the layout. What differs by nature is set aside: row and chunk ids, the log time
(wall clock), the recording's start time, store ids.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import pytest

from hil_bench.output import rrdcore
from hil_bench.output.trace import _open_writer, _write_recording, mode_names, rrd_problem

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")
VOLATILE_COLUMNS = {"rerun.controls.RowId", "log_time"}
VOLATILE_VALUES = {("/__properties", "RecordingInfo:start_time")}


@pytest.fixture(scope="module")
def run_items() -> list[tuple[Any, ...]]:
    """A 1.6 s run's rows and events, as the loop hands them to its recording's writer
    (events before the row batch that holds their cycle; 500-row batches, so that
    chunks gather across batches)."""
    from hil_bench.run.runner import RunOptions, run_scenario
    from hil_bench.scenario.schema import load_scenario

    res = run_scenario(
        load_scenario(PAPER, ["duration_s=1.6"]), RunOptions(recording=False, handle_sigint=False)
    )
    data = res.trace.data[: res.trace.rows]
    events = sorted(res.report.events, key=lambda e: e.cycle)
    assert events and len(data) == 1600
    items: list[tuple[Any, ...]] = []
    j = 0
    for start in range(0, len(data), 500):
        end = min(len(data), start + 500)
        while j < len(events) and events[j].cycle < end:
            items.append(("event", events[j], None))
            j += 1
        items.append(("rows", data[start:end], start, None))
    items += [("event", e, None) for e in events[j:]]
    return items


def write(path: Path, items: list[tuple[Any, ...]], writer: str, chunk_rows: int | None) -> None:
    kwargs = {"root": "", "spawn": False, "connect": None, "chunk_rows": chunk_rows}
    error = _write_recording(iter(items), path, {**kwargs, "modes": mode_names(), "writer": writer})
    assert error is None
    assert rrd_problem(path) is None


def canonical(path: Path, kind: str) -> list[tuple[Any, ...]]:
    """Every chunk of the file's ``kind`` store, without what differs by nature."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (store,) = reader.recordings() if kind == "recording" else reader.blueprints()
    batches = [(c.entity_path, c.to_record_batch()) for c in reader.stream(store=store)]
    labels = _blueprint_labels(batches) if kind == "blueprint" else {}

    def named(text: str) -> str:
        return UUID.sub(lambda m: f"<{labels.get(m.group(), '?')}>", text)

    out = []
    for entity, batch in batches:
        columns = []
        for i, f in enumerate(batch.schema):
            if f.name in VOLATILE_COLUMNS:
                continue
            values: Any = batch.column(i).to_pylist()
            if (entity, f.name) in VOLATILE_VALUES:
                values = "<set aside>"
            elif f.name == "ViewportBlueprint:root_container":
                values = [[named(str(uuid.UUID(bytes=bytes(v)))) for v in row] for row in values]
            elif pa.types.is_list(f.type) and pa.types.is_string(f.type.value_type):
                values = [None if row is None else [named(s) for s in row] for row in values]
            meta = sorted((k.decode(), v.decode()) for k, v in (f.metadata or {}).items())
            columns.append((f.name, str(f.type), f.nullable, repr(meta), repr(values)))
        schema = {k.decode(): v.decode() for k, v in (batch.schema.metadata or {}).items()}
        schema.pop("rerun:id")
        schema["rerun:entity_path"] = named(schema["rerun:entity_path"])
        out.append((named(entity), repr(sorted(schema.items())), tuple(sorted(columns))))
    return out


def _blueprint_labels(batches: list[tuple[str, Any]]) -> dict[str, str]:
    """A view's id -> its name; a container's -> its kind and its contents' labels."""
    views: dict[str, str] = {}
    containers: dict[str, dict[str, Any]] = {}
    for entity, batch in batches:
        m = UUID.search(entity)
        if m is None or entity.endswith("/ViewContents"):
            continue
        row = {
            f.name: batch.column(i).to_pylist()[0]
            for i, f in enumerate(batch.schema)
            if f.name not in VOLATILE_COLUMNS
        }
        if entity.startswith("/view/"):
            views[m.group()] = "view " + row["ViewBlueprint:display_name"][0]
        else:
            containers[m.group()] = row
    labels = dict(views)

    def label(u: str) -> str:
        if u not in labels:
            row = containers[u]
            kids = [label(UUID.search(c).group()) for c in row["ContainerBlueprint:contents"]]  # type: ignore[union-attr]
            labels[u] = f"container {row['ContainerBlueprint:container_kind']} ({'; '.join(kids)})"
        return labels[u]

    for u in containers:
        label(u)
    return labels


@pytest.mark.parametrize("chunk_rows", [None, 700])
def test_the_core_writer_writes_what_the_sdk_writes(
    tmp_path: Path, run_items: list[tuple[Any, ...]], chunk_rows: int | None
) -> None:
    """One chunk per entity (the file default), and chunks cut across the loop's batches."""
    sdk, core = tmp_path / "sdk.rrd", tmp_path / "core.rrd"
    write(sdk, run_items, "sdk", chunk_rows)
    write(core, run_items, "core", chunk_rows)
    recording = canonical(sdk, "recording")
    assert len(recording) > 20  # series, styles, mode changes, events, properties
    assert canonical(core, "recording") == recording
    blueprint = canonical(sdk, "blueprint")
    assert len(blueprint) > 20 and "<?>" not in repr(blueprint)  # every id labelled
    assert sorted(canonical(core, "blueprint")) == sorted(blueprint)


def test_a_changed_value_is_seen(tmp_path: Path, run_items: list[tuple[Any, ...]]) -> None:
    """The comparison can fail: one event's text changed in one file."""
    changed = list(run_items)
    k = next(i for i, item in enumerate(changed) if item[0] == "event")
    ev = changed[k][1]
    changed[k] = ("event", type(ev)(**{**ev.__dict__, "text": ev.text + "!"}), None)
    write(tmp_path / "a.rrd", run_items, "core", None)
    write(tmp_path / "b.rrd", changed, "core", None)
    assert canonical(tmp_path / "a.rrd", "recording") != canonical(tmp_path / "b.rrd", "recording")


CHILD = """
import json, sys
from pathlib import Path
import numpy as np
from hil_bench.output.trace import COLUMNS, _write_recording, mode_names
rows = np.zeros((50, len(COLUMNS)))
rows[:, 0] = np.arange(50) * 1e-3
kwargs = {"root": "", "spawn": False, "connect": None, "chunk_rows": None,
          "modes": mode_names(), "writer": "auto"}
error = _write_recording(iter([("rows", rows, 0, None)]), Path(sys.argv[1]), kwargs)
print(json.dumps({"error": error, "sdk": "rerun" in sys.modules}))
"""


def test_the_core_writer_never_imports_rerun_s_sdk(tmp_path: Path) -> None:
    out = tmp_path / "t.rrd"
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(out)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen == {"error": None, "sdk": False}, done.stderr
    assert rrd_problem(out) is None


def test_where_the_core_writer_does_not_go_the_sdk_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A viewer, ``sdk`` asked for, or a rerun release the core writer was not compared on."""
    from hil_bench.output.trace import RerunTrace

    assert rrdcore.core_refusal(tmp_path / "t.rrd", False, None) is None
    assert "viewer" in (rrdcore.core_refusal(tmp_path / "t.rrd", True, None) or "")
    assert "viewer" in (rrdcore.core_refusal(None, False, None) or "")
    import rerun_bindings

    monkeypatch.setattr(rerun_bindings, "version", lambda: "rerun_py 0.99.0 (x) [y]")
    assert "0.99 is not one" in (rrdcore.core_refusal(tmp_path / "t.rrd", False, None) or "")
    kwargs = {"root": "", "spawn": False, "connect": None, "modes": mode_names()}
    trace = _open_writer(tmp_path / "t.rrd", {**kwargs, "writer": "auto"})
    assert isinstance(trace, RerunTrace)
    trace.close()


@pytest.mark.parametrize(
    ("value", "args", "message"),
    [
        ("fast", [], "HIL_BENCH_RECORDING_WRITER='fast': expected sdk, core or auto"),
        ("core", ["--connect", "rerun+http://127.0.0.1:9/proxy"], "a viewer is fed live"),
    ],
)
def test_a_bad_writer_choice_is_one_line_and_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, value: str, args: list[str], message: str
) -> None:
    from click.testing import CliRunner

    from hil_bench.cli import main

    monkeypatch.setenv(rrdcore.WRITER_ENV, value)
    r = CliRunner().invoke(main, ["run", str(PAPER), "--out", str(tmp_path), *args])
    assert r.exit_code == 2, r.output
    assert message in r.output and "Traceback" not in r.output
    assert list(tmp_path.iterdir()) == []  # nothing ran


def test_the_prestarted_writer_imports_the_core_for_a_file_the_sdk_for_a_viewer(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from hil_bench.cli import RECORDING_IMPORTS, RECORDING_IMPORTS_SDK, recording_imports

    monkeypatch.delenv(rrdcore.WRITER_ENV, raising=False)
    assert "rerun" not in RECORDING_IMPORTS and "rerun_bindings" in RECORDING_IMPORTS
    assert recording_imports(["run", str(PAPER)]) == RECORDING_IMPORTS
    assert recording_imports(["run", str(PAPER), "--spawn"]) == RECORDING_IMPORTS_SDK
    assert recording_imports(["run", str(PAPER), "--connect=rerun+http://x/proxy"]) == (
        RECORDING_IMPORTS_SDK
    )
    monkeypatch.setenv(rrdcore.WRITER_ENV, "sdk")
    assert recording_imports(["run", str(PAPER)]) == RECORDING_IMPORTS_SDK


# ``hil-bench run`` as the console script runs it, then what its own process imported.
FORCED = """
import json, sys
from hil_bench import cli
code = cli.run_main(sys.argv[1:])
print(json.dumps({"code": code, "sdk": "rerun" in sys.modules,
                  "core": "rerun_bindings" in sys.modules}))
"""


def test_a_run_told_to_use_the_core_writer_uses_it(tmp_path: Path) -> None:
    """Review: checking ``core`` imported the core in the run's own process, whose native
    threads then kept it from forking its writer: the SDK wrote the file from a thread."""
    args = ["run", str(PAPER), "-q", "--duration", "0.3", "--out", str(tmp_path)]
    env = {**__import__("os").environ, rrdcore.WRITER_ENV: "core"}
    done = subprocess.run(
        [sys.executable, "-c", FORCED, *args], cwd=ROOT, env=env, capture_output=True, text=True
    )
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen == {"code": 0, "sdk": False, "core": False}, done.stderr
    (run_dir,) = tmp_path.iterdir()
    assert rrd_problem(run_dir / "trace.rrd") is None


def test_a_bad_writer_choice_stops_a_library_run_before_it_starts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Review: ``replay`` and the pytest plugin got an aborted report, not a set-up error."""
    from hil_bench.run.runner import RunOptions, SetupError, run_scenario
    from hil_bench.scenario.schema import load_scenario

    monkeypatch.setenv(rrdcore.WRITER_ENV, "fast")
    with pytest.raises(SetupError, match="expected sdk, core or auto"):
        run_scenario(load_scenario(PAPER), RunOptions(out_dir=tmp_path / "r", handle_sigint=False))
