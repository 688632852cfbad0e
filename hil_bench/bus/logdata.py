"""A traffic log as per-cycle arrays: commands, motor-side encoders, link-side torques.

``read_cycles`` decodes one or more logs (candump ``.log``, ``.asc``, ``.blf``)
with the contract's codec and pairs every ACTUATOR_CMD the host sent while the
DSP was ENABLED with the ENCODERS and JOINT_TORQUES frames that answered it (the
DSP echoes the command's alive counter). That pairing is what identification
and the twin need: the command applied in cycle ``k`` and the sensors sampled
after it.

A log that cannot give that, for a reason the user can fix, raises ``LogDataError``
with a message naming the file and the reason: not a CAN log, frames of another
contract (none of our ids, or most of them failing their CRC), no enabled
segment, or too few cycles. Gaps (commands with no answer, or a pause longer
than a few periods) split a log into segments; each segment is kept with its
cycle range, so an estimator never differentiates across a gap.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
import numpy.typing as npt

from hil_bench.bus import codec

F64 = npt.NDArray[np.float64]

#: A pause between two commands longer than this many nominal periods splits a segment.
GAP_PERIODS = 3.0
#: Below this share of valid frames among our ids, the log is judged to be of another contract.
MIN_VALID_SHARE = 0.5


class LogDataError(Exception):
    """A log that cannot be used; the message names the file and the reason."""


@dataclass(frozen=True)
class Segment:
    """Cycles ``start .. stop-1`` of a ``CycleData``: consecutive, each answered, no pause."""

    start: int
    stop: int

    @property
    def cycles(self) -> int:
        return self.stop - self.start


@dataclass
class CycleData:
    """One row per answered command sent while ENABLED, in time order."""

    source: list[str]
    t_s: F64  # the command's timestamp in the log
    command_nmm: F64  # (n, 2) actuator torque commands
    actuator_deg: F64  # (n, 2) motor-side encoders answering the command
    joint_torque_nmm: F64  # (n, 2) link-side torque sensors answering the command
    segments: list[Segment] = field(default_factory=list)
    period_s: float = 1e-3
    unanswered: int = 0  # commands sent while ENABLED with no valid answer
    #: Per segment: encoders answering the last command before it (the state it starts from)
    #: and how many commands the DSP received while not ENABLED just before (the priming
    #: command of a bench's start-up steps the plant unpowered, as on the hand).
    start_actuator_deg: list[tuple[float, float]] = field(default_factory=list)
    unpowered_steps: list[int] = field(default_factory=list)
    #: The row each log file's rows begin at (none: one log).
    log_starts: list[int] = field(default_factory=list)

    def time_in_log_s(self) -> F64:
        """Each row's time since its own log's first row: a run's DSP starts its clock (and the
        sensors' drift) at its start, and the wall time between two recordings is no data."""
        t = self.t_s.copy()
        starts = [s for s in self.log_starts if s < self.cycles] or [0]
        for a, b in itertools.pairwise([*starts, self.cycles]):
            t[a:b] -= self.t_s[a]
        return t

    @property
    def cycles(self) -> int:
        return int(self.t_s.shape[0])

    def slice(self, seg: Segment) -> CycleData:
        s = slice(seg.start, seg.stop)
        return CycleData(
            self.source,
            self.t_s[s],
            self.command_nmm[s],
            self.actuator_deg[s],
            self.joint_torque_nmm[s],
            [Segment(0, seg.cycles)],
            self.period_s,
            0,
            [self.start_actuator_deg[self.segments.index(seg)]],
            [self.unpowered_steps[self.segments.index(seg)]],
        )


def _read_one(path: Path) -> tuple[list[tuple[float, int, object]], int, int]:
    """Decoded frames ``(t_s, sender_is_host, frame)``; counts of our frames and valid ones."""
    if path.is_dir():
        raise LogDataError(f"{path}: is a folder, not a CAN log")
    if not path.exists():
        raise LogDataError(f"{path}: no such file")
    try:
        messages = list(can.LogReader(str(path)))
    except FileNotFoundError:
        raise LogDataError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogDataError(f"{path}: is a folder, not a CAN log") from None
    except Exception as exc:  # python-can's readers raise many types on bad files
        raise LogDataError(
            f"{path}: not a readable CAN log ({type(exc).__name__}: {exc})"
        ) from None
    host_ids = codec.contract().sent_by("HOST")
    ours = set(codec.contract().ids)
    # A log may have gaps: accept any counter step, the pairing below needs only valid frames.
    from_host = codec.Receiver("FINGER_DSP", max_counter_gap=15)
    from_dsp = codec.Receiver("HOST", max_counter_gap=15)
    out: list[tuple[float, int, object]] = []
    seen = valid = 0
    for m in messages:
        if m.is_error_frame or m.arbitration_id not in ours:
            continue
        seen += 1
        is_host = m.arbitration_id in host_ids
        rx = (from_host if is_host else from_dsp).receive(m)
        if rx.check is codec.Check.OK and rx.frame is not None:
            valid += 1
            out.append((float(m.timestamp), int(is_host), rx.frame))
    return out, seen, valid


