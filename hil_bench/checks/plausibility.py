"""Host-side plausibility checks on every measurement, and the names of all detections.

A real bench does not trust a frame because its CRC is right. Before a
measurement reaches the controller the runner asks ``Monitor.check``; a
measurement that fails is not used: the controller keeps the last valid one,
for at most ``host.max_missing_cycles`` cycles, after which the host stops
safely (``hil_bench.run.runner``). Each failed check is a named detection, an
event in the report and the recording.

The checks, and why they are physical rather than tuned to a scenario:

- ``encoder_jump``: an actuator encoder moved further than the joint can move
  in the time since the last valid reading. The reading is predicted from the
  last two valid ones (constant velocity); the tolerance is what the largest
  possible acceleration adds, ``a_max · (n·dt)²``, plus three encoder quanta.
  ``max_accel_deg_s2`` defaults to 100 000 deg/s² at the actuator: the motors
  alone give 1500 N·mm / 0.056 N·mm·s²/deg ≈ 27 000 deg/s² per joint
  (≈54 000 at an actuator, A sums two joints), and the hardest bounce in the
  shipped scenarios (``low_damping_plate``) shows 30 000.
- ``encoder_frozen``: in free space an actuator encoder has not changed by a
  single count for ``frozen_cycles`` cycles while its reference moved by more
  than ``frozen_min_motion_deg``. (The position loop cannot leave a moving
  reference that far behind without the joint moving at all.)
- ``torque_out_of_range``: a torque reading at or beyond ``torque_limit_nmm``
  (above the DSP's 1400 N·mm over-torque trip, below the 1500 N·mm full scale)
  or flagged saturated by the sensor.
- ``torque_stuck``: the same torque reading, to the last LSB, for
  ``stuck_cycles`` cycles. A working strain-gauge sensor always shows a few
  LSB of noise (σ ≈ 1 N·mm, LSB 0.25 N·mm: two equal readings in a row have a
  chance of ≈0.1, 25 in a row ≈1e-25). Set ``stuck_cycles: 0`` for a sensor
  without noise.
- ``torque_implausible``: in free space (the controller has not seen a
  contact yet) an external torque beyond ``free_space_torque_nmm`` that pulls
  the joint *along* its commanded motion. A surface can only push back
  against a finger moving into it; nothing in free space pulls it forward.
  The limit (60 N·mm) is twice the switching threshold and 2.6× the largest
  free-space external torque seen in the shipped scenarios (23 N·mm, in
  ``free_space_tracking``'s reversals). An offset in the contact direction is
  indistinguishable from a contact and is *not* caught here (see the README's
  fault matrix).

The E2E detections (``e2e_*``, ``unknown_id``, ``bad_frame``,
``stale_measurement``) come from ``hil_bench.bus.codec.Receiver``'s
classification of every frame; ``dsp.<fault>`` from the DSP's status frames;
``dsp_not_enabled`` from a DSP that left ENABLED without being asked;
``contact_loss`` from the controller.
"""

from __future__ import annotations

from hil_bench.bus.codec import SensorStatus
from hil_bench.control import Measurement, Phase, Reference
from hil_bench.scenario.plausibility import DETECTION_NAMES, DetectionName, PlausibilityParams

__all__ = ["DETECTION_NAMES", "DetectionName", "Monitor", "PlausibilityParams"]

#: The saturation bits as a plain int: ``&`` on an ``IntFlag`` builds a flag in Python
#: (≈1 µs a cycle for two of them); on ints it is one C operation.
_SATURATED = int(SensorStatus.SENSOR1_SATURATED | SensorStatus.SENSOR2_SATURATED)

#: ``Phase.FREE`` as a module constant: an ``Enum.MEMBER`` lookup is a descriptor call.
_FREE = Phase.FREE

Pair = tuple[float, float]

Finding = tuple[str, str]  # (detection name, detail)


