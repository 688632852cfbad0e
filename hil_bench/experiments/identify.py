"""Identify the emulator's plant parameters from recorded bus traffic.

Input is what a run leaves on the bus (``hil_bench.bus.logdata``): per 1 ms
cycle the actuator commands ``u``, the motor-side encoders ``theta_a`` and the
link-side joint torque sensors ``T``. The model is the emulator's
(``firmware_emulator.plant``): per actuator, delivered torque ``g·lag(u)``
against rotor inertia, dry (Coulomb + Stribeck + load-dependent) and viscous
friction, and the transmission torque; per joint a series spring from the
motor side ``p = A^-1 theta_a`` to the link, whose torque the sensors read
(low-passed, offset, delayed by a number of cycles).

The data is closed-loop, so every estimator is chosen to be unbiased by the
feedback:
- *Sensor chain, offsets, gravity* come from rest windows (both encoders
  still): the torque there is gravity + offset + filtered noise, and nothing
  the controller does at rest correlates with that noise.
- *Friction, torque gain, rotor inertia* come from free-space motion, where
  the position controller reads only the encoders: the commands and every
  encoder-derived regressor are independent of the torque sensors' noise,
  which enters only the dependent variable, so ordinary least squares is
  unbiased. The sensors' low-pass is applied to the regressors (not inverted
  on the data), so no noise is amplified.
- *Link inertia and compliance*: the same free-space data, link side, with the
  transmission's damper in the deflection; the compliance is shown, not written
  (without a link-side encoder the bus pins it down only weakly).
- *Static friction*: breakaways from rest (``scenarios/identification_stribeck.yaml``
  ramps each actuator from rest at slow constant speeds, both ways): delivered torque
  minus the held transmission torque at the last still sample, regressed on the torque
  rate to the 2/3 so that the encoder's creep bias is extrapolated away.
- *The Stribeck velocity*: the friction-velocity curve of steady sliding (the same
  scenario's constant-speed ramps), profiled; written only where the actuator slides
  steadily below its Stribeck velocity, which a strong Stribeck drop under the position
  loop does not allow (stick-slip).
- *The plate*: its position and the series stiffness of plate and transmission from
  the ramp and hold (the link angle between the two springs is not on the bus). In
  contact the torque loop closes on the torque sensor, so its noise reaches the
  encoders; this uses instrumental variables (the regressors delayed beyond the
  noise's correlation time). The split, the plate's stiffness and damping apart from
  flexion's transmission stiffness, comes from the contact's dynamics under a
  time-varying torque target (the contact scenario's chirp): an output-error fit of
  the link between the two spring-dampers, driven by the measured motor-side angle,
  so the sensor noise enters only the output.
- *The delay*: the integer number of cycles that best aligns commands and
  answers in the friction regression (a grid search).

Each estimate carries a 95 % confidence interval from its regression's
covariance, widened for the residuals' autocorrelation (the effective number
of independent samples). A parameter whose interval is wider than
``MAX_REL_CI`` of its value, or whose excitation is missing from the log, is
reported as not identified, with the reason; it is never written to the
plant file, so the emulator keeps its default there.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.signal import cont2discrete, lfilter
from scipy.stats import f as f_dist
from scipy.stats import t as student_t

from firmware_emulator.params import PlantParams
from hil_bench.bus.logdata import CycleData
from hil_bench.core import transmission

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]

#: A parameter is identified only if its 95 % interval's half-width is below this share of it.
MAX_REL_CI = 0.25
#: Fewer cycles than this (2 s at 1 kHz) cannot separate friction from noise.
MIN_CYCLES = 2000
#: Encoder steps within this many cycles either side of a sample make it "moving".
REST_HALF_WINDOW = 25
#: Shortest rest window used for the sensor chain and gravity (cycles).
MIN_REST_CYCLES = 150
#: Sliding: |actuator velocity| above this (deg/s); below, friction is anything up to stiction.
MIN_SLIDE_DEG_S = 0.3
#: Savitzky-Golay half-window (cycles) and order for velocities and accelerations.
SG_HALF = 10
SG_ORDER = 5
#: A breakaway from rest: still this many cycles, then moving the same way this many.
BREAKAWAY_REST_CYCLES = 40
BREAKAWAY_SLIDE_CYCLES = 10
#: Cycles at the start of a rest left out of the held torque's mean (the link settling).
BREAKAWAY_SETTLE_CYCLES = 20
#: Cycles over which the delivered torque's rate before a breakaway is taken.
BREAKAWAY_RATE_CYCLES = 10
#: Faster torque rises let the rotor creep longer before the first encoder count (N·mm/s).
MAX_BREAKAWAY_RATE_NMM_S = 400.0
#: Fewest breakaways for a static-friction estimate.
MIN_BREAKAWAYS = 4
#: Delays tried (cycles).
MAX_DELAY_CYCLES = 6
#: Steady sliding: windows of this many cycles whose velocity stays within the tolerance.
STEADY_CYCLES = 200
STEADY_TOLERANCE = 0.2
#: Parts of a window whose mean velocities must each be within the tolerance.
STEADY_PARTS = 4
#: Slower windows than this (deg/s) are a few encoder counts: no velocity to speak of.
MIN_STEADY_DEG_S = 0.02
#: The Stribeck velocity's profile grid (deg/s).
STRIBECK_MIN_DEG_S = 0.02
STRIBECK_MAX_DEG_S = 10.0
#: Stribeck velocities tried in the motor-side regression (deg/s), log-spaced.
STRIBECK_GRID = tuple(float(x) for x in np.geomspace(0.1, 5.0, 15))
#: No finger's gravity torque exceeds this (N·mm): the plant's bound on gravity.amplitude_nmm.
GRAVITY_BOUND_NMM = 100.0
#: A rest window shorter than this (cycles) gives no gravity point.
MIN_WINDOW_CYCLES = 40
#: Rest windows this close (cycles) to a torque beyond any gravity are taken as contact.
CONTACT_GUARD_CYCLES = 1000
#: A rest sample further than this from the gravity fit is not free (contact, a disturbance).
REST_OUTLIER_NMM = 25.0
#: A sensor drift is kept only this many standard errors from 0. At 1.96 one sensor in 20
#: shows a drift of pure noise, and the offset (correlated -0.85 with it over the runs' rest
#: windows) follows it to the run's start: 1.15 against 0.5 N·mm in a ground truth.
DRIFT_Z = 3.0
#: In contact: flexion external torque above this (N·mm) after gravity.
CONTACT_NMM = 40.0
#: Instrument lag for contact (cycles): past the torque chain's correlation time.
IV_LAG = 8
#: Half window (cycles) in which a motion in contact that goes back and forth is a reversal.
REVERSAL_HALF_CYCLES = 300
#: Contact held this many cycles (1 s) or longer is used for the contact's dynamics.
MIN_CONTACT_RUN_CYCLES = 1000
#: Cycles at the start of each contact run left out of that fit: the link model starts at rest
#: there, and its slowest mode, about (D_t + D_e) / (K_t + K_e) ≈ 12 ms, has to die out.
CONTACT_SETTLE_CYCLES = 200
#: The contact fit's budget of model evaluations per start (it converges in 5-15).
CONTACT_MAX_EVALUATIONS = 60
#: Instrument lag for regressors built from a smoothed torque: past the smoothing window too.
LOAD_IV_LAG = 2 * SG_HALF + IV_LAG + 5


class IdentifyError(Exception):
    """Nothing can be identified from the log; the message says why."""


@dataclass
class Estimate:
    """One parameter: its plant key path, value, 95 % interval, and whether it is identified."""

    key: str
    value: float
    ci_low: float
    ci_high: float
    unit: str
    method: str
    identified: bool = True
    why: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "value": _round(self.value),
            "ci95": [_round(self.ci_low), _round(self.ci_high)],
            "unit": self.unit,
            "method": self.method,
            "identified": self.identified,
            "why": self.why,
        }


def _round(x: float) -> float | None:
    """Six significant digits; None for a value the data did not give (JSON has no NaN)."""
    return float(f"{x:.6g}") if math.isfinite(x) else None


#: Identified where the logs allow it and otherwise kept at the default, each with its
#: reason, without failing the command: the bus shows them weakly or not at all. The
#: transmission's stiffness shows only through the torque's second derivative (no link-side
#: encoder); the plate's split from the transmission needs contact under a time-varying
#: torque target (``contact.then``, the contact scenario's chirp); and an actuator that
#: stick-slips under the position loop below its Stribeck velocity never shows the knee.
WHERE_IDENTIFIABLE = frozenset(
    {
        "transmission.abduction_stiffness_nmm_per_deg",
        "transmission.flexion_stiffness_nmm_per_deg",
        "plate.stiffness_nmm_per_deg",
        "plate.damping_nmm_s_per_deg",
        "actuator1.stribeck_velocity_deg_s",
        "actuator2.stribeck_velocity_deg_s",
    }
)


@dataclass
class Fit:
    """Fit quality of one regression, with data and prediction for plots."""

    name: str
    r2: float
    rmse: float
    samples: int
    measured: F64 = field(repr=False)
    predicted: F64 = field(repr=False)


@dataclass
class Identification:
    estimates: list[Estimate] = field(default_factory=list)
    fits: list[Fit] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: Values written to the plant file only to keep it consistent with what was identified
    #: (e.g. stiction above an identified Coulomb level); each says from what.
    derived: list[Estimate] = field(default_factory=list)
    #: The plate and flexion's transmission in series (not plant keys): ``stiffness`` from
    #: the ramp and hold, ``damping`` from the contact's dynamics; for the notes and a check.
    series: dict[str, Estimate] = field(default_factory=dict)

    def add(self, est: Estimate) -> None:
        self.estimates.append(est)

    def get(self, key: str) -> Estimate | None:
        return next((e for e in self.estimates if e.key == key), None)

    def identified(self) -> list[Estimate]:
        return [e for e in self.estimates if e.identified]

    def not_identified(self) -> list[Estimate]:
        return [e for e in self.estimates if not e.identified]

    def missing(self) -> list[Estimate]:
        """What these logs should have given and did not (``WHERE_IDENTIFIABLE`` aside)."""
        return [e for e in self.not_identified() if e.key not in WHERE_IDENTIFIABLE]

    def plant_mapping(self) -> dict[str, Any]:
        """The identified values as a nested ``plant:`` mapping (what every plant input takes),
        plus the derived values listed in ``derived``."""
        out: dict[str, Any] = {}
        for e in [*self.identified(), *self.derived]:
            node = out
            *path, leaf = e.key.split(".")
            for p in path:
                node = node.setdefault(p, {})
            node[leaf] = round(e.value) if leaf == "delay_cycles" else float(f"{e.value:.6g}")
        return out


# -- signal helpers -----------------------------------------------------------------------


def _sg_kernels(half: int, order: int, dt: float) -> tuple[F64, F64, F64]:
    """Savitzky-Golay kernels (smooth, first and second derivative) for a centred window."""
    x = np.arange(-half, half + 1, dtype=np.float64)
    v = np.vander(x, order + 1, increasing=True)
    pinv = np.linalg.pinv(v)
    return pinv[0], pinv[1] / dt, 2.0 * pinv[2] / dt**2


def _apply(kernel: F64, x: F64) -> F64:
    """Centred convolution; the ends (half a window) are NaN."""
    half = (kernel.size - 1) // 2
    y = np.full(x.shape, np.nan)
    if x.size > 2 * half:
        y[half:-half] = np.convolve(x, kernel[::-1], mode="valid")
    return y


def _lowpass(x: F64, rho: float) -> F64:
    """The sensor chain's first-order low-pass ``y += (1 - rho)(x - y)``, started at x[0].

    Works down the first axis, so the columns of a regressor matrix are filtered at once.
    """
    if rho <= 0.0:
        return x.copy()
    zi = rho * x[:1]
    y, _ = lfilter([1.0 - rho], [1.0, -rho], x, axis=0, zi=zi)
    return np.asarray(y, dtype=np.float64)


def _lag(u: F64, lag_s: float, dt: float) -> F64:
    """A first-order lag of a zero-order-hold input, sampled at the end of each period."""
    if lag_s <= 0.0:
        return u.copy()
    return _lowpass(u, math.exp(-dt / lag_s))


def _runs(mask: B) -> list[tuple[int, int]]:
    """``(start, stop)`` of every run of True."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def _inflation(resid: F64) -> float:
    """``(1 + rho) / (1 - rho)`` for the residuals' lag-1 autocorrelation rho (clipped to
    0 .. 0.99): how many times fewer independent samples there are than residuals."""
    if resid.size <= 3:
        return 1.0
    rho = float(np.clip(np.corrcoef(resid[:-1], resid[1:])[0, 1], 0.0, 0.99))
    return (1.0 + rho) / (1.0 - rho)


