"""Cost of the frame codec per call, compiled fast path against cantools (a benchmark, not a test).

    python benchmarks/bench_codec.py [--calls N]

For every message type: ``Sender.encode`` on the fast path against the same
call on the cantools oracle (``Sender(node, oracle=True)``, the reference the
tests compare the fast path with), and likewise ``Receiver.receive``.
Each call is timed with ``perf_counter_ns``; the fast and the cantools call
alternate, so drift and noisy neighbours on the VM hit both alike. Receive is
fed frames with consecutive counters, so every call takes the full OK path
(DLC, CRC, counter, decode). The garbage collector stays on, as in the loop.
The last rows add up one lock-step cycle: the host encodes ACTUATOR_CMD, the
DSP receives it and encodes ENCODERS and JOINT_TORQUES, the host receives
both (three encodes and three receives).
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


def timed_pair(
    fast: Callable[[int], object], ref: Callable[[int], object], n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-call µs of ``fast(i)`` and ``ref(i)``, alternating, after a short warm-up."""
    clock = time.perf_counter_ns
    for i in range(min(n, 1000)):
        fast(i)
        ref(i)
    a, b = np.empty(n), np.empty(n)
    for i in range(n):
        t0 = clock()
        fast(i)
        t1 = clock()
        ref(i)
        t2 = clock()
        a[i] = t1 - t0
        b[i] = t2 - t1
    return a / 1000.0, b / 1000.0


def bench_case(
    frame: codec.Frame, tx_node: str, rx_node: str, n: int
) -> dict[str, tuple[Any, Any]]:
    """Per-call µs of encode and receive of ``frame``: (fast, cantools) for each."""
    tx_fast, tx_ref = codec.Sender(tx_node), codec.Sender(tx_node, oracle=True)
    enc = timed_pair(lambda i: tx_fast.encode(frame), lambda i: tx_ref.encode(frame), n)
    # Frames with consecutive counters; the warm-up and the timed calls use up to 2n.
    source = codec.Sender(tx_node)
    msgs: list[can.Message] = [source.encode(frame) for _ in range(2 * n)]
    rx_fast, rx_ref = codec.Receiver(rx_node), codec.Receiver(rx_node, oracle=True)
    fast_feed, ref_feed = iter(msgs), iter(msgs)

    def fast_rx(i: int) -> None:
        assert rx_fast.receive(next(fast_feed)).check is codec.Check.OK

    def ref_rx(i: int) -> None:
        assert rx_ref.receive(next(ref_feed)).check is codec.Check.OK

    return {"encode": enc, "receive": timed_pair(fast_rx, ref_rx, n)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=20_000)
    n = ap.parse_args().calls
    print(f"# codec cost per call, µs ({n} calls each; Python {platform.python_version()})\n")
    print("| message | op | fast median | fast p99 | cantools median | cantools p99 | speed-up |")
    print("|---|---|---|---|---|---|---|")
    medians: dict[tuple[str, str], tuple[float, float]] = {}
    for frame, tx_node, rx_node in CASES:
        for op, (a, b) in bench_case(frame, tx_node, rx_node, n).items():
            ma, mb = float(np.median(a)), float(np.median(b))
            medians[(frame.MESSAGE, op)] = (ma, mb)
            print(
                f"| {frame.MESSAGE} | {op} | {ma:.2f} | {np.percentile(a, 99):.2f} "
                f"| {mb:.2f} | {np.percentile(b, 99):.2f} | {mb / ma:.1f}× |"
            )
    fast = sum(medians[(m, op)][0] for m in CYCLE for op in ("encode", "receive"))
    ref = sum(medians[(m, op)][1] for m in CYCLE for op in ("encode", "receive"))
    print(
        f"\nOne lock-step cycle (3 encodes + 3 receives, sum of medians): "
        f"fast {fast:.1f} µs, cantools {ref:.1f} µs ({ref / fast:.1f}×)."
    )


if __name__ == "__main__":
    main()