class Monitor:
    """Plausibility of one stream of measurements; the runner keeps one per run.

    ``check`` looks at a candidate and returns the findings (empty: plausible);
    ``accept`` records a measurement the controller will use; ``observe`` gives
    the controller's phase and reference of the cycle the next measurement
    answers. Checks run only once ``armed`` (in the control loop).
    """

    def __init__(self, params: PlausibilityParams, period_s: float) -> None:
        self.p = params
        self.dt = period_s
        self.armed = False
        self.enc_res_deg = 0.001
        self._last: tuple[Pair, int] | None = None  # last valid actuator angles, cycle
        self._prev: tuple[Pair, int] | None = None
        self._phase = Phase.FREE
        self._ref_vel: Pair = (0.0, 0.0)
        # raw-stream trackers (every reading, valid or not)
        self._same_torque = [0, 0]
        self._last_torque: list[float | None] = [None, None]
        self._same_enc = [0, 0]
        self._last_enc: list[float | None] = [None, None]
        self._ref_act_hist: list[Pair] = []
        self.counts: dict[str, int] = {}

    def observe(self, phase: Phase, ref: Reference) -> None:
        self._phase = phase
        self._ref_vel = ref.velocity_deg_s
        if self.p.frozen_cycles:
            q1, q2 = ref.position_deg
            hist = self._ref_act_hist
            hist.append((q1 - q2, q1 + q2))
            if len(hist) > self.p.frozen_cycles + 1:
                del hist[0]

    def accept(self, actuator_deg: Pair, cycle: int) -> None:
        if self._last is not None and self._last[1] != cycle:
            self._prev = self._last
        self._last = (actuator_deg, cycle)

    def check(
        self,
        meas: Measurement,
        actuator_deg: Pair,
        status: SensorStatus,
        cycle: int,
        gravity_nmm: float,
    ) -> list[Finding]:
        p = self.p
        out: list[Finding] = []
        self._track(meas, actuator_deg)
        if not (p.enabled and self.armed):
            return out
        # torque range and sensor status
        t1, t2 = meas.joint_torque_nmm
        sat = int(status) & _SATURATED
        if sat or abs(t1) >= p.torque_limit_nmm or abs(t2) >= p.torque_limit_nmm:
            out.append(("torque_out_of_range", f"torques ({t1:.1f}, {t2:.1f}) N·mm"))
        stuck = p.stuck_cycles
        if stuck and (self._same_torque[0] >= stuck or self._same_torque[1] >= stuck):
            for j in (0, 1):
                if self._same_torque[j] >= stuck:
                    out.append(
                        (
                            "torque_stuck",
                            f"joint {j + 1} torque {meas.joint_torque_nmm[j]:.2f} N·mm "
                            f"for {self._same_torque[j]} cycles",
                        )
                    )
        # encoder jump against the prediction from the last valid readings
        last = self._last
        if last is not None:
            (l1, l2), lc = last
            n = max(cycle - lc, 1)
            v1 = v2 = 0.0
            prev = self._prev
            if prev is not None:
                (p1, p2), pc = prev
                gap = max(lc - pc, 1)
                v1, v2 = (l1 - p1) / gap, (l2 - p2) / gap
            tol = p.max_accel_deg_s2 * (n * self.dt) ** 2 + 3 * self.enc_res_deg
            e1, e2 = actuator_deg
            d1 = e1 - (l1 + v1 * n)
            d2 = e2 - (l2 + v2 * n)
            if abs(d1) > tol or abs(d2) > tol:
                out.append(
                    (
                        "encoder_jump",
                        f"actuator encoders off the prediction by ({d1:+.3f}, {d2:+.3f}) deg "
                        f"after {n} cycle(s); at most {tol:.3f} is possible",
                    )
                )
        free = self._phase is _FREE
        frozen = p.frozen_cycles
        same_enc = self._same_enc
        if free and frozen and (same_enc[0] >= frozen or same_enc[1] >= frozen):
            hist = self._ref_act_hist
            if len(hist) > frozen:
                for j in (0, 1):
                    moved = abs(hist[-1][j] - hist[0][j])
                    if same_enc[j] >= frozen and moved > p.frozen_min_motion_deg:
                        out.append(
                            (
                                "encoder_frozen",
                                f"actuator {j + 1} encoder unchanged for {self._same_enc[j]} "
                                f"cycles while its reference moved {moved:.2f} deg",
                            )
                        )
        if free:
            text = (t1, t2 - gravity_nmm)
            for j in (0, 1):
                v = self._ref_vel[j]
                if abs(v) < p.min_speed_deg_s:
                    continue
                # along the motion: the same sign as a surface pushing back would have, negated
                if text[j] * v < 0 and abs(text[j]) > p.free_space_torque_nmm:
                    out.append(
                        (
                            "torque_implausible",
                            f"joint {j + 1}: {text[j]:+.1f} N·mm external torque along a "
                            f"{v:+.1f} deg/s motion in free space",
                        )
                    )
        if out:  # most cycles find nothing
            for name, _ in out:
                self.counts[name] = self.counts.get(name, 0) + 1
        return out

    def _track(self, meas: Measurement, actuator_deg: Pair) -> None:
        """Run lengths of unchanged readings; written out for both channels (every cycle)."""
        t1, t2 = meas.joint_torque_nmm
        same, last = self._same_torque, self._last_torque
        if t1 == last[0]:
            same[0] += 1
        else:
            same[0], last[0] = 1, t1
        if t2 == last[1]:
            same[1] += 1
        else:
            same[1], last[1] = 1, t2
        e1, e2 = actuator_deg
        half_count = 0.5 * self.enc_res_deg
        same, prev = self._same_enc, self._last_enc
        p1, p2 = prev
        if p1 is not None and abs(e1 - p1) < half_count:
            same[0] += 1
        else:
            same[0], prev[0] = 1, e1
        if p2 is not None and abs(e2 - p2) < half_count:
            same[1] += 1
        else:
            same[1], prev[1] = 1, e2


__all__ = ["DETECTION_NAMES", "DetectionName", "Monitor", "PlausibilityParams"]
