"""Sensor, firmware and plant faults inside the emulated DSP, on a schedule.

``EmulatorFaults`` attaches to a ``Dsp`` through its two hooks and nothing
else: ``sensor_hook`` (every sensor sample, before it is encoded) and
``time_hook`` (called first in every ``on_time``, its frames are sent). The
firmware therefore behaves as it would with a faulty sensor or a reset: the
host sees only what comes over the bus.

Times are relative to ``arm(t0_ns)``, the first cycle of the host's control
loop, so ``at_cycle: 500`` is the sample answering the 500th command in
lock-step. Nothing happens before ``arm``. Faults with a ``duration_s`` are
undone at their end (sensor faults stop, the watchdog and the plant
parameters are restored); a restored plate that the finger has meanwhile
passed pushes it back hard, as a real one would.

Noise is drawn from a generator seeded from the scenario seed and the fault's
index, so a run stays bit-for-bit repeatable.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field

import can

from firmware_emulator import fault_kinds as kinds
from firmware_emulator.dsp import Dsp
from firmware_emulator.sensors import SensorSample, output_noise_sigma_nmm
from hil_bench.bus.frames import FAULT_NAMES
from hil_bench.core.scheduled import ScheduledFault

Pair = tuple[float, float]
_BIT_BY_NAME = {name: bit for bit, name in FAULT_NAMES.items()}


def _channels(sel: int | str) -> tuple[bool, bool]:
    return (sel in (1, "both"), sel in (2, "both"))


@dataclass
class Applied:
    """What happened to one scheduled fault (for the report)."""

    index: int
    kind: str
    applied_ns: int | None = None  # relative to arm()
    reverted_ns: int | None = None
    samples: int = 0  # sensor samples altered
    detail: str = ""


@dataclass
class _Item:
    index: int
    spec: ScheduledFault
    start_ns: int
    end_ns: int | None
    record: Applied
    state: dict[str, object] = field(default_factory=dict)
    rng: random.Random | None = None


def _ends_now(item: _Item, rel_ns: int) -> bool:
    """Applied, not yet over in the report, and its ``duration_s`` has run out at ``rel_ns``."""
    rec = item.record
    return (
        rec.applied_ns is not None
        and rec.reverted_ns is None
        and item.end_ns is not None
        and rel_ns >= item.end_ns
    )


class EmulatorFaults:
    """Schedule of emulator-side faults for one ``Dsp``; installs itself on its hooks."""

    def __init__(
        self,
        dsp: Dsp,
        faults: Sequence[tuple[int, ScheduledFault]],
        period_us: int,
        seed: int = 0,
    ) -> None:
        self.dsp = dsp
        self.t0_ns: int | None = None
        self._sensor: list[_Item] = []
        self._timed: list[_Item] = []
        for index, spec in faults:
            item = _Item(
                index,
                spec,
                spec.start_ns(period_us),
                spec.end_ns(period_us),
                Applied(index, spec.kind_name()),
            )
            if isinstance(spec, kinds.TorqueNoise):
                item.rng = random.Random(seed * 1_000_003 + index)
            if not isinstance(spec, kinds.EMULATOR_FAULT_TYPES):
                raise TypeError(f"{spec.kind_name()} is not an emulator fault")
            (self._sensor if spec.target == "sensor" else self._timed).append(item)
        self.records = [i.record for i in sorted(self._sensor + self._timed, key=lambda i: i.index)]
        if self._sensor:
            dsp.sensor_hook = self._on_sample
        if self._timed:
            dsp.time_hook = self._on_time

    def arm(self, t0_ns: int) -> None:
        """Start the schedule: ``t0_ns`` (the DSP's clock) is time zero of every fault."""
        self.t0_ns = t0_ns

    # -- firmware and plant --------------------------------------------------------------
    def _on_time(self, now_ns: int) -> list[can.Message]:
        t0 = self.t0_ns
        if t0 is None:
            return []
        rel = now_ns - t0
        out: list[can.Message] = []
        for item in self._timed:
            rec = item.record
            if rec.applied_ns is None and rel >= item.start_ns:
                rec.applied_ns = rel
                out += self._apply(item, now_ns)
            elif _ends_now(item, rel):
                rec.reverted_ns = rel
                self._revert(item)
        return out

    def _apply(self, item: _Item, now_ns: int) -> list[can.Message]:
        dsp, spec, rec = self.dsp, item.spec, item.record
        if isinstance(spec, kinds.DspReset):
            rec.detail = f"DSP reset from {dsp.state.name}"
            return dsp.reset(now_ns)
        if isinstance(spec, kinds.SpuriousFault):
            rec.detail = f"fault bit {spec.fault}"
            return dsp.inject_fault(_BIT_BY_NAME[spec.fault], now_ns, "injected: spurious fault")
        if isinstance(spec, kinds.WatchdogShortened):
            item.state["watchdog_ms"] = dsp.config.watchdog_ms
            dsp.config = dsp.config.model_copy(update={"watchdog_ms": spec.watchdog_ms})
            rec.detail = f"watchdog {item.state['watchdog_ms']:g} -> {spec.watchdog_ms:g} ms"
            return []
        pp = dsp.plant_params
        if isinstance(spec, kinds.PlateMove | kinds.PlateRemove):
            item.state["plate"] = pp.plate
            if isinstance(spec, kinds.PlateRemove):
                plate = pp.plate.model_copy(update={"enabled": False})
                rec.detail = "plate removed"
            else:
                to = (
                    spec.to_flexion_deg
                    if spec.to_flexion_deg is not None
                    else pp.plate.flexion_deg + (spec.by_deg or 0.0)
                )
                plate = pp.plate.model_copy(update={"flexion_deg": to})
                rec.detail = f"plate {pp.plate.flexion_deg:g} -> {to:g} deg"
            dsp.plant_params = pp.model_copy(update={"plate": plate})
            return []
        if isinstance(spec, kinds.FrictionChange):
            f = spec.factor
            update: dict[str, object] = {}
            for name, on in zip(("actuator1", "actuator2"), _channels(spec.actuator), strict=True):
                if not on:
                    continue
                act = getattr(pp, name)
                item.state[name] = act
                update[name] = act.model_copy(
                    update={
                        "static_friction_nmm": act.static_friction_nmm * f,
                        "coulomb_friction_nmm": act.coulomb_friction_nmm * f,
                        "viscous_nmm_per_deg_s": act.viscous_nmm_per_deg_s * f,
                    }
                )
            dsp.plant_params = pp.model_copy(update=update)
            rec.detail = f"friction x{f:g} on actuator {spec.actuator}"
            return []
        raise AssertionError(spec)  # pragma: no cover - the constructor sorted the kinds

    def _revert(self, item: _Item) -> None:
        dsp, spec = self.dsp, item.spec
        if isinstance(spec, kinds.WatchdogShortened):
            dsp.config = dsp.config.model_copy(update={"watchdog_ms": item.state["watchdog_ms"]})
        elif isinstance(spec, kinds.PlateMove | kinds.PlateRemove):
            dsp.plant_params = dsp.plant_params.model_copy(update={"plate": item.state["plate"]})
        elif isinstance(spec, kinds.FrictionChange):
            update = {k: v for k, v in item.state.items() if k.startswith("actuator")}
            dsp.plant_params = dsp.plant_params.model_copy(update=update)

    # -- sensors ---------------------------------------------------------------------------
    def _on_sample(self, sample: SensorSample, plant_ns: int) -> SensorSample:
        t0 = self.t0_ns
        if t0 is None:
            return sample
        rel = plant_ns - t0
        for item in self._sensor:
            if rel < item.start_ns or (item.end_ns is not None and rel >= item.end_ns):
                continue
            rec = item.record
            if rec.applied_ns is None:
                rec.applied_ns = rel
            rec.samples += 1
            sample = self._alter(item, sample)
        for item in self._sensor:  # note the end of sensor faults for the report
            if _ends_now(item, rel):
                item.record.reverted_ns = rel
        return sample

    def _alter(self, item: _Item, s: SensorSample) -> SensorSample:
        spec = item.spec
        sp = self.dsp.plant_params.sensors
        if isinstance(spec, kinds.EncoderGlitch | kinds.EncoderFrozen):
            c1, c2 = _channels(spec.actuator)
            e1, e2 = s.actuator_deg
            if isinstance(spec, kinds.EncoderGlitch):
                d = spec.counts * sp.encoder_resolution_deg
                item.record.detail = f"{spec.counts:+d} counts ({d:+g} deg)"
                return SensorSample(
                    (e1 + d if c1 else e1, e2 + d if c2 else e2), s.joint_torque_nmm, s.saturated
                )
            frozen = item.state.setdefault("frozen", (e1, e2))
            assert isinstance(frozen, tuple)
            item.record.detail = f"frozen at ({frozen[0]:.3f}, {frozen[1]:.3f}) deg"
            return SensorSample(
                (frozen[0] if c1 else e1, frozen[1] if c2 else e2), s.joint_torque_nmm, s.saturated
            )
        assert isinstance(
            spec, kinds.TorqueStuck | kinds.TorqueSaturated | kinds.TorqueOffset | kinds.TorqueNoise
        )
        j1, j2 = _channels(spec.joint)
        t = list(s.joint_torque_nmm)
        sat = list(s.saturated)
        rng = sp.torque_range_nmm
        if isinstance(spec, kinds.TorqueStuck):
            held = item.state.setdefault(
                "stuck",
                (spec.value_nmm, spec.value_nmm)
                if spec.value_nmm is not None
                else s.joint_torque_nmm,
            )
            assert isinstance(held, tuple)
            item.record.detail = f"stuck at ({held[0]:.2f}, {held[1]:.2f}) N·mm"
            for j, on in enumerate((j1, j2)):
                if on:
                    t[j] = float(held[j])
        elif isinstance(spec, kinds.TorqueSaturated):
            value = rng if spec.sign == "positive" else -rng
            item.record.detail = f"saturated at {value:+g} N·mm"
            for j, on in enumerate((j1, j2)):
                if on:
                    t[j], sat[j] = value, True
        elif isinstance(spec, kinds.TorqueOffset | kinds.TorqueNoise):
            lsb = sp.torque_lsb_nmm
            for j, on in enumerate((j1, j2)):
                if not on:
                    continue
                if isinstance(spec, kinds.TorqueOffset):
                    v = t[j] + spec.offset_nmm
                    item.record.detail = f"offset {spec.offset_nmm:+g} N·mm"
                else:
                    assert item.rng is not None
                    # "×factor" of the noise the host sees, i.e. after the chain's low-pass.
                    sigma = output_noise_sigma_nmm(sp, self.dsp.config.period_us * 1e-6)
                    extra = sigma * math.sqrt(spec.factor**2 - 1.0)
                    v = t[j] + item.rng.gauss(0.0, extra)
                    item.record.detail = f"noise sigma x{spec.factor:g}"
                v = math.floor(v / lsb + 0.5) * lsb
                if v >= rng or v <= -rng:
                    v, sat[j] = (rng if v > 0 else -rng), True
                t[j] = v
        return SensorSample(s.actuator_deg, (t[0], t[1]), (sat[0], sat[1]))


__all__ = ["Applied", "EmulatorFaults"]
