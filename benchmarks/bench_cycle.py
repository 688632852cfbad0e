"""Cost of one 1 ms control period, part by part, on this machine (a benchmark, not a test).

    python benchmarks/bench_cycle.py [--cycles N]

Emulator side: plant step (all sub-steps; the kernel that runs, and the Python reference
beside it), sensor sample, command decode, sensor frame encode. Host side: controller
step, command encode + send, sensor receive + decode, trace buffering. Then the whole
lock-step loop of the paper's scenario, emulator included, as simulated seconds per wall
second (report.json's ``timing.loop_realtime_factor``, first cycle to last), in rounds
that alternate: in this process without writers, and as the command ``hil-bench run …
--out`` with the traffic log and the recording on (a fresh interpreter; its whole-run
``realtime_factor`` beside it, which also holds the set-up and the bring-up).
Each part is timed per call with ``perf_counter_ns``; median and p99 in µs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from firmware_emulator import plant, sensors
from firmware_emulator.dsp import Dsp
from firmware_emulator.params import PlantParams
from hil_bench.bus.codec import (
    ActuatorCommand,
    DspControl,
    DspRequest,
    DspState,
    Encoders,
    JointTorques,
    Receiver,
    Sender,
    SensorStatus,
)
from hil_bench.bus.open import InProcessBus
from hil_bench.control import Measurement, Reference
from hil_bench.control import hybrid as controller
from hil_bench.core import transmission
from hil_bench.output.trace import COLUMNS, TraceBuffer
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario, reference_arrays

ROOT = Path(__file__).resolve().parents[1]


def timed(fn, n: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        out[i] = clock() - t0
    return out / 1000.0


def row(name: str, us: np.ndarray) -> str:
    return f"| {name} | {np.median(us):.1f} | {np.percentile(us, 99):.1f} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the whole-loop runs")
    args = ap.parse_args()
    n = args.cycles
    sc = load_scenario(ROOT / "scenarios" / "glass_plate_contact.yaml")
    p = PlantParams()
    rows: list[str] = []
    emu_parts: list[np.ndarray] = []
    host_parts: list[np.ndarray] = []

    # -- emulator side ---------------------------------------------------------------
    state = plant.initial_state(p, (0.0, 25.0))
    holder = {"s": state}
    # Both kernels, same run: plant.step (compiled when built) and the Python reference.
    kernels = {plant.PLANT_KERNEL: plant.step}
    kernels.setdefault("python", plant.reference_step)
    plant_us: dict[str, np.ndarray] = {}
    for kernel, step in kernels.items():
        holder["s"] = state

        def plant_step(i: int, step: Callable[..., plant.PlantState] = step) -> None:
            holder["s"] = step(holder["s"], (-160.0, 160.0), True, 0.001, p)

        plant_us[kernel] = us = timed(plant_step, n)
        ran = " (runs)" if kernel == plant.PLANT_KERNEL else ""
        rows.append(
            row(f"emulator: plant step, {kernel} kernel{ran} ({p.substeps} sub-steps, contact)", us)
        )
    emu_parts.append(plant_us[plant.PLANT_KERNEL])
    noise = sensors.NoiseSource(1)
    chain = {"c": sensors.ChainState()}
    sigma = p.sensors.torque_noise_sigma_nmm
    period_s = 1e-3

    def read(_i: int) -> None:
        _, chain["c"] = sensors.read(
            holder["s"], noise.next_pair(sigma), p.sensors, chain["c"], period_s
        )

    us = timed(read, n)
    rows.append(row("emulator: sensor chain (noise, low-pass, digitise)", us))
    emu_parts.append(us)
    host_tx, dsp_rx = Sender("HOST"), Receiver("FINGER_DSP")
    cmds = [host_tx.encode(ActuatorCommand((float(i % 300), -1.0))) for i in range(n)]
    us = timed(lambda i: dsp_rx.receive(cmds[i]), n)
    rows.append(row("emulator: command check + decode", us))
    emu_parts.append(us)
    dsp_tx = Sender("FINGER_DSP")

    def encode_answers(i: int) -> None:
        dsp_tx.encode(Encoders((1.0, 2.0), i & 0xF))
        dsp_tx.encode(JointTorques((3.0, 4.0), SensorStatus.OK, i & 0xF))

    us = timed(encode_answers, n)
    rows.append(row("emulator: encoder + torque frame encode", us))
    emu_parts.append(us)

    # The same work as one call: the DSP handling a command in lock-step (check + decode,
    # one plant period, sensors, both answers encoded). Not in the sum: a check on it, timed
    # whole, so a VM pause lands in one sample instead of in any of the parts'.
    dsp = Dsp(p, seed=1, initial_joint_deg=(0.0, 25.0))
    now = {"ns": 30_000_000}
    dsp.on_time(now["ns"])
    dsp.on_frame(host_tx.encode(DspControl(DspRequest.ENABLE)), now["ns"])
    pressing = [host_tx.encode(ActuatorCommand((-160.0, 160.0))) for _ in range(n)]

    def dsp_period(i: int) -> None:
        now["ns"] += 1_000_000
        dsp.on_frame(pressing[i], now["ns"])

    us = timed(dsp_period, n)
    if dsp.state is not DspState.ENABLED or not dsp.plant_state.in_contact:
        raise SystemExit(f"the DSP period benchmark left contact or ENABLED: {dsp.state}")
    rows.append(row("emulator: one whole DSP period (Dsp.on_frame of a command), timed whole", us))

    # -- host side ---------------------------------------------------------------------
    params = sc.controller
    _, pos, vel = reference_arrays(sc, n)
    meas = Measurement((0.0, 20.0), (0.0, 40.0))
    cs = {"s": controller.initial_state(params, meas)}

    def ctrl(i: int) -> None:
        ref = Reference(i * 1e-3, (pos[i, 0], pos[i, 1]), (vel[i, 0], vel[i, 1]))
        cs["s"], _, _ = controller.step(cs["s"], meas, ref, 1e-3, params)

    us = timed(ctrl, n)
    rows.append(row("host: controller step", us))
    host_parts.append(us)
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    # the bus the lock-step loop opens for ``virtual`` (python-can's virtual bus, cheaper
    # copies: ``hil_bench.bus.open.InProcessBus``)
    with InProcessBus(channel=channel) as a, InProcessBus(channel=channel) as b:
        tx = Sender("HOST")
        us = timed(lambda i: a.send(tx.encode(ActuatorCommand((1.0, 2.0)))), n)
        rows.append(row("host: command encode + send (the in-process virtual bus)", us))
        host_parts.append(us)
        while b.recv(0.0) is not None:
            pass
        dtx = Sender("FINGER_DSP")
        for i in range(n):
            b.send(dtx.encode(Encoders((1.0, 2.0), i & 0xF)))
            b.send(dtx.encode(JointTorques((3.0, 4.0), SensorStatus.OK, i & 0xF)))
        hrx = Receiver("HOST")

        def recv_two(i: int) -> None:
            for _ in range(2):
                msg = a.recv(0.0)
                assert msg is not None
                f = hrx.receive(msg).frame
                if isinstance(f, Encoders):
                    transmission.actuator_to_joint_angle(f.actuator_deg)

        us = timed(recv_two, n)
        rows.append(row("host: receive + decode both sensor frames", us))
        host_parts.append(us)
    buf = TraceBuffer(n)
    values = tuple(float(x) for x in range(len(COLUMNS)))

    def trace(i: int) -> None:
        buf.data[i] = values
        buf.rows = i + 1

    us = timed(trace, n)
    rows.append(row("host: trace buffering (one row)", us))
    host_parts.append(us)

    emu_sum = np.sum(emu_parts, axis=0)
    host_sum = np.sum(host_parts, axis=0)
    rows.append(row(f"**emulator per period (sum of its parts), {plant.PLANT_KERNEL}**", emu_sum))
    if plant.PLANT_KERNEL != "python":
        ref_sum = emu_sum - plant_us[plant.PLANT_KERNEL] + plant_us["python"]
        rows.append(row("emulator per period with the python plant (reference)", ref_sum))
    rows.append(row("**host per cycle (sum of its parts)**", host_sum))

    # -- the whole loop ------------------------------------------------------------------
    bare: list[float] = []
    with_writers: list[tuple[float, float]] = []
    loads: list[float] = []
    for _ in range(args.rounds):
        r = run_scenario(sc, RunOptions(recording=False, handle_sigint=False))
        bare.append(r.report.timing.loop_realtime_factor or 0.0)
        loop = r.report.timing.loop_us
        with_writers.append(command_factors())
        loads.append(os.getloadavg()[0])

    assert loop is not None, "a lock-step run with cycles has loop statistics"
    print(
        f"machine: {platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}, {n} calls per part, plant kernel {plant.PLANT_KERNEL}"
    )
    print("| part | median µs | p99 µs |\n|---|---|---|")
    print("\n".join(rows))
    print(
        f"\nlock-step loop, glass_plate_contact (3 s, emulator included), {args.rounds} rounds, "
        f"load average {min(loads):.1f}–{max(loads):.1f}:\n"
        "| loop | loop × real time | whole run × real time |\n|---|---|---|\n"
        f"| no writers (this process) | {_xs(bare)} | |\n"
        f"| `hil-bench run --out`: traffic log + recording | {_xs(f for f, _ in with_writers)} "
        f"| {_xs(w for _, w in with_writers)} |\n"
        f"no writers: host loop per cycle median {loop.p50:.0f} µs, p99 {loop.p99:.0f} µs"
    )


def _xs(factors: Iterable[float]) -> str:
    return ", ".join(f"{f:.1f}x" for f in factors)


def command_factors() -> tuple[float, float]:
    """The main-job command with both writers: (the loop's factor, the whole run's)."""
    with tempfile.TemporaryDirectory() as out:
        scenario = ROOT / "scenarios" / "glass_plate_contact.yaml"
        subprocess.run(
            [sys.executable, "-m", "hil_bench", "run", str(scenario), "-q", "--out", out],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        (report,) = Path(out).glob("*/report.json")
        timing = json.loads(report.read_text())["timing"]
        return timing["loop_realtime_factor"], timing["realtime_factor"]


if __name__ == "__main__":
    main()
