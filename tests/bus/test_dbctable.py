"""The DBC table cache (``hil_bench.bus.dbctable``): used only when it is the DBC's own.

cantools' parse is the reference: a cached table must equal ``derive(parse(dbc))`` in
values and types, and any cache that is not this DBC's (stale, corrupt, malformed,
unwritable) falls back to the parse, with frames packed and decoded as before.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hil_bench.bus import codec, dbctable

FRAMES = [
    ("HOST", "FINGER_DSP", codec.ActuatorCommand((12.35, -700.0), (1, 0))),
    ("FINGER_DSP", "HOST", codec.Encoders((3.25, -1.5), 7)),
]


@pytest.fixture(autouse=True)
def caches_written(monkeypatch: pytest.MonkeyPatch) -> None:
    """Caches are written beside the DBC, as by a user's Python (this machine's environment
    may set PYTHONDONTWRITEBYTECODE or PYTHONPYCACHEPREFIX; tests of those set them)."""
    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    monkeypatch.setattr(sys, "pycache_prefix", None)


def _dbc(tmp_path: Path, text: str | None = None) -> Path:
    path = tmp_path / "finger.dbc"
    path.write_text(codec.DBC_PATH.read_text() if text is None else text)
    return path


def _cache_of(path: Path) -> Path:
    (cache,) = (path.parent / "__pycache__").glob(f"{path.stem}.*.json")
    return cache


def _parsed(c: codec.Contract) -> bool:
    """Whether ``c`` holds cantools' database (it parsed the DBC)."""
    return "db" in vars(c)


def _frames_as_the_oracle(c: codec.Contract) -> None:
    """``c``'s fast path packs and decodes as cantools does, frame by frame."""
    for tx, rx, frame in FRAMES:
        msg = codec.Sender(tx, c).encode(frame)
        assert msg.equals(codec.Sender(tx, c, oracle=True).encode(frame))
        got = codec.Receiver(rx, c).receive(msg)
        ref = codec.Receiver(rx, c, oracle=True).receive(msg)
        assert got.check is codec.Check.OK and got.frame == ref.frame


def test_the_cached_table_is_cantools_own(tmp_path: Path) -> None:
    path = _dbc(tmp_path)
    first = codec.Contract(path)
    assert _parsed(first) and _cache_of(path).is_file()
    second = codec.Contract(path)
    assert not _parsed(second)  # read from the cache
    reference = dbctable.derive(dbctable.parse(path))
    assert repr(second.table) == repr(reference)  # repr: an int scale stays an int
    assert second.fallbacks == first.fallbacks == {}
    assert set(second.codecs) == set(first.codecs) == set(codec.FRAME_TYPES)
    _frames_as_the_oracle(second)


def test_a_changed_dbc_is_parsed_again(tmp_path: Path) -> None:
    path = _dbc(tmp_path)
    codec.Contract(path)
    old = _cache_of(path)
    text = codec.DBC_PATH.read_text()
    changed = text.replace(
        'SG_ Angle1 : 16|24@1- (0.001,0) [-8000|8000] "deg" HOST',
        'SG_ Angle1 : 16|24@1- (0.002,0) [-8000|8000] "deg" HOST',
    )
    assert changed != text
    path.write_text(changed)
    c = codec.Contract(path)
    assert _parsed(c)
    assert c.messages["ENCODERS"].layouts is not None
    assert c.messages["ENCODERS"].layouts["Angle1"].scale == 0.002
    assert repr(c.table) == repr(dbctable.derive(dbctable.parse(path)))
    _frames_as_the_oracle(c)
    assert old.is_file() and len(list(old.parent.glob("*.json"))) == 2


@pytest.mark.parametrize(
    "content",
    [
        "{not json",
        "",
        json.dumps({"key": "x"}),
        "KEY",  # the right key, a table of the wrong shape
        "FORMAT",  # another format's cache at this path
    ],
    ids=["garbage", "empty", "no-table", "bad-table", "other-format"],
)
def test_a_cache_that_is_not_this_dbcs_is_never_used(tmp_path: Path, content: str) -> None:
    path = _dbc(tmp_path)
    codec.Contract(path)
    cache = _cache_of(path)
    good = cache.read_text()
    doc = json.loads(good)
    if content == "KEY":
        content = json.dumps({"key": doc["key"], "table": {"messages": [{"name": 1}]}})
    elif content == "FORMAT":
        doc["key"]["format"] = dbctable.FORMAT + 1
        doc["table"]["messages"][0]["frame_id"] += 1  # would mis-address a frame if used
        content = json.dumps(doc)
    cache.write_text(content)
    c = codec.Contract(path)
    assert _parsed(c)
    assert repr(c.table) == repr(dbctable.derive(dbctable.parse(path)))
    _frames_as_the_oracle(c)
    assert json.loads(cache.read_text()) == json.loads(good)  # rewritten, this DBC's again
    again = codec.Contract(path)
    assert not _parsed(again) and repr(again.table) == repr(c.table)


def test_an_unwritable_cache_is_rebuilt_each_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _dbc(tmp_path)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setattr(dbctable, "cache_path", lambda p, sha: blocker / "sub" / "x.json")
    for _ in range(2):
        c = codec.Contract(path)
        assert _parsed(c)
        _frames_as_the_oracle(c)
    assert not (tmp_path / "__pycache__").exists()


