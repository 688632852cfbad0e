"""The DBC table cache (``hil_bench.bus.dbctable``): used only when it is the DBC's own.

cantools' parse is the reference: a cached table must equal ``derive(parse(dbc))`` in
values and types, and any cache that is not this DBC's (stale, corrupt, malformed,
unwritable) falls back to the parse, with frames packed and decoded as before.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_bench.bus import codec, dbctable

FRAMES = [
    ("HOST", "FINGER_DSP", codec.ActuatorCommand((12.35, -700.0), (1, 0))),
    ("FINGER_DSP", "HOST", codec.Encoders((3.25, -1.5), 7)),
]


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
    codec.contract()  # the shipped DBC's cache is written, as by any earlier run
    done = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    bitrate, filters, imported = done.stdout.split()
    c = codec.Contract()
    attr = c.db.dbc.attributes.get("Baudrate") if c.db.dbc is not None else None
    assert int(bitrate) == (int(attr.value) if attr is not None else 1_000_000)
    assert int(filters) == len(c.db.messages)
    assert imported == "False"