def _ols(
    x: F64, y: F64, z: F64 | None = None, *, autocorrelated: bool = True
) -> tuple[F64, F64, float, F64]:
    """Least squares (or instrumental variables with instruments ``z``): beta, cov, r2, resid.

    The covariance is inflated by the residuals' lag-1 autocorrelation rho,
    ``(1 + rho) / (1 - rho)``: the effective number of independent samples.
    """
    if z is None:
        beta, *_ = np.linalg.lstsq(x, y, rcond=None)
        bread = np.linalg.pinv(x.T @ x)
        sandwich = bread
    else:
        zx = z.T @ x
        beta = np.linalg.solve(zx, z.T @ y)
        inv = np.linalg.pinv(zx)
        sandwich = inv @ (z.T @ z) @ inv.T
    resid = y - x @ beta
    n, k = x.shape
    s2 = float(resid @ resid) / max(n - k, 1)
    cov = sandwich * s2 * (_inflation(resid) if autocorrelated else 1.0)
    tss = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float(resid @ resid) / tss if tss > 0 else 0.0
    return np.asarray(beta, dtype=np.float64), np.asarray(cov, dtype=np.float64), r2, resid


def _est(
    key: str, value: float, sd: float, unit: str, method: str, *, rel: float = MAX_REL_CI
) -> Estimate:
    half = 1.96 * abs(sd)
    ok = bool(math.isfinite(value) and math.isfinite(sd) and half <= rel * max(abs(value), 1e-12))
    why = "" if ok else f"95 % interval ±{half:.3g} {unit} is wider than {rel:.0%} of the value"
    return Estimate(key, value, value - half, value + half, unit, method, ok, why)


def _without_insignificant_drift(
    x: F64, y: F64, *, autocorrelated: bool
) -> tuple[F64, F64, float, F64]:
    """``_ols`` with the drift (the last column) left out when the data cannot tell it from 0.

    Each run's sensors drift from the run's start, and the gravity holds come late in their
    run: a drift term the rest windows do not pin down trades off against gravity and the
    offsets. Left out, it is reported as 0 with the full fit's interval. Kept only beyond
    ``DRIFT_Z`` standard errors: a drift of noise, once kept, is extrapolated to the run's start
    and pulls the offset with it.
    """
    beta, cov, r2, resid = _ols(x, y, autocorrelated=autocorrelated)
    sd = math.sqrt(max(float(cov[-1, -1]), 0.0))
    if abs(float(beta[-1])) > DRIFT_Z * sd:
        return beta, cov, r2, resid
    b, c, r2, resid = _ols(x[:, :-1], y, autocorrelated=autocorrelated)
    k = x.shape[1]
    full = np.zeros((k, k))
    full[:-1, :-1] = c
    full[-1, -1] = sd**2
    return np.append(b, 0.0), full, r2, resid


def _add_offset_drift(
    ident: Identification, beta: F64, cov: F64, sensor: int, first: int, methods: tuple[str, str]
) -> None:
    """Torque sensor ``sensor``'s offset (coefficient ``first``) and drift (the next), judged
    absolutely: their truth can be zero, so no relative bound applies."""
    keys = (f"sensors.torque_offset{sensor}_nmm", f"sensors.torque_drift{sensor}_nmm_per_s")
    for k, (key, unit, method) in enumerate(zip(keys, ("N·mm", "N·mm/s"), methods, strict=True)):
        i = first + k
        ident.add(_est(key, float(beta[i]), math.sqrt(cov[i, i]), unit, method, rel=math.inf))


def _missing(key: str, unit: str, method: str, why: str) -> Estimate:
    return Estimate(key, math.nan, math.nan, math.nan, unit, method, False, why)


# -- preprocessing --------------------------------------------------------------------------


@dataclass
class _Prepared:
    dt: float
    u: F64  # (n, 2) commands, actuator space
    theta_a: F64  # (n, 2) encoders, aligned to the command that produced them
    torque: F64  # (n, 2) joint torque sensors, aligned likewise
    t_s: F64
    rest: B  # both encoders still around this sample (outside the window ends)
    valid: B  # inside a gap-free segment, away from its ends
    #: ``(start, stop)`` of the gap-free segments (each log has at least one).
    segments: list[tuple[int, int]] = field(default_factory=list)
    #: (n, 2) motor-side joint angles ``p = A^-1 theta_a`` (0 where no answer): the link angle
    #: plus the transmission's deflection, which the bus cannot separate.
    joint_deg: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.joint_deg = (transmission.A_INV @ np.nan_to_num(self.theta_a).T).T

    def actuator_torque(self, i: int, offsets: tuple[float, float]) -> F64:
        """The link torque readings without the offsets, mapped to actuator ``i`` (A^-T)."""
        t1 = self.torque[:, 0] - offsets[0]
        t2 = self.torque[:, 1] - offsets[1]
        tau: F64 = transmission.A_INV_T[i, 0] * t1 + transmission.A_INV_T[i, 1] * t2
        return tau