def test_a_run_with_the_cache_never_imports_cantools(tmp_path: Path) -> None:
    """The main job's start-up and codec set-up run without cantools once the cache is in."""
    child = """
import sys
import hil_bench.cli.run, hil_bench.run.runner
from hil_bench.bus import codec
from hil_bench.bus.open import contract_filters
from hil_bench.bus.trafficlog import dbc_bitrate
c = codec.contract()
codec.Sender("HOST").encode(codec.ActuatorCommand((1.0, 2.0)))
codec.Receiver("HOST")
print(dbc_bitrate(), len(contract_filters()), "cantools" in sys.modules)
"""
    dbctable.load_table(codec.DBC_PATH)  # the shipped DBC's cache is in, as after any run
    done = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    bitrate, filters, imported = done.stdout.split()
    c = codec.Contract()
    attr = c.db.dbc.attributes.get("Baudrate") if c.db.dbc is not None else None
    assert int(bitrate) == (int(attr.value) if attr is not None else 1_000_000)
    assert int(filters) == len(c.db.messages)
    assert imported == "False"


def test_no_cache_is_written_where_python_writes_no_bytecode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """PYTHONDONTWRITEBYTECODE: nothing is written; a cache already there is still read."""
    path = _dbc(tmp_path)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    assert _parsed(codec.Contract(path))
    assert not (tmp_path / "__pycache__").exists()
    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    codec.Contract(path)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    assert not _parsed(codec.Contract(path))


def test_the_cache_goes_under_pycache_prefix(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "src").mkdir()
    path = _dbc(tmp_path / "src")
    prefix = tmp_path / "prefix"
    monkeypatch.setattr(sys, "pycache_prefix", str(prefix))
    codec.Contract(path)
    folder = path.parent.resolve()
    (cache,) = (prefix / folder.relative_to(folder.anchor)).glob("finger.*.json")
    assert cache.is_file() and not (path.parent / "__pycache__").exists()
    assert not _parsed(codec.Contract(path))


def test_the_cache_is_readable_by_everyone_the_umask_lets(tmp_path: Path) -> None:
    """mkstemp makes 0600: a cache written by one user (sudo, for real time) would be
    unreadable to the next, who would parse the DBC on every run without a word."""
    path = _dbc(tmp_path)
    old = os.umask(0o022)
    try:
        codec.Contract(path)
    finally:
        os.umask(old)
    assert _cache_of(path).stat().st_mode & 0o777 == 0o644


def test_another_cantools_or_other_code_parses_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _dbc(tmp_path)
    codec.Contract(path)
    assert not _parsed(codec.Contract(path))
    version = importlib.metadata.version
    monkeypatch.setattr(
        importlib.metadata, "version", lambda name: "0.0.1" if name == "cantools" else version(name)
    )
    assert _parsed(codec.Contract(path))  # and the new cantools' cache is written
    other = tmp_path / "dbctable_changed.py"
    other.write_text(Path(dbctable.__file__).read_text() + "\n# changed\n")
    monkeypatch.setattr(dbctable, "__file__", str(other))
    assert _parsed(codec.Contract(path))  # a derivation that may differ: not its table


@pytest.mark.parametrize(
    ("field", "value"),
    [("start", "16"), ("signed", 1), ("scale", None), ("extra", 0)],
    ids=["str-for-int", "int-for-bool", "none-for-number", "unknown-field"],
)
def test_a_cached_layout_of_the_wrong_type_is_never_used(
    tmp_path: Path, field: str, value: object
) -> None:
    path = _dbc(tmp_path)
    codec.Contract(path)
    cache = _cache_of(path)
    doc = json.loads(cache.read_text())
    layouts = next(m["layouts"] for m in doc["table"]["messages"] if m["layouts"])
    next(iter(layouts.values()))[field] = value
    cache.write_text(json.dumps(doc))
    c = codec.Contract(path)
    assert _parsed(c)
    _frames_as_the_oracle(c)


def test_a_message_left_on_cantools_is_parsed_at_set_up_from_a_cached_table(
    tmp_path: Path,
) -> None:
    """Not on its first encode, which may be inside a 1 ms real-time period."""
    path = _dbc(
        tmp_path,
        codec.DBC_PATH.read_text().replace(
            'SG_ Torque1 : 16|16@1- (0.05,0) [-1600|1600] "N.mm" FINGER_DSP',
            'SG_ Torque1 : 23|16@0- (0.05,0) [-1600|1600] "N.mm" FINGER_DSP',
        ),
    )
    codec.Contract(path)
    c = codec.Contract(path)  # its table from the cache
    assert set(c.fallbacks) == {"ACTUATOR_CMD"}
    assert _parsed(c)
    frame = codec.ActuatorCommand((5.0, -3.3), (1, 0))
    msg = codec.Sender("HOST", c).encode(frame)
    assert msg.equals(codec.Sender("HOST", c, oracle=True).encode(frame))
    rx = codec.Receiver("FINGER_DSP", c).receive(msg)
    assert rx.check is codec.Check.OK and rx.frame.torque_nmm[0] == pytest.approx(5.0, abs=0.025)
