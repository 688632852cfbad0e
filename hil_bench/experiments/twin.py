"""The twin: recorded actuator commands replayed open-loop into the emulator.

This is the sim-vs-real diff a user runs after every firmware or mechanical
change: ``predict`` feeds the commands of a recorded run, cycle by cycle, to
an emulated DSP (the same ``firmware_emulator.dsp.Dsp`` a bench run talks to,
spoken to in CAN frames of the contract), and ``compare`` sets what its
sensors answer against what the real sensors answered.

Open loop means the twin's state is never corrected by the recording, so
every modelling error accumulates; that is what makes the diff a test of the
model and not of the controller. Each gap-free segment of the log starts from
the recorded encoder angles at rest. The twin's torque sensors are noise-free
(their noise sigma is set to zero, offsets and quantisation are kept): the
prediction is the model's expectation, and the recording's noise shows up in
the error as a floor of about sigma / range.

What is scored is the model, not the recording's noise realisation. The twin's torques are
noise-free, so the raw mean-square error of a torque is the model's plus the recorded sensor
noise's variance (independent of the prediction, which is fixed by the replayed commands);
``model_rmse = sqrt(max(rmse² - noise_sd², 0))`` with ``noise_sd`` the chain's output noise
of the plant the twin ran (``sensors.output_noise_sigma_nmm``: the identified one). Angles
come from the encoders, whose quantisation the twin shares: their ``noise_sd`` is 0.

NRMSE is ``model_rmse`` divided by the run's scale of that quantity: the largest recorded
range (max - min) of the two joints' angles, or of their torques. A joint the run holds still
(abduction in a contact run) has a range of noise and friction creep, so dividing by its own
range makes a good prediction's score arbitrary; the moving joint's range is the yardstick for
both. The report also gives each signal's own range, the raw RMSE, and ``model_rmse`` divided
by the own range. A scale below the signal's ``SIGNALS`` floor is replaced by the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from firmware_emulator import plant as plant_mod
from firmware_emulator import sensors
from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.params import PlantParams, load_plant_params, load_plant_params_file
from hil_bench.bus import codec
from hil_bench.bus.logdata import CycleData
from hil_bench.core import transmission

F64 = npt.NDArray[np.float64]

#: Signals compared, with their unit and the smallest scale NRMSE is normalised by.
SIGNALS: dict[str, tuple[str, float]] = {
    "joint1_deg": ("deg", 0.1),
    "joint2_deg": ("deg", 0.1),
    "joint1_torque_nmm": ("N·mm", 10.0),
    "joint2_torque_nmm": ("N·mm", 10.0),
}


class TwinError(Exception):
    """The twin cannot run (e.g. the emulated DSP does not enable)."""


@dataclass
class Prediction:
    """Per cycle, like ``CycleData``: the twin's encoders and torque sensors."""

    actuator_deg: F64
    joint_torque_nmm: F64


def merge_plant(base: PlantParams, overrides: dict[str, Any]) -> PlantParams:
    """``base`` with a (partial, nested) mapping of plant parameters laid over it."""

    def merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
        out = dict(a)
        for k, v in b.items():
            out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        return out

    return load_plant_params(merge(base.model_dump(), overrides))


def read_plant_file(path: Path) -> dict[str, Any]:
    """A plant YAML's mapping, validated on its own first (so errors name the file's keys)."""
    load_plant_params_file(path)  # raises PlantParamsError with file: key: message
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    return data if isinstance(data, dict) else {}


def link_at_rest(plant: PlantParams, actuator_deg: tuple[float, float]) -> tuple[float, float]:
    """The link angles at rest whose motor side the encoders read as ``actuator_deg``.

    With a compliant transmission the encoders see the link plus the static deflection
    (gravity / stiffness); two fixed-point steps through the plant's own rest state remove it.
    """
    target = transmission.actuator_to_joint_angle(actuator_deg)
    q = target
    for _ in range(3):
        rest = plant_mod.initial_state(plant, q)
        seen = transmission.actuator_to_joint_angle(rest.actuator_deg)
        q = (q[0] + target[0] - seen[0], q[1] + target[1] - seen[1])
    return q


def _boot(
    dsp: Dsp, host: codec.Sender, rx: codec.Receiver, period_ns: int, unpowered: int = 0
) -> int:
    """Bring the emulated DSP to ENABLED as the recorded bench did; returns the DSP time.

    ``unpowered`` commands go first while READY (they step the plant with the motors off,
    like the priming command of a bench's start-up).
    """
    now = 0
    state: codec.DspState | None = None
    for _ in range(10_000):
        now += period_ns
        for m in dsp.on_time(now):
            r = rx.receive(m)
            if isinstance(r.frame, codec.DspStatus):
                state = r.frame.state
        if state is codec.DspState.READY:
            break
    else:
        raise TwinError("the emulated DSP never became READY")
    for _ in range(unpowered):
        now += period_ns
        for m in dsp.on_frame(host.encode(codec.ActuatorCommand((0.0, 0.0))), now):
            rx.receive(m)
    for m in dsp.on_frame(host.encode(codec.DspControl(codec.DspRequest.ENABLE)), now):
        rx.receive(m)
    if not dsp.enabled:
        raise TwinError("the emulated DSP did not enable")
    return now