def _prepare(data: CycleData, delay: int) -> _Prepared:
    """Re-index the answers by the command that produced them (``delay`` cycles earlier)."""
    n = data.cycles
    valid = np.zeros(n, dtype=bool)
    u = data.command_nmm
    enc = np.full((n, 2), np.nan)
    trq = np.full((n, 2), np.nan)
    for seg in data.segments:
        a, b = seg.start, seg.stop - delay
        if b - a <= 2 * (SG_HALF + REST_HALF_WINDOW):
            continue
        enc[a:b] = data.actuator_deg[a + delay : b + delay]
        trq[a:b] = data.joint_torque_nmm[a + delay : b + delay]
        edge = SG_HALF + REST_HALF_WINDOW + IV_LAG
        valid[a + edge : b - edge] = True
    steps = np.zeros(n)
    d = np.abs(np.diff(enc, axis=0)).sum(axis=1)
    steps[1:] = np.where(np.isfinite(d), d, 1.0)
    segments = [(seg.start, seg.stop) for seg in data.segments]
    moving = _near(steps > 0, REST_HALF_WINDOW, segments)
    t_s = data.time_in_log_s()
    return _Prepared(data.period_s, u, enc, trq, t_s, valid & ~moving, valid, segments)


def _near(mask: B, half: int, segments: list[tuple[int, int]]) -> B:
    """Cycles within ``half`` of a True in ``mask``, never across a segment's edge: what happens
    in one log (or before a gap) says nothing about the next, whatever order the logs come in."""
    out = np.zeros(mask.shape, dtype=bool)
    for a, b in segments:
        cs = np.concatenate(([0], np.cumsum(mask[a:b], dtype=np.int64)))
        k = np.arange(b - a)
        hi = np.minimum(k + half + 1, b - a)
        lo = np.maximum(k - half, 0)
        out[a:b] = cs[hi] - cs[lo] > 0
    return out


# -- the estimators ------------------------------------------------------------------------


def _sensor_chain(pp: _Prepared, ident: Identification, lsb_nmm: float) -> float:
    """Noise level and low-pass from rest windows; returns the chain's pole rho (0: none)."""
    key = "sensors."
    windows = [(a, b) for a, b in _runs(pp.rest) if b - a >= MIN_REST_CYCLES]
    if not windows:
        why = f"no rest window of {MIN_REST_CYCLES} cycles (both encoders still) in the log"
        ident.add(_missing(key + "torque_noise_sigma_nmm", "N·mm", "rest windows", why))
        ident.add(_missing(key + "torque_cutoff_hz", "Hz", "rest windows", why))
        return 0.0
    res: list[F64] = []
    for a, b in windows:
        seg = pp.torque[a:b]
        tt = np.arange(b - a, dtype=np.float64)
        for j in range(2):  # remove a linear trend per window: drift and slow settling
            coef = np.polyfit(tt, seg[:, j], 1)
            res.append(seg[:, j] - np.polyval(coef, tt))
    num = sum(float(r[1:] @ r[:-1]) for r in res)
    den = sum(float(r[:-1] @ r[:-1]) for r in res)
    var = sum(float(r @ r) for r in res) / sum(r.size - 2 for r in res)
    n_samples = sum(r.size for r in res)
    rho = max(num / den, 0.0) if den > 0 else 0.0
    quant = lsb_nmm**2 / 12.0
    white_var = max(var - quant, 0.0)
    if rho > 0.05:
        sigma_raw = math.sqrt(white_var * (1.0 + rho) / (1.0 - rho))
        cutoff = -math.log(rho) / (2.0 * math.pi * pp.dt)
        sd_rho = math.sqrt((1.0 - rho**2) / n_samples) * math.sqrt((1 + rho) / (1 - rho))
        sd_cut = sd_rho / (rho * 2.0 * math.pi * pp.dt)
        ident.add(_est(key + "torque_cutoff_hz", cutoff, sd_cut, "Hz", "lag-1 autocorrelation"))
    else:
        sigma_raw = math.sqrt(white_var)
        rho = 0.0
        ident.add(
            Estimate(
                key + "torque_cutoff_hz",
                0.0,
                0.0,
                0.0,
                "Hz",
                "lag-1 autocorrelation",
                True,
                "no low-pass seen (lag-1 autocorrelation below 0.05): off",
            )
        )
    n_eff = n_samples * (1.0 - rho) / (1.0 + rho)
    ident.add(
        _est(
            key + "torque_noise_sigma_nmm",
            sigma_raw,
            sigma_raw / math.sqrt(2 * n_eff),
            "N·mm",
            "rest-window residuals, low-pass corrected",
        )
    )
    return rho


def _gravity_offsets(pp: _Prepared, ident: Identification) -> tuple[float, float, float, float]:
    """Offsets, drift and gravity from rest windows; returns (off1, off2, amp, orient_deg)."""
    rest = pp.rest & np.isfinite(pp.torque).all(axis=1)
    q = pp.joint_deg
    # At rest in contact the flexion sensor also reads the plate: drop rest windows within
    # CONTACT_GUARD_CYCLES of a torque no gravity explains, and samples beyond that bound;
    # fit, drop outliers, fit again.
    beyond = np.abs(np.nan_to_num(pp.torque[:, 1], nan=0.0)) > GRAVITY_BOUND_NMM
    near = _near(beyond, CONTACT_GUARD_CYCLES, pp.segments)
    rest &= ~near
    t = pp.t_s
    if rest.sum() < MIN_REST_CYCLES:
        why = "no rest window (both encoders still) in the log"
        for k, unit in (
            ("sensors.torque_offset1_nmm", "N·mm"),
            ("sensors.torque_offset2_nmm", "N·mm"),
            ("gravity.amplitude_nmm", "N·mm"),
            ("gravity.orientation_deg", "deg"),
        ):
            ident.add(_missing(k, unit, "rest windows", why))
        return 0.0, 0.0, 0.0, 0.0
    # Abduction carries no gravity: its sensor reads offset (+ drift) at rest.
    x1 = np.column_stack([np.ones(rest.sum()), t[rest]])
    b1, c1, _, _ = _without_insignificant_drift(x1, pp.torque[rest, 0], autocorrelated=True)
    _add_offset_drift(ident, b1, c1, 1, 0, ("rest mean, abduction", "rest trend, abduction"))
    q2 = q[rest, 1]
    spread = float(np.ptp(q2))
    levels = np.unique(np.round(q2 / 5.0)).size
    if spread < 30.0 or levels < 3:
        why = (
            f"rest windows span {spread:.0f} deg of flexion at {levels} angle(s); gravity "
            "needs holds at 3 or more angles over 30 deg or more"
        )
        ident.add(_missing("gravity.amplitude_nmm", "N·mm", "rest fit", why))
        ident.add(_missing("gravity.orientation_deg", "deg", "rest fit", why))
        ident.add(_missing("sensors.torque_offset2_nmm", "N·mm", "rest fit", why))
        return float(b1[0]), 0.0, 0.0, 0.0
    # One point per rest window (its mean angle, torque and time): the samples inside a window
    # share one settling state, so they are not independent evidence about gravity.
    wins = [(a, b) for a, b in _runs(rest) if b - a >= MIN_WINDOW_CYCLES]
    qm = np.array([q[a:b, 1].mean() for a, b in wins])
    tm = np.array([pp.torque[a:b, 1].mean() for a, b in wins])
    time_m = np.array([t[a:b].mean() for a, b in wins])
    if len(wins) < 6:
        why = f"{len(wins)} rest windows of {MIN_WINDOW_CYCLES} cycles; gravity needs 6 or more"
        for k, unit in (
            ("gravity.amplitude_nmm", "N·mm"),
            ("gravity.orientation_deg", "deg"),
            ("sensors.torque_offset2_nmm", "N·mm"),
        ):
            ident.add(_missing(k, unit, "rest fit", why))
        return float(b1[0]), 0.0, 0.0, 0.0
    r2d = np.radians(qm)
    x2 = np.column_stack([np.cos(r2d), np.sin(r2d), np.ones(qm.size), time_m])
    b2, c2, r2, resid = _without_insignificant_drift(x2, tm, autocorrelated=False)
    inlier = np.abs(resid) <= REST_OUTLIER_NMM
    if inlier.sum() >= 6 and not inlier.all():
        x2, tm = x2[inlier], tm[inlier]
        b2, c2, r2, resid = _without_insignificant_drift(x2, tm, autocorrelated=False)
    a, b = float(b2[0]), float(b2[1])
    amp = math.hypot(a, b)
    orient = math.degrees(math.atan2(-b, a))
    # Delta method for amplitude and orientation.
    ga = np.array([a / amp, b / amp])
    go = np.array([-b, a]) / amp**2 * -1.0
    cab = c2[:2, :2]
    ident.add(
        _est(
            "gravity.amplitude_nmm",
            amp,
            math.sqrt(float(ga @ cab @ ga)),
            "N·mm",
            "rest fit a·cos + b·sin + offset + drift·t",
        )
    )
    ident.add(
        _est(
            "gravity.orientation_deg",
            orient,
            math.degrees(math.sqrt(float(go @ cab @ go))),
            "deg",
            "rest fit",
            rel=math.inf,
        )
    )
    _add_offset_drift(ident, b2, c2, 2, 2, ("rest fit", "rest trend, flexion"))
    ident.fits.append(
        Fit(
            "gravity (one point per rest window, flexion)",
            r2,
            float(resid.std()),
            int(tm.size),
            tm,
            x2 @ b2,
        )
    )
    return float(b1[0]), float(b2[2]), amp, orient


