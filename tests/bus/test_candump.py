"""The traffic log's own candump writer: byte for byte python-can's ``CanutilsLogWriter``.

python-can stays the reference: the same frames, each as a ``can.Message`` to its
writer and as the pipe's fields to ours, must give the same file.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_bench.bus.trafficlog import CandumpWriter, Wire

CHANNELS = st.one_of(
    st.sampled_from(["can0", "vcan0", "0", "12", "virtual", "unnumbered"]),
    st.from_regex(r"[0-9]{1,4}", fullmatch=True),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789-_.", min_size=1, max_size=24),
)


@st.composite
def frames(draw: st.DrawFn) -> tuple[Wire, float]:
    ext = draw(st.booleans())
    fd = draw(st.booleans())
    data = draw(st.binary(max_size=64 if fd else 8))
    wire: Wire = (
        draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF)),
        ext,
        draw(st.booleans()),  # remote
        draw(st.booleans()),  # error frame
        draw(st.integers(0, 64 if fd else 15)),  # the DLC field, whatever the data
        data,
        fd,
        draw(st.booleans()),  # bitrate switch
        draw(st.booleans()),  # error state indicator
        draw(st.booleans()),  # rx
        0.0,  # the run's time: only the timeline reads it
    )
    # wall-clock epochs and small times, some earlier than the first frame's
    timestamp = draw(
        st.one_of(st.floats(0, 4e9, allow_nan=False), st.floats(0, 10, allow_nan=False))
    )
    return wire, timestamp


def _message(w: Wire, timestamp: float, channel: str) -> can.Message:
    return can.Message(
        timestamp=timestamp, arbitration_id=w[0], is_extended_id=w[1], is_remote_frame=w[2],
        is_error_frame=w[3], channel=channel, dlc=w[4], data=w[5], is_fd=w[6],
        bitrate_switch=w[7], error_state_indicator=w[8], is_rx=w[9], check=False,
    )  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(st.lists(frames(), min_size=1, max_size=12), CHANNELS)
def test_candump_lines_are_byte_for_byte_python_cans(
    logged: list[tuple[Wire, float]], channel: str
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ours, theirs = Path(tmp) / "ours.log", Path(tmp) / "theirs.log"
        writer = CandumpWriter(ours)
        reference = can.io.CanutilsLogWriter(theirs)
        for w, timestamp in logged:
            writer.on_wire(w, timestamp, channel)
            reference.on_message_received(_message(w, timestamp, channel))
        writer.stop()
        reference.stop()
        assert ours.read_bytes() == theirs.read_bytes()


def test_a_frame_before_the_first_gets_the_first_frames_time(tmp_path: Path) -> None:
    """python-can's rule, written down: it is why the property test draws such times."""
    w: Wire = (0x100, False, False, False, 2, b"\x01\x02", False, False, False, False, 0.0)
    writer = CandumpWriter(tmp_path / "t.log")
    writer.on_wire(w, 5.0, "can0")
    writer.on_wire(w, 4.0, "can0")
    writer.on_wire(w, 6.0, "7")
    writer.stop()
    assert (tmp_path / "t.log").read_text().splitlines() == [
        "(5.000000) can0 100#0102 T",
        "(5.000000) can0 100#0102 T",
        "(6.000000) can7 100#0102 T",
    ]


def test_a_full_disk_under_the_candump_writer_is_the_logs_error(tmp_path: Path) -> None:
    """A real ENOSPC (Linux's /dev/full) from the log's own writer reaches the report."""
    import errno

    from hil_bench.bus.trafficlog import TrafficLog

    (tmp_path / "traffic.log").symlink_to("/dev/full")
    log = TrafficLog(tmp_path / "traffic.log", epoch_s=0.0)
    for i in range(3):
        log.add(can.Message(arbitration_id=0x100 + i, data=b"\x01"), is_rx=True, t_s=i * 1e-3)
    log.close()
    assert isinstance(log.error, OSError) and log.error.errno == errno.ENOSPC
