"""Time one plant ``step`` and one sensor ``sample`` per 1 kHz cycle (run as a script).

The finger is driven the way a torque-controlled contact run drives it: it
presses on the plate with a varying flexion torque while abduction is pushed
back and forth, so actuators slide, stick, and the plate and tangential
friction are live. Each call is timed separately with ``perf_counter_ns``;
median and p99 are printed in µs per call. The step is timed with the kernel that runs
(``plant.PLANT_KERNEL``, compiled when built) and with the Python reference, alternating
call by call over the same trajectory, so both see the same machine.

    PYTHONPATH=. python benchmarks/bench_plant.py [--calls 20000]
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import time

from firmware_emulator.params import load_plant_params
from firmware_emulator.plant import PLANT_KERNEL, PlantState, initial_state, reference_step, step
from firmware_emulator.sensors import NoiseSource, sample
from hil_bench.core.transmission import joint_to_actuator_torque

DT_S = 0.001


def _percentile(sorted_ns: list[int], q: float) -> float:
    return sorted_ns[min(len(sorted_ns) - 1, int(q * len(sorted_ns)))] / 1000.0


def _report(name: str, samples_ns: list[int]) -> None:
    s = sorted(samples_ns)
    print(
        f"{name:>11}: median {statistics.median(s) / 1000.0:6.1f} µs   "
        f"p99 {_percentile(s, 0.99):6.1f} µs   max {s[-1] / 1000.0:8.1f} µs   (n={len(s)})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()

    params = load_plant_params(None)
    sensors = params.sensors
    noise = NoiseSource(1)
    state: PlantState = initial_state(params, (0.0, 20.0))
    # Warm up into contact.
    for _ in range(500):
        state = step(state, joint_to_actuator_torque((0.0, 300.0)), True, DT_S, params)

    step_ns: list[int] = []
    ref_ns: list[int] = []
    sample_ns: list[int] = []
    contact = moving = 0
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for k in range(args.calls):
            t = k * DT_S
            joint_cmd = (
                80.0 * math.sin(2.0 * math.pi * 1.5 * t),
                300.0 + 100.0 * math.sin(2.0 * math.pi * 3.0 * t),
            )
            cmd = joint_to_actuator_torque(joint_cmd)
            if PLANT_KERNEL != "python":
                t0 = clock()
                ref = reference_step(state, cmd, True, DT_S, params)
                ref_ns.append(clock() - t0)
            t0 = clock()
            state = step(state, cmd, True, DT_S, params)
            t1 = clock()
            if PLANT_KERNEL != "python" and ref != state:
                raise SystemExit(f"call {k}: the {PLANT_KERNEL} step left the Python reference")
            n = noise.next_pair(sensors.torque_noise_sigma_nmm)
            sample(state, n, sensors)
            t2 = clock()
            step_ns.append(t1 - t0)
            sample_ns.append(t2 - t1)
            contact += state.contact_nmm > 0.0
            moving += not all(state.actuator_stuck)
    finally:
        gc.enable()

    print(f"plant step with {params.substeps} sub-steps at dt = {DT_S * 1e3:g} ms")
    print(
        f"in contact {100.0 * contact / args.calls:.0f} % of calls, "
        f"an actuator sliding {100.0 * moving / args.calls:.0f} %"
    )
    print(f"plant kernel: {PLANT_KERNEL} (HIL_BENCH_PLANT_KERNEL=python forces the reference)")
    _report(f"step {PLANT_KERNEL}", step_ns)
    if ref_ns:
        _report("step python", ref_ns)
    _report("sample", sample_ns)  # includes the NoiseSource draw, as the DSP pays it


if __name__ == "__main__":
    main()