@dataclass
class _MotorFit:
    beta: F64
    cov: F64
    r2: float
    resid: F64
    vs: float
    samples: int
    measured: F64
    predicted: F64


def _motor_side(
    pp: _Prepared,
    i: int,
    rho: float,
    offsets: tuple[float, float],
    lag_s: float,
    free: B,
    grid: tuple[float, ...] = STRIBECK_GRID,
    contact: B | None = None,
    instrument: bool = True,
) -> _MotorFit | None:
    """Actuator ``i``: ``tau_a = g·lag(u) - J·a - Fc·s - dS·s·e(w) - Fv·w - cL·|tau_a|·s``.

    Instrumental variables (with ``instrument``): ``s·|tau_a|`` by ``s`` times ``|tau_a|``
    ``LOAD_IV_LAG`` cycles back, and in contact the command by its own lagged value. The lag
    is past the noise's correlation, so neither the reading's noise nor the loop's feedback
    of it reaches the instruments; the sign comes from the encoder, which has no such noise.
    """
    dt = pp.dt
    sm, d1, d2 = _sg_kernels(SG_HALF, SG_ORDER, dt)
    th = pp.theta_a[:, i]
    w = _apply(d1, th)
    acc = _apply(d2, th)
    tau = pp.actuator_torque(i, offsets)
    load = np.abs(_apply(sm, tau))  # smoothed: a regressor must not carry the sensor's noise
    s = np.sign(w)
    # The derivatives come from the same smoothing window, so the command and the measured
    # torque are smoothed with it too: every term of the equation sees the same filter (an
    # unsmoothed torque against attenuated accelerations would inflate the inertia).
    ul = _apply(sm, _lag(pp.u[:, i], lag_s, dt))
    tau = _apply(sm, tau)
    rows = free if contact is None else (free | contact)
    use = (
        rows & np.isfinite(w) & np.isfinite(acc) & np.isfinite(load) & (np.abs(w) > MIN_SLIDE_DEG_S)
    )
    if use.sum() < 500:
        return None
    best: _MotorFit | None = None
    for vs in grid:
        e = np.exp(-((w / vs) ** 2))
        cols = [ul, -acc, -s, -s * e, -w, -s * load]
        # The sensors see the low-passed transmission torque: low-pass every regressor alike.
        xa = np.column_stack([_lowpass(np.nan_to_num(c), rho) for c in cols])
        x = xa[use]
        y = tau[use]
        # The load regressor is a smoothed torque reading, so it carries the sensor's noise
        # (errors in variables); in contact the torque loop also puts that noise into the
        # command. Both are instrumented (IV): the command with its value LOAD_IV_LAG cycles
        # back, the load with today's sliding sign times the load's size LOAD_IV_LAG cycles
        # back, beyond the smoothing window and the chain's correlation time, so neither
        # instrument holds the noise of this row or, through the loop, its command. The sign
        # stays today's (the encoder has no torque noise): a lagged sign puts a weight of the
        # wrong sign on the rows just after each reversal, where the friction model fits least,
        # and took actuator 1's coefficient 10 % low in a ground truth (OLS: +2 %).
        za = xa.copy()
        lagged = np.roll(xa, LOAD_IV_LAG, axis=0)
        za[:, 5] = _lowpass(np.nan_to_num(-s * np.roll(load, LOAD_IV_LAG)), rho)
        if contact is not None:
            c_rows = contact & ~free
            za[c_rows, 0] = lagged[c_rows, 0]
        z = za[use] if instrument else None
        beta, cov, r2, resid = _ols(x, y, z)
        if best is None or r2 > best.r2:
            best = _MotorFit(beta, cov, r2, resid, vs, int(use.sum()), y, x @ beta)
    return best


def _breakaways(
    pp: _Prepared,
    i: int,
    offsets: tuple[float, float],
    lag_s: float,
    gain: float,
    load_coeff: float,
    free: B,
) -> tuple[F64, F64]:
    """Actuator ``i``'s breakaways from rest: ``(torque rate in N·mm/s, friction in N·mm)``.

    A breakaway counts when the encoder stood still for ``BREAKAWAY_REST_CYCLES`` in free
    space and then moves the same way for ``BREAKAWAY_SLIDE_CYCLES``. While the rotor is stuck
    its acceleration is zero and the link settles, so the transmission torque is constant:
    its mean over the rest (after ``BREAKAWAY_SETTLE_CYCLES``) is the sensor's value without
    its noise, and the delivered torque at the last still sample minus that mean is the
    friction broken through, ``Fs + cL·|tau_a|``; the load part is removed with the
    regression's ``cL``. The answers are already aligned to their commands (the delay).
    Only breakaways with the delivered torque rising slower than ``MAX_BREAKAWAY_RATE_NMM_S``
    are kept; what is left of the encoder's creep bias is removed in ``_stiction``.
    """
    th = pp.theta_a[:, i]
    ul = gain * _lag(pp.u[:, i], lag_s, pp.dt)
    tau = pp.actuator_torque(i, offsets)
    step = np.diff(th, prepend=th[:1])
    rates: list[float] = []
    out: list[float] = []
    k_rate = BREAKAWAY_RATE_CYCLES
    for a, b in _runs((step == 0.0) & free):
        if b - a < BREAKAWAY_REST_CYCLES or b + BREAKAWAY_SLIDE_CYCLES >= th.size:
            continue
        after = step[b : b + BREAKAWAY_SLIDE_CYCLES]
        direction = float(np.sign(after[0]))
        if direction == 0 or not (np.sign(after[after != 0]) == direction).all():
            continue
        rate = direction * float(ul[b - 1] - ul[b - 1 - k_rate]) / (k_rate * pp.dt)
        if not 0.0 < rate <= MAX_BREAKAWAY_RATE_NMM_S:
            continue
        held = float(tau[a + BREAKAWAY_SETTLE_CYCLES : b].mean())
        rates.append(rate)
        out.append(direction * (float(ul[b - 1]) - held) - load_coeff * abs(held))
    return np.asarray(rates), np.asarray(out)


def _stiction(rates: F64, friction: F64) -> tuple[float, float] | None:
    """Static friction and its standard error from breakaways at torque rates ``rates``.

    The encoder shows the first count only after the rotor has crept 0.001 deg, while the
    delivered torque kept rising: past the onset the net torque grows like ``r·t``, so the
    count comes ``t_c ∝ (J·x / r)^(1/3)`` later, and the breakaway reads high by
    ``r·t_c ∝ r^(2/3)`` (+10 to +76 % at 170-715 N·mm/s in a ground-truth run). The
    regression ``F = Fs + c·r^(2/3)`` over breakaways at several rates removes that bias:
    its intercept is the breakaway at zero rate. The standard error uses Student's t for the
    few points (scaled so that ``_est``'s 1.96 gives the t interval).
    """
    n = rates.size
    if n < MIN_BREAKAWAYS:
        return None
    x = np.column_stack([np.ones(n), rates ** (2.0 / 3.0)])
    if np.ptp(x[:, 1]) <= 0.0:
        return None
    beta, cov, _r2, _resid = _ols(x, friction, autocorrelated=False)
    t975 = float(student_t.ppf(0.975, n - 2))
    return float(beta[0]), math.sqrt(max(float(cov[0, 0]), 0.0)) * t975 / 1.96


