"""Cost of the frame codec per call: the C kernel, the Python fast path, cantools (a benchmark,
not a test).

    python benchmarks/bench_codec.py [--calls N]

For every message type: ``Sender.encode`` with the compiled kernel (``kernel="c"``), the
Python fast path (``kernel="python"``, the C kernel's reference) and the cantools oracle
(``oracle=True``, the fast path's reference), and likewise ``Receiver.receive``. Each call
is timed with ``perf_counter_ns``; the three alternate call by call, so drift and noisy
neighbours on the VM hit all alike, and every C result is checked equal to the Python one
(a benchmark of a wrong kernel would be worthless). Receive is fed frames with consecutive
counters, so every call takes the full OK path (DLC, CRC, counter, decode). The garbage
collector stays on, as in the loop. The last rows add up one lock-step cycle: the host
encodes ACTUATOR_CMD, the DSP receives it and encodes ENCODERS and JOINT_TORQUES, the host
receives both (three encodes and three receives). Without the compiled kernel the C columns
are absent.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np

from hil_bench.bus import codec

#: A typical frame of each type, with the node that sends it and the one that receives it.
CASES: list[tuple[codec.Frame, str, str]] = [
    (codec.ActuatorCommand((123.45, -678.9), (1, 0)), "HOST", "FINGER_DSP"),
    (codec.Encoders((12.345, 45.678), 7), "FINGER_DSP", "HOST"),
    (
        codec.JointTorques((-33.3, 250.05), codec.SensorStatus.SENSOR2_SATURATED, 7),
        "FINGER_DSP",
        "HOST",
    ),
    (codec.DspStatus(codec.DspState.ENABLED, codec.Fault.E2E, 12, 7, 1010), "FINGER_DSP", "HOST"),
    (codec.DspControl(codec.DspRequest.ENABLE), "HOST", "FINGER_DSP"),
]
CYCLE = ("ACTUATOR_CMD", "ENCODERS", "JOINT_TORQUES")
#: Column order; "c" only where the kernel is built.
PATHS = ("c", "python", "cantools") if codec.CODEC_KERNEL == "c" else ("python", "cantools")


def timed_alternating(fns: list[Callable[[int], object]], n: int) -> list[np.ndarray]:
    """Per-call µs of each ``fn(i)``, the functions called in turn, after a short warm-up."""
    clock = time.perf_counter_ns
    for i in range(min(n, 1000)):
        for fn in fns:
            fn(i)
    out = [np.empty(n) for _ in fns]
    for i in range(n):
        for fn, times in zip(fns, out, strict=True):
            t0 = clock()
            fn(i)
            times[i] = clock() - t0
    return [t / 1000.0 for t in out]


def _sender(node: str, path: str) -> codec.Sender:
    if path == "cantools":
        return codec.Sender(node, oracle=True)
    return codec.Sender(node, kernel=path)


def _receiver(node: str, path: str) -> codec.Receiver:
    if path == "cantools":
        return codec.Receiver(node, oracle=True)
    return codec.Receiver(node, kernel=path)


def bench_case(frame: codec.Frame, tx_node: str, rx_node: str, n: int) -> dict[str, list[Any]]:
    """Per-call µs of encode and receive of ``frame``, one array per path (``PATHS``)."""
    senders = [_sender(tx_node, path) for path in PATHS]
    sent: dict[int, Any] = {}

    def encoder(k: int, tx: codec.Sender) -> Callable[[int], object]:
        def call(i: int) -> None:
            msg = tx.encode(frame)
            if k == 0:
                sent[i] = msg
            elif PATHS[k] == "python" and not msg.equals(sent.pop(i)):
                raise SystemExit(f"{frame.MESSAGE}: the C kernel's frame differs from Python's")

        return call

    enc = timed_alternating([encoder(k, tx) for k, tx in enumerate(senders)], n)
    # Frames with consecutive counters; the warm-up and the timed calls use up to 2n.
    source = codec.Sender(tx_node, kernel="python")
    msgs: list[can.Message] = [source.encode(frame) for _ in range(2 * n)]
    got: dict[int, Any] = {}

    def receiver(k: int, rx: codec.Receiver) -> Callable[[int], object]:
        feed = iter(msgs)

        def call(i: int) -> None:
            r = rx.receive(next(feed))
            if r.check is not codec.Check.OK:
                raise SystemExit(f"{frame.MESSAGE}: {PATHS[k]} receive gave {r.check}")
            if k == 0:
                got[i] = r
            elif PATHS[k] == "python" and r != got.pop(i):
                raise SystemExit(f"{frame.MESSAGE}: the C kernel's Received differs from Python's")

        return call

    receivers = [_receiver(rx_node, path) for path in PATHS]
    rec = timed_alternating([receiver(k, rx) for k, rx in enumerate(receivers)], n)
    return {"encode": enc, "receive": rec}


def bench_construction(n: int) -> tuple[float, float] | None:
    """Median µs of a C receive of ENCODERS with the frame and ``Received`` slot-filled, and
    with their classes called instead (``codec._descriptors`` off), alternating."""
    if codec.CODEC_KERNEL != "c":
        return None
    slot_filled = codec.Receiver("HOST", kernel="c")
    real = codec._descriptors
    codec._descriptors = lambda cls: None  # type: ignore[assignment]
    try:
        called = codec.Receiver("HOST", kernel="c")
    finally:
        codec._descriptors = real
    source = codec.Sender("FINGER_DSP", kernel="python")
    msgs = [source.encode(codec.Encoders((12.345, 45.678), 7)) for _ in range(2 * n)]
    feeds = iter(msgs), iter(msgs)
    a, b = timed_alternating(
        [lambda i: slot_filled.receive(next(feeds[0])), lambda i: called.receive(next(feeds[1]))],
        n,
    )
    return float(np.median(a)), float(np.median(b))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=20_000)
    n = ap.parse_args().calls
    print(
        f"# codec cost per call, µs ({n} calls each; Python {platform.python_version()}; "
        f"kernels alternating: {', '.join(PATHS)})\n"
    )
    cols = " | ".join(f"{p} median | {p} p99" for p in PATHS)
    ratio = " | Python/C |" if "c" in PATHS else " |"
    print(f"| message | op | {cols}{ratio} cantools/Python |")
    print("|---|---|" + "---|" * (2 * len(PATHS) + 1 + ("c" in PATHS)))
    medians: dict[tuple[str, str], dict[str, float]] = {}
    for frame, tx_node, rx_node in CASES:
        for op, arrays in bench_case(frame, tx_node, rx_node, n).items():
            med = {p: float(np.median(a)) for p, a in zip(PATHS, arrays, strict=True)}
            medians[(frame.MESSAGE, op)] = med
            cells = " | ".join(
                f"{med[p]:.2f} | {np.percentile(a, 99):.2f}"
                for p, a in zip(PATHS, arrays, strict=True)
            )
            speed = f" | {med['python'] / med['c']:.1f}×" if "c" in PATHS else ""
            print(
                f"| {frame.MESSAGE} | {op} | {cells}{speed} | "
                f"{med['cantools'] / med['python']:.1f}× |"
            )
    cycle = {
        p: sum(medians[(m, op)][p] for m in CYCLE for op in ("encode", "receive")) for p in PATHS
    }
    print(
        "\nOne lock-step cycle (3 encodes + 3 receives, sum of medians): "
        + ", ".join(f"{p} {cycle[p]:.1f} µs" for p in PATHS)
        + "."
    )
    built = bench_construction(n)
    if built is not None:
        print(
            f"C receive of ENCODERS, median: frame and Received slot-filled {built[0]:.2f} µs, "
            f"their classes called {built[1]:.2f} µs."
        )


if __name__ == "__main__":
    main()