def predict(data: CycleData, plant: PlantParams, dsp_config: DspConfig | None = None) -> Prediction:
    """Replay ``data``'s commands open-loop, one segment at a time; see the module docstring."""
    quiet = plant.model_copy(
        update={"sensors": plant.sensors.model_copy(update={"torque_noise_sigma_nmm": 0.0})}
    )
    period_us = round(data.period_s * 1e6)
    config = (dsp_config or DspConfig()).model_copy(update={"period_us": period_us})
    period_ns = period_us * 1000
    enc = np.full((data.cycles, 2), np.nan)
    trq = np.full((data.cycles, 2), np.nan)
    for n, seg in enumerate(data.segments):
        start_joint = link_at_rest(quiet, data.start_actuator_deg[n])
        dsp = Dsp(quiet, config, seed=0, mode="lockstep", initial_joint_deg=start_joint)
        host = codec.Sender("HOST")
        rx = codec.Receiver("HOST", max_counter_gap=15)
        now = _boot(dsp, host, rx, period_ns, data.unpowered_steps[n])
        for k in range(seg.start, seg.stop):
            now += period_ns
            u = data.command_nmm[k]
            cmd = host.encode(codec.ActuatorCommand((float(u[0]), float(u[1]))))
            for m in dsp.on_frame(cmd, now):
                r = rx.receive(m)
                if r.check is not codec.Check.OK:
                    continue
                if isinstance(r.frame, codec.Encoders):
                    enc[k] = r.frame.actuator_deg
                elif isinstance(r.frame, codec.JointTorques):
                    trq[k] = r.frame.torque_nmm
            if not dsp.enabled:  # a limit tripped in the twin: the rest of the segment is unknown
                break
    return Prediction(enc, trq)


def joint_signals(actuator_deg: F64, joint_torque_nmm: F64) -> dict[str, F64]:
    """The compared signals: joint angles from the motor-side encoders, link torques."""
    q = (transmission.A_INV @ actuator_deg.T).T
    return {
        "joint1_deg": q[:, 0],
        "joint2_deg": q[:, 1],
        "joint1_torque_nmm": joint_torque_nmm[:, 0],
        "joint2_torque_nmm": joint_torque_nmm[:, 1],
    }


@dataclass
class SignalFit:
    unit: str
    #: ``model_rmse / scale``: what the twin is judged by (module docstring).
    nrmse: float
    max_error: float
    rmse: float
    #: The recording's sensor noise (standard deviation) taken out of ``rmse``.
    noise_sd: float
    model_rmse: float
    #: The run's range of this quantity (largest over both joints), floored.
    scale: float
    range: float
    #: ``model_rmse`` by this signal's own range (ill-posed for a joint held still; shown).
    nrmse_own_range: float
    range_floored: bool
    compared: int


@dataclass
class TwinReport:
    source: list[str]
    cycles: int
    compared: int
    signals: dict[str, SignalFit] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "cycles": self.cycles,
            "compared": self.compared,
            "signals": {k: vars(v) for k, v in self.signals.items()},
        }


def recorded_noise_sd_nmm(plant: PlantParams, period_s: float) -> float:
    """The torque sensors' noise as the host sees it, for the plant the twin ran."""
    return sensors.output_noise_sigma_nmm(plant.sensors, period_s)


def compare(data: CycleData, pred: Prediction, noise_sd_nmm: float = 0.0) -> TwinReport:
    """NRMSE and maximum error per signal over the cycles the twin predicted.

    ``noise_sd_nmm`` is the recorded torque sensors' noise (``recorded_noise_sd_nmm``);
    0 scores the raw error.
    """
    rec = joint_signals(data.actuator_deg, data.joint_torque_nmm)
    sim = joint_signals(pred.actuator_deg, pred.joint_torque_nmm)
    ok = np.isfinite(pred.actuator_deg).all(axis=1) & np.isfinite(pred.joint_torque_nmm).all(axis=1)
    report = TwinReport(data.source, data.cycles, int(ok.sum()))
    if not ok.any():
        return report
    ranges = {name: float(np.ptp(rec[name][ok])) for name in SIGNALS}
    for name, (unit, min_range) in SIGNALS.items():
        r, s = rec[name][ok], sim[name][ok]
        err = s - r
        rng = ranges[name]
        scale = max(v for k, v in ranges.items() if SIGNALS[k][0] == unit)
        rmse = float(np.sqrt(np.mean(err**2)))
        noise = noise_sd_nmm if unit == "N·mm" else 0.0
        model_rmse = math.sqrt(max(rmse**2 - noise**2, 0.0))
        report.signals[name] = SignalFit(
            unit,
            round(model_rmse / max(scale, min_range), 6),
            round(float(np.max(np.abs(err))), 6),
            round(rmse, 6),
            round(noise, 6),
            round(model_rmse, 6),
            round(max(scale, min_range), 6),
            round(rng, 6),
            round(model_rmse / max(rng, min_range), 6),
            scale < min_range,
            int(r.size),
        )
    return report