def steady_velocity(th: F64, dt: float) -> float | None:
    """The mean velocity of an encoder window, or None if it is too slow or not steady.

    Steady: the mean velocity of each of its ``STEADY_PARTS`` parts stays within
    ``STEADY_TOLERANCE`` of the window's (a part's 50 cycles resolve 0.02 deg/s; a
    Savitzky-Golay velocity of quantised counts would be noisier).
    """
    n = th.size
    mean_w = float(th[n - 1] - th[0]) / ((n - 1) * dt)
    if abs(mean_w) < MIN_STEADY_DEG_S:
        return None
    # Every part's ends, the window's last sample too (``th[0:n:q]`` left out the last part).
    ends = np.linspace(0, n - 1, STEADY_PARTS + 1).round().astype(np.intp)
    parts = np.diff(th[ends]) / (np.diff(ends) * dt)
    if np.abs(parts - mean_w).max() > STEADY_TOLERANCE * abs(mean_w):
        return None
    return mean_w


def _steady_sliding(
    pp: _Prepared,
    i: int,
    offsets: tuple[float, float],
    lag_s: float,
    fit: _MotorFit,
    free: B,
) -> tuple[F64, F64]:
    """Actuator ``i``'s friction at steady sliding: ``(|velocity| deg/s, dry friction N·mm)``.

    One point per ``STEADY_CYCLES`` window in free space whose encoder velocity stays within
    ``STEADY_TOLERANCE`` of the window's mean (no stick-slip, no acceleration): the mean of
    delivered minus transmission torque, in the sliding direction, less the viscous and
    load-dependent parts of the regression. Averaging over the window takes the sensor's
    noise down, and a mean velocity over 200 cycles resolves 0.005 deg/s with the 0.001 deg
    encoder.
    """
    g, _jr, _fc, _ds, fv, cl = (float(v) for v in fit.beta)
    th = pp.theta_a[:, i]
    transmitted = pp.actuator_torque(i, offsets)
    net = g * _lag(pp.u[:, i], lag_s, pp.dt) - transmitted
    speeds: list[float] = []
    dry: list[float] = []
    n = STEADY_CYCLES
    for a, b in _runs(free & np.isfinite(th) & np.isfinite(net)):
        for k in range(a, b - n + 1, n):
            mean_w = steady_velocity(th[k : k + n], pp.dt)
            if mean_w is None:
                continue
            speeds.append(abs(mean_w))
            load = abs(float(transmitted[k : k + n].mean()))
            sliding = math.copysign(1.0, mean_w) * float(net[k : k + n].mean())
            dry.append(sliding - fv * abs(mean_w) - cl * load)
    return np.asarray(speeds), np.asarray(dry)


def _stribeck(
    pp: _Prepared,
    key: str,
    i: int,
    offsets: tuple[float, float],
    lag_s: float,
    fit: _MotorFit,
    free: B,
) -> Estimate:
    """The Stribeck velocity from the friction-velocity curve of steady sliding.

    ``F(v) = c + dS·exp(-(v/vs)²)`` with ``c`` and ``dS`` linear, ``vs`` profiled over a fine
    grid; the 95 % interval is the set of ``vs`` whose residual sum of squares stays within
    the F-test's bound of the best. Where the actuator slides steadily only well above its
    Stribeck velocity, ``exp(-(v/vs)²)`` is ~0 at every point and the interval is open: not
    identified, with the slowest steady speed seen.
    """
    method = f"steady-sliding friction curve ({STEADY_CYCLES}-cycle windows), profiled vs"
    v, f = _steady_sliding(pp, i, offsets, lag_s, fit, free)
    if v.size < 6:
        return _missing(
            key,
            "deg/s",
            method,
            f"{v.size} window(s) of steady sliding in free space; constant-speed ramps "
            "(scenarios/identification_stribeck.yaml) are needed",
        )
    grid = np.geomspace(STRIBECK_MIN_DEG_S, STRIBECK_MAX_DEG_S, 400)
    ssr = np.empty(grid.size)
    for k, vs in enumerate(grid):
        x = np.column_stack([np.ones(v.size), np.exp(-((v / vs) ** 2))])
        beta, *_ = np.linalg.lstsq(x, f, rcond=None)
        r = f - x @ beta
        ssr[k] = float(r @ r)
    best = int(np.argmin(ssr))
    dof = v.size - 3
    bound = ssr[best] * (1.0 + float(f_dist.ppf(0.95, 1, dof)) / dof)
    inside = np.flatnonzero(ssr <= bound)
    lo, hi = float(grid[inside[0]]), float(grid[inside[-1]])
    vs = float(grid[best])
    slowest = float(v.min())
    closed = inside[0] > 0 and inside[-1] < grid.size - 1 and np.all(np.diff(inside) == 1)
    ok = closed and max(vs - lo, hi - vs) <= MAX_REL_CI * vs
    why = ""
    if not ok:
        why = (
            f"steady sliding seen from {slowest:.3g} deg/s ({v.size} windows); the profile's "
            f"95 % interval {lo:.3g} .. {hi:.3g} deg/s "
            + ("is open" if not closed else f"is wider than {MAX_REL_CI:.0%} of {vs:.3g}")
            + ": below its Stribeck velocity the actuator stick-slips under the position loop "
            "(the friction's falling slope outweighs the loop's damping), so the curve's knee "
            "is not on the bus; kept at its default"
        )
    return Estimate(key, vs, lo, hi, "deg/s", method, bool(ok), why)


def _link_side(
    pp: _Prepared,
    j: int,
    rho: float,
    offsets: tuple[float, float],
    grav: tuple[float, float],
    free: B,
) -> tuple[F64, F64, float, int] | None:
    """Joint ``j``: ``T - g(p) = J_l·LPF(p'') - (J_l/K)·T'' + (J_l·D/K²)·T'''`` in free space.

    The link sees ``q'' = p'' - δ''`` with the deflection ``δ`` of the transmission's
    spring-damper (``T = K δ + D δ'``), so ``δ ≈ T/K - (D/K²) T'``. The damping term matters:
    at the 35 Hz step of the dynamics scenario ``ω D / K`` is about 0.4, and leaving it out
    put the flexion link inertia 20 % low in ground-truth runs.
    """
    dt = pp.dt
    _sm, d1, d2 = _sg_kernels(SG_HALF, SG_ORDER, dt)
    p = pp.joint_deg[:, j]
    acc = _apply(d2, p)
    tq = pp.torque[:, j] - offsets[j]
    if j == 1:
        amp, orient = grav
        tq = tq - _lowpass(amp * np.cos(np.radians(p + orient)), rho)
    tdd = _apply(d2, pp.torque[:, j])
    # The torque's derivatives carry the sensor noise differentiated: instrument them with the
    # motor-side acceleration's second and third derivatives (noise-free); the acceleration
    # is its own instrument.
    a4 = _apply(d2, np.nan_to_num(acc))
    x = np.column_stack([_lowpass(np.nan_to_num(acc), rho), tdd, _apply(d1, np.nan_to_num(tdd))])
    z = np.column_stack([x[:, 0], a4, _apply(d1, np.nan_to_num(a4))])
    use = free & np.isfinite(acc) & np.isfinite(tq) & np.isfinite(x).all(axis=1)
    use &= np.isfinite(z).all(axis=1)
    if use.sum() < 500:
        return None
    beta, cov, r2, _ = _ols(x[use], tq[use], z[use])
    return beta, cov, r2, int(use.sum())