def read_cycles(paths: list[Path], *, period_s: float = 1e-3) -> CycleData:
    """Decode ``paths`` (in order) into per-cycle arrays; see the module docstring."""
    if not paths:
        raise LogDataError("no traffic log given")
    t_l: list[float] = []
    u_l: list[tuple[float, float]] = []
    e_l: list[tuple[float, float]] = []
    j_l: list[tuple[float, float]] = []
    breaks: list[int] = []  # row indices where a new segment must start
    file_starts: list[int] = []  # row indices where each file's rows begin
    unanswered = 0
    # what came just before a row that starts a segment: last encoders seen, unpowered commands
    start_at: dict[int, tuple[tuple[float, float] | None, int]] = {}
    for path in paths:
        frames, seen, valid = _read_one(path)
        if seen == 0:
            raise LogDataError(
                f"{path}: no frame of this bench's CAN contract (ids "
                f"{', '.join(hex(i) for i in sorted(codec.contract().ids))}): "
                "a log of another DBC?"
            )
        if valid < MIN_VALID_SHARE * seen:
            raise LogDataError(
                f"{path}: only {valid} of {seen} frames with this contract's ids pass their E2E "
                "check: a log of another DBC or of a different data-ID assignment"
            )
        breaks.append(len(t_l))
        file_starts.append(len(t_l))
        enabled = False
        pending: codec.ActuatorCommand | None = None
        pending_t = 0.0
        enc: codec.Encoders | None = None
        trq: codec.JointTorques | None = None
        last_enc: tuple[float, float] | None = None
        unpowered = 0
        for t, is_host, frame in frames:
            if isinstance(frame, codec.Encoders):
                last_enc = frame.actuator_deg
            if isinstance(frame, codec.DspControl):
                if frame.request is not codec.DspRequest.ENABLE:
                    enabled = False
            elif isinstance(frame, codec.DspStatus):
                enabled = frame.state is codec.DspState.ENABLED
            elif isinstance(frame, codec.ActuatorCommand) and is_host:
                if pending is not None and enabled:
                    unanswered += 1
                    breaks.append(len(t_l))
                if enabled:
                    start_at.setdefault(len(t_l), (last_enc, unpowered))
                    unpowered = 0
                else:
                    unpowered += 1
                pending, pending_t, enc, trq = (frame if enabled else None), t, None, None
            elif isinstance(frame, codec.Encoders):
                enc = frame
            elif isinstance(frame, codec.JointTorques):
                trq = frame
            if (
                pending is not None
                and enc is not None
                and trq is not None
                and enc.cmd_counter == trq.cmd_counter == pending.counter
            ):
                t_l.append(pending_t)
                u_l.append(pending.torque_nmm)
                e_l.append(enc.actuator_deg)
                j_l.append(trq.torque_nmm)
                pending = enc = trq = None
    t_arr = np.asarray(t_l, dtype=np.float64)
    if t_arr.shape[0] == 0:
        names = ", ".join(str(p) for p in paths)
        raise LogDataError(
            f"{names}: no answered actuator command while the DSP was ENABLED "
            "(the log holds no closed-loop run)"
        )
    pause = np.flatnonzero(np.diff(t_arr) > GAP_PERIODS * period_s) + 1
    cuts = sorted({0, *breaks, *pause.tolist(), t_arr.shape[0]})
    segments = [Segment(a, b) for a, b in itertools.pairwise(cuts) if b > a]
    enc_arr = np.asarray(e_l, dtype=np.float64).reshape(-1, 2)
    starts: list[tuple[float, float]] = []
    unpowered_steps: list[int] = []
    for seg in segments:
        before, steps = start_at.get(seg.start, (None, 0))
        if before is None or seg.start not in start_at:
            before = (float(enc_arr[seg.start, 0]), float(enc_arr[seg.start, 1]))
        starts.append(before)
        unpowered_steps.append(steps if seg.start in start_at else 0)
    return CycleData(
        [str(p) for p in paths],
        t_arr,
        np.asarray(u_l, dtype=np.float64).reshape(-1, 2),
        enc_arr,
        np.asarray(j_l, dtype=np.float64).reshape(-1, 2),
        segments,
        period_s,
        unanswered,
        starts,
        unpowered_steps,
        sorted(set(file_starts)),
    )