def _contact(
    pp: _Prepared,
    rho: float,
    offsets: tuple[float, float],
    grav: tuple[float, float],
    stiffness: float,
    defaults: PlantParams,
    ident: Identification,
) -> None:
    """Plate position and the series stiffness of transmission and plate, from the ramp and hold.

    The bus sees the motor side ``p`` and the link torque ``T``; the link angle between the
    transmission spring and the plate is not measured. At the slow contact speeds of the
    identification scenario, ``T - g = K_s (p - g / K_t - x_e)`` with
    ``1 / K_s = 1 / K_e + 1 / K_t``: the intercept is the plate position, the slope the two
    springs in series; a term in the penetration rate takes their damping (not reported: the
    ramp's rates carry the loop's transients too; ``_contact_dynamics`` separates the pair).
    Only cycles with abduction still are used (sliding on the plate adds
    tangential dynamics). In contact the torque loop closes on the sensor, so ``p`` carries past
    sensor noise: it is instrumented with its value ``IV_LAG`` cycles back.
    """
    joint = pp.joint_deg
    p = joint[:, 1]
    # Abduction sliding on the plate adds tangential dynamics the static model does not have.
    _sm, d1, _d2 = _sg_kernels(SG_HALF, SG_ORDER, pp.dt)
    abduction_still = np.abs(np.nan_to_num(_apply(d1, joint[:, 0]), nan=np.inf)) < MIN_SLIDE_DEG_S
    amp, orient = grav
    g = amp * np.cos(np.radians(p + orient))
    ext = pp.torque[:, 1] - offsets[1] - _lowpass(g, rho)
    # The chain's low-pass applied to the regressors, as on the motor side (not inverted).
    # The penetration rate, for the damping of the two springs in series (the ramp's).
    rate = np.nan_to_num(_apply(d1, p))
    xa = _lowpass(np.column_stack([p - g / stiffness, np.ones(p.size), rate]), rho)
    contact = pp.valid & abduction_still & np.isfinite(ext) & (ext > CONTACT_NMM)
    idx = np.flatnonzero(contact)
    idx = idx[idx >= IV_LAG]
    keys = (
        ("plate.stiffness_nmm_per_deg", "N·mm/deg"),
        ("plate.damping_nmm_s_per_deg", "N·mm·s/deg"),
        ("plate.flexion_deg", "deg"),
    )
    method = "contact IV, motor side: series stiffness and intercept"
    if idx.size < 300 or np.ptp(ext[idx]) < 4 * CONTACT_NMM:
        for k, unit in keys:
            ident.add(_missing(k, unit, method, "no contact ramp (rising torque) in the log"))
        return
    x, z = xa[idx], xa[idx - IV_LAG]
    beta, cov, r2, resid = _ols(x, ext[idx], z)
    ks, c = float(beta[0]), float(beta[1])
    xe = -c / ks if ks else math.nan
    # Delta method with the full covariance: the slope and the intercept are strongly correlated.
    grad = np.array([c / ks**2, -1.0 / ks]) if ks else np.full(2, np.nan)
    sd_xe = math.sqrt(max(float(grad @ cov[:2, :2] @ grad), 0.0)) if ks else math.inf
    ident.add(_est(keys[2][0], xe, sd_xe, keys[2][1], method, rel=0.05))
    series = _est(
        "plate.series_stiffness_nmm_per_deg", ks, math.sqrt(cov[0, 0]), "N·mm/deg", method
    )
    ident.series["stiffness"] = series
    ident.notes.append(
        f"series stiffness of transmission and plate in contact: {ks:.4g} N·mm/deg "
        f"(95 % {series.ci_low:.4g} .. {series.ci_high:.4g})"
    )
    ident.fits.append(
        Fit(
            "contact (flexion external torque)",
            r2,
            float(resid.std()),
            int(idx.size),
            ext[idx],
            x @ beta,
        )
    )

    tr, plate = defaults.transmission, defaults.plate
    start = (
        tr.flexion_stiffness_nmm_per_deg,
        tr.damping_nmm_s_per_deg,
        plate.stiffness_nmm_per_deg,
        plate.damping_nmm_s_per_deg,
    )
    _contact_dynamics(pp, ext, rho, series, stiffness, start, ident)


def _contact_model(theta: F64, p: F64, jl: float, dt: float, rho: float) -> F64:
    """The flexion sensor's reading for motor-side angles ``p``, the link starting at rest.

    The link (inertia ``J_l``) sits between the transmission's spring-damper (``K_t``, ``D_t``)
    and the plate's (``K_e``, ``D_e``): ``J_l q'' = K_t (p - q) + D_t (p' - q') - K_e q - D_e q'``
    in deviations from the start (constants go to the fit's offset), and the sensor reads
    ``T = K_t (p - q) + D_t (p' - q')`` through its low-pass. ``p`` is sampled, so the link is
    discretised exactly with a first-order hold on it.
    """
    kt, dtr, ke, de = (float(v) for v in theta)
    den = np.array([jl, dtr + de, kt + ke])
    dp = p - p[0]
    q_num, q_den, _ = cont2discrete((np.array([dtr, kt]), den), dt, method="foh")
    v_num, v_den, _ = cont2discrete((np.array([dtr, kt, 0.0]), den), dt, method="foh")
    q = lfilter(np.ravel(q_num), q_den, dp)
    v = lfilter(np.ravel(v_num), v_den, dp)
    return _lowpass(kt * (dp - q) + dtr * (np.gradient(dp, dt) - v), rho)


def _contact_dynamics(
    pp: _Prepared,
    ext: F64,
    rho: float,
    series: Estimate,
    stiffness: float,
    start: tuple[float, float, float, float],
    ident: Identification,
) -> None:
    """The plate's stiffness and damping apart from the transmission's, from held contact.

    Output error: the link model (``_contact_model``) is driven by the measured motor-side
    angle and fitted to the measured link torque (Gauss-Newton on the logarithms of ``K_t``,
    ``D_t``, ``K_e``, ``D_e``, one offset per contact run, ``J_l`` from free space). The
    sensor's noise enters only the output: the torque loop feeds it back into ``p`` one loop
    delay later, while the residual it leaves is the noise itself, which the model's
    prediction from ``p`` does not contain (no regressor is a measured torque). A
    time-varying torque target against the plate (``contact.then``: the contact scenario's
    chirp) makes the series pair's frequency response visible; without the link's inertia
    between the two springs the pair would be symmetric, so the swapped split (transmission
    as plate) is fitted too and must fit significantly worse. The interval is the fit's
    covariance, widened for the residuals' autocorrelation.
    """
    keys = {
        "ke": ("plate.stiffness_nmm_per_deg", "N·mm/deg"),
        "de": ("plate.damping_nmm_s_per_deg", "N·mm·s/deg"),
        "kt": ("transmission.flexion_stiffness_nmm_per_deg", "N·mm/deg"),
    }
    method = "contact output error: link between transmission and plate, driven by p"
    link = ident.get("joint.flexion_link_inertia_nmm_s2_per_deg")
    contact = pp.valid & np.isfinite(ext) & (ext > CONTACT_NMM)
    runs = [(a, b) for a, b in _runs(contact) if b - a >= MIN_CONTACT_RUN_CYCLES]
    why = ""
    if link is None or not link.identified:
        why = "needs the flexion link inertia, which these logs do not identify"
    elif not runs:
        why = f"no contact held for {MIN_CONTACT_RUN_CYCLES} cycles in the log"
    if why:
        _plate_not_separated(ident, keys, series, stiffness, method, why)
        return
    assert link is not None
    jl, dt, settle = link.value, pp.dt, CONTACT_SETTLE_CYCLES

    def residuals(log_theta: F64) -> F64:
        out = []
        for a, b in runs:
            model = _contact_model(np.exp(log_theta), pp.joint_deg[a:b, 1], jl, dt, rho)
            r = (ext[a:b] - model)[settle:]
            out.append(r - r.mean())
        return np.concatenate(out)

    # From the plant file's split (a zero damping at a floor, for the logarithm), and swapped.
    x0 = np.log(np.maximum(np.asarray(start), 1e-3))
    starts = (x0, x0[[2, 3, 0, 1]])
    fits = [least_squares(residuals, x, max_nfev=CONTACT_MAX_EVALUATIONS) for x in starts]
    best, other = sorted(fits, key=lambda f: float(f.cost))
    r = best.fun
    n, k = r.size, best.x.size + len(runs)
    s2 = float(r @ r) / max(n - k, 1)
    n_eff = n / _inflation(r)
    cov = np.linalg.pinv(best.jac.T @ best.jac) * s2 * _inflation(r)
    theta = np.exp(best.x)
    sd = theta * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # The swapped split's extra residual, as an F statistic on the effective samples.
    f_swap = (float(other.cost) / float(best.cost) - 1.0) * (n_eff - k)
    swap_rejected = f_swap > float(f_dist.ppf(0.99, 1, max(n_eff - k, 1.0)))
    kt, dtr, ke, de = (float(v) for v in theta)
    for name, i in (("kt", 0), ("ke", 2), ("de", 3)):
        key, unit = keys[name]
        est = _est(key, float(theta[i]), float(sd[i]), unit, method)
        if est.identified and not swap_rejected:
            est.identified = False
            est.why = (
                f"the swapped split (transmission as plate) fits almost as well (F = {f_swap:.3g}"
                "): the contact's frequency response does not show which spring is which"
            )
        _replace(ident, est)
    # The series pair's low-frequency damping, for the notes and a ground-truth check.
    d_s = (dtr * ke**2 + de * kt**2) / (kt + ke) ** 2
    total = kt + ke
    grad = np.array(
        [
            2 * de * kt**2 / total**2 - 2 * d_s * kt / total,
            dtr * ke**2 / total**2,
            2 * dtr * ke**2 / total**2 - 2 * d_s * ke / total,
            de * kt**2 / total**2,
        ]
    )  # d D_s / d log(theta)
    sd_s = math.sqrt(max(float(grad @ cov @ grad), 0.0))
    ident.series["damping"] = _est(
        "plate.series_damping_nmm_s_per_deg", d_s, sd_s, keys["de"][1], method
    )
    ident.notes.append(
        f"contact dynamics ({n} cycles in {len(runs)} run(s)): transmission {kt:.4g} N·mm/deg, "
        f"{dtr:.3g} N·mm·s/deg (shown, not written: ±{1.96 * sd[1]:.2g}); plate {ke:.4g} "
        f"N·mm/deg, {de:.3g} N·mm·s/deg; series damping {d_s:.3g} N·mm·s/deg; the swapped "
        f"split fits worse by F = {f_swap:.3g}"
    )
    plate_k = ident.get(keys["ke"][0])
    if plate_k is None or not plate_k.identified:
        _derive_plate_stiffness(ident, keys["ke"], series, stiffness)
    # Per run, the measured torque about its mean against the model's (the fit's offsets).
    measured = np.concatenate([ext[a + settle : b] - ext[a + settle : b].mean() for a, b in runs])
    tss = float(measured @ measured)
    r2 = 1.0 - float(r @ r) / tss if tss > 0 else 0.0
    ident.fits.append(
        Fit("contact dynamics (flexion torque)", r2, math.sqrt(s2), n, measured, measured - r)
    )


def _replace(ident: Identification, est: Estimate) -> None:
    """``est`` in place of an earlier estimate of its key that it identifies better, or added."""
    for i, e in enumerate(ident.estimates):
        if e.key == est.key:
            if est.identified or not e.identified:
                if e.identified or math.isfinite(e.value):
                    ident.notes.append(f"{e.key}: {e.method}: {e.value:.4g} {e.unit} ({e.why})")
                ident.estimates[i] = est
            return
    ident.add(est)


def _plate_not_separated(
    ident: Identification,
    keys: dict[str, tuple[str, str]],
    series: Estimate,
    stiffness: float,
    method: str,
    why: str,
) -> None:
    for name in ("ke", "de"):
        ident.add(_missing(*keys[name], method, why))
    _derive_plate_stiffness(ident, keys["ke"], series, stiffness)


def _derive_plate_stiffness(
    ident: Identification, key: tuple[str, str], series: Estimate, stiffness: float
) -> None:
    """Without the split, the plant file gets the plate stiffness that gives the measured
    series stiffness with its transmission stiffness (derived, not identified)."""
    ks = series.value
    split = 1.0 / ks - 1.0 / stiffness if ks > 0 else -1.0
    if series.identified and split > 0:
        ident.derived.append(
            Estimate(
                key[0],
                1.0 / split,
                math.nan,
                math.nan,
                key[1],
                f"derived: series stiffness {ks:.4g} N·mm/deg with the transmission's "
                f"{stiffness:.4g} N·mm/deg",
                False,
                "not identified",
            )
        )


def identify(data: CycleData, defaults: PlantParams | None = None) -> Identification:
    """Estimate every parameter the log's excitation supports; see the module docstring."""
    defaults = defaults or PlantParams()
    if data.cycles < MIN_CYCLES:
        raise IdentifyError(
            f"{', '.join(data.source)}: {data.cycles} answered cycles while ENABLED; "
            f"identification needs at least {MIN_CYCLES} ({MIN_CYCLES * data.period_s:g} s)"
        )
    ident = Identification()
    sens = defaults.sensors
    lsb = sens.torque_lsb_nmm
    # 1. The delay: the alignment that explains the motor side best (tried on actuator 1 and 2).
    scores: list[tuple[float, int]] = []
    for d in range(MAX_DELAY_CYCLES + 1):
        pp = _prepare(data, d)
        rho = _rho_only(pp)
        free = pp.valid & ~_contact_mask(pp)
        lag = defaults.actuator1.current_lag_s
        r2s = [
            f.r2
            for i in (0, 1)
            if (f := _motor_side(pp, i, rho, (0.0, 0.0), lag, free, (0.5,), instrument=False))
        ]
        if r2s:
            scores.append((float(np.mean(r2s)), d))
    if not scores:
        raise IdentifyError(
            f"{', '.join(data.source)}: no free-space motion (actuator velocity above "
            f"{MIN_SLIDE_DEG_S} deg/s away from contact): nothing dynamic can be identified; "
            "run scenarios/identification_friction.yaml"
        )
    scores.sort(reverse=True)
    delay = scores[0][1]
    second = scores[1][0] if len(scores) > 1 else -math.inf
    ident.add(
        Estimate(
            "sensors.delay_cycles",
            float(delay),
            float(delay),
            float(delay),
            "cycles",
            "grid search on the friction regression's R²",
            scores[0][0] > second,
            "" if scores[0][0] > second else "no delay fits better than another",
        )
    )
    pp = _prepare(data, delay)
    # 2. Sensor chain, offsets, gravity (rest windows).
    rho = _sensor_chain(pp, ident, lsb)
    off1, off2, amp, orient = _gravity_offsets(pp, ident)
    offsets = (off1, off2)
    grav = (amp, orient)
    free = pp.valid & ~_contact_mask(pp, offsets, grav)
    # In contact, only where flexion holds still or moves one way (the ramp into the plate):
    # the load-dependent friction shows where the press is steady. Flexion going back and forth
    # in contact (a torque chirp) is the contact dynamics' data: there the actuators stick and
    # slip through fast reversals that the friction model's sign(w) does not follow (Coulomb
    # friction 13 % high in a ground truth).
    pressing = pp.valid & ~free & ~_flexion_reversing(pp.joint_deg, pp.dt)
    # 3. Motor side per actuator.
    for i, name in ((0, "actuator1"), (1, "actuator2")):
        act = defaults.actuator1 if i == 0 else defaults.actuator2
        fit = _motor_side(pp, i, rho, offsets, act.current_lag_s, free, contact=pressing)
        if fit is None:
            why = (
                f"{name} never slides above {MIN_SLIDE_DEG_S} deg/s for 500 cycles in free "
                "space; move it alone (theta1 = ±theta2, scenarios/identification_friction.yaml)"
            )
            for k, unit in _MOTOR_KEYS:
                ident.add(_missing(f"{name}.{k}", unit, "motor-side OLS", why))
            continue
        g, jr, fc, _ds, fv, cl = (float(v) for v in fit.beta)
        sd = np.sqrt(np.diag(fit.cov))
        m = "motor-side regression (OLS in free space, IV in contact), low-passed regressors"
        ident.add(_est(f"{name}.torque_gain", g, float(sd[0]), "1", m))
        ident.add(_est(f"{name}.rotor_inertia_nmm_s2_per_deg", jr, float(sd[1]), "N·mm·s²/deg", m))
        ident.add(_est(f"{name}.coulomb_friction_nmm", fc, float(sd[2]), "N·mm", m))
        rates, brk = _breakaways(pp, i, offsets, act.current_lag_s, g, cl, free)
        fs = _stiction(rates, brk)
        if fs is not None:
            ident.add(
                _est(
                    f"{name}.static_friction_nmm",
                    fs[0],
                    fs[1],
                    "N·mm",
                    f"{brk.size} breakaways from rest at {rates.min():.0f}-{rates.max():.0f} "
                    "N·mm/s, extrapolated to zero torque rate (the encoder's creep bias)",
                )
            )
        else:
            ident.add(
                _missing(
                    f"{name}.static_friction_nmm",
                    "N·mm",
                    "breakaways from rest",
                    f"{brk.size} breakaway(s) from a rest of {BREAKAWAY_REST_CYCLES} cycles at "
                    f"torque rates up to {MAX_BREAKAWAY_RATE_NMM_S:g} N·mm/s in free space; "
                    f"{MIN_BREAKAWAYS} at different rates needed: run "
                    "scenarios/identification_stribeck.yaml",
                )
            )
        ident.add(_est(f"{name}.viscous_nmm_per_deg_s", fv, float(sd[4]), "N·mm/(deg/s)", m))
        ident.add(_est(f"{name}.load_friction_coeff", cl, float(sd[5]), "1", m))
        ident.add(
            _stribeck(
                pp, f"{name}.stribeck_velocity_deg_s", i, offsets, act.current_lag_s, fit, free
            )
        )
        ident.fits.append(
            Fit(
                f"{name} transmission torque",
                fit.r2,
                float(fit.resid.std()),
                fit.samples,
                fit.measured,
                fit.predicted,
            )
        )
    for name in ("actuator1", "actuator2"):
        act = defaults.actuator1 if name == "actuator1" else defaults.actuator2
        coulomb = ident.get(f"{name}.coulomb_friction_nmm")
        stiction = ident.get(f"{name}.static_friction_nmm")
        if coulomb is not None and coulomb.identified and not (stiction and stiction.identified):
            margin = act.static_friction_nmm - act.coulomb_friction_nmm
            if stiction is not None and math.isfinite(stiction.value):
                value = max(stiction.value, coulomb.value)
                method = "derived: the breakaway estimate (at least the Coulomb friction)"
            else:
                value = coulomb.value + margin
                method = (
                    f"derived: identified Coulomb friction + the default stiction margin "
                    f"{margin:.3g} N·mm"
                )
            ident.derived.append(
                Estimate(
                    f"{name}.static_friction_nmm",
                    value,
                    math.nan,
                    math.nan,
                    "N·mm",
                    method,
                    False,
                    "not identified",
                )
            )
    g1, g2 = ident.get("actuator1.torque_gain"), ident.get("actuator2.torque_gain")
    if g1 and g2 and g1.identified and g2.identified:
        ratio = g2.value / g1.value
        rel = math.hypot((g1.ci_high - g1.value) / g1.value, (g2.ci_high - g2.value) / g2.value)
        ident.notes.append(
            f"torque-gain ratio actuator2/actuator1 = {ratio:.4f} (±{rel * ratio:.4f})"
        )
    # 4. Link side per joint: link inertia and transmission stiffness.
    stiffness = defaults.transmission.flexion_stiffness_nmm_per_deg
    for j, dof in ((0, "abduction"), (1, "flexion")):
        res = _link_side(pp, j, rho, offsets, grav, free)
        jkey = f"joint.{dof}_link_inertia_nmm_s2_per_deg"
        kkey = f"transmission.{dof}_stiffness_nmm_per_deg"
        if res is None:
            why_missing = f"no free-space {dof} motion in the log"
            ident.add(_missing(jkey, "N·mm·s²/deg", "link-side IV", why_missing))
            ident.add(_missing(kkey, "N·mm/deg", "link-side IV", why_missing))
            continue
        beta, cov, _, _ = res
        jl = float(beta[0])
        ident.add(_est(jkey, jl, math.sqrt(cov[0, 0]), "N·mm·s²/deg", "link-side IV"))
        coef = -float(beta[1])
        if coef > 0:
            k_deg = jl / coef
            sd_k = k_deg * math.hypot(math.sqrt(cov[0, 0]) / jl, math.sqrt(cov[1, 1]) / coef)
            est = _est(kkey, k_deg, sd_k, "N·mm/deg", "link-side IV")
            # Shown, never written: in ground-truth runs this estimate was off by up to 44 %
            # with an interval that excluded the truth.
            est.identified = False
            est.why = (
                f"estimate {k_deg:.4g} N·mm/deg (95 % {est.ci_low:.4g} .. {est.ci_high:.4g}) "
                "not used: without a link-side encoder the compliance shows only through the "
                "torque's second derivative, (J_l/K)·ω² of the inertial torque (a few per cent "
                "below 10 Hz), so the bus pins it down only weakly (off by up to 44 % in "
                "ground-truth runs); kept at its default"
            )
        else:
            est = _missing(
                kkey,
                "N·mm/deg",
                "link-side IV",
                "the link's compliance term has the wrong sign: not excited",
            )
        ident.add(est)
        if j == 1 and est.identified:
            stiffness = est.value
    # 5. Contact.
    _contact(pp, rho, offsets, grav, stiffness, defaults, ident)
    _within_bounds(ident, defaults)
    return ident


def _within_bounds(ident: Identification, defaults: PlantParams) -> None:
    """An estimate outside its parameter's declared bounds (a negative stiffness, say) is
    not identified, whatever its interval: the data did not excite what the model needs."""
    from firmware_emulator.params import PlantParamsError, load_plant_params

    base = defaults.model_dump()

    def merged(extra: list[Estimate]) -> dict[str, Any]:
        d = copy.deepcopy(base)
        for e in [*extra, *ident.derived]:
            *path, leaf = e.key.split(".")
            node = d
            for p in path:
                node = node[p]
            node[leaf] = round(e.value) if leaf == "delay_cycles" else e.value
        return d

    try:
        load_plant_params(merged(ident.identified()))
        return  # all of them together are a valid plant
    except PlantParamsError:
        pass
    for e in ident.identified():  # find the ones that are not
        try:
            load_plant_params(merged([e]))
        except PlantParamsError as exc:
            e.identified = False
            e.why = f"outside the parameter's declared bounds ({str(exc).splitlines()[0]})"


_MOTOR_KEYS = (
    ("torque_gain", "1"),
    ("rotor_inertia_nmm_s2_per_deg", "N·mm·s²/deg"),
    ("coulomb_friction_nmm", "N·mm"),
    ("static_friction_nmm", "N·mm"),
    ("viscous_nmm_per_deg_s", "N·mm/(deg/s)"),
    ("load_friction_coeff", "1"),
)


def _rho_only(pp: _Prepared) -> float:
    scratch = Identification()
    return _sensor_chain(pp, scratch, 0.0)


def _flexion_reversing(joint_deg: F64, dt: float) -> B:
    """Samples where flexion leads the motion (faster than abduction and over
    ``MIN_SLIDE_DEG_S``) and goes back and forth within ±``REVERSAL_HALF_CYCLES``: its path
    there is more than 1.25x its net move."""
    sm, d1, _d2 = _sg_kernels(SG_HALF, SG_ORDER, dt)
    v = np.abs(np.nan_to_num(np.column_stack([_apply(d1, joint_deg[:, j]) for j in (0, 1)])))
    ps = np.nan_to_num(_apply(sm, joint_deg[:, 1]))
    h = REVERSAL_HALF_CYCLES
    path = np.convolve(np.abs(np.diff(ps, prepend=ps[0])), np.ones(2 * h + 1), mode="same")
    net = np.abs(np.roll(ps, -h) - np.roll(ps, h))
    return (v[:, 1] > MIN_SLIDE_DEG_S) & (v[:, 1] > v[:, 0]) & (path > 1.25 * net)


def _contact_mask(
    pp: _Prepared, offsets: tuple[float, float] = (0.0, 0.0), grav: tuple[float, float] = (0.0, 0.0)
) -> B:
    """Cycles near contact: flexion torque beyond gravity (any gravity, before it is known)."""
    q2 = pp.joint_deg[:, 1]
    amp, orient = grav
    ext = pp.torque[:, 1] - offsets[1] - amp * np.cos(np.radians(q2 + orient))
    limit = CONTACT_NMM if amp else GRAVITY_BOUND_NMM
    near = np.nan_to_num(ext) > limit
    return _near(near, 100, pp.segments)


#: Parameters judged absolutely against a ground truth: their truth can be near zero.
ABSOLUTE_KEYS = frozenset(
    {
        "sensors.torque_offset1_nmm",
        "sensors.torque_offset2_nmm",
        "gravity.orientation_deg",
        "sensors.torque_drift1_nmm_per_s",
        "sensors.torque_drift2_nmm_per_s",
    }
)
#: Abduction's torque-sensor offset is checked against a truth within this many of its 95 %
#: interval's half-widths: a bound from the noise, as the truth can be 0 (no relative bound
#: applies) and the rest windows' noise alone (standard error ~0.1 N·mm without a drift term,
#: 0.2 with one) is 20-40 % of the default 0.5 N·mm.
OFFSET_BOUND_HALF_WIDTHS = 3.0
#: Move factors of ``perturbed``: 20-50 % away, alternately up and down.
PERTURBATION = (1.35, 0.7, 1.25, 0.75, 1.45, 0.8, 1.3, 0.65)


def perturbed(base: PlantParams, keys: list[str]) -> PlantParams:
    """``base`` with each of ``keys`` moved 20-50 % (``PERTURBATION``, in turn): a ground truth.

    Integers move by at least one step, a parameter that is off (0) is switched on at a
    typical value, near-zero quantities (``ABSOLUTE_KEYS``) stay; stiction is kept at least
    15 % above Coulomb friction so the plant stays consistent.
    """
    d = base.model_dump()
    on_value = {"sensors.torque_cutoff_hz": 30.0, "sensors.delay_cycles": 2}
    for n, key in enumerate(k for k in keys if k not in ABSOLUTE_KEYS):
        *path, leaf = key.split(".")
        node = d
        for p in path:
            node = node[p]
        v, f = node[leaf], PERTURBATION[n % len(PERTURBATION)]
        if isinstance(v, bool):
            continue
        if not v:
            node[leaf] = on_value.get(key, v)
        elif isinstance(v, int):
            node[leaf] = max(v + 1, round(v * f))
        else:
            node[leaf] = v * f
    for a in ("actuator1", "actuator2"):
        if d[a]["static_friction_nmm"] < 1.15 * d[a]["coulomb_friction_nmm"]:
            d[a]["static_friction_nmm"] = 1.3 * d[a]["coulomb_friction_nmm"]
    from firmware_emulator.params import load_plant_params

    return load_plant_params(d)
