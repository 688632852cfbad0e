"""The compiled plant step (firmware_emulator/_plantc.c) gives the Python reference's floats.

Bit for bit: every float of every state is compared by its IEEE bit pattern (so -0.0 and
0.0 differ, and a NaN equals only the same NaN), over random states, commands and
parameters within their declared bounds, both plants, every ablation switch. These tests
pass on an install without the extension (the comparisons skip), but
``test_this_install_built_the_compiled_plant`` fails where a compiler was there and the
build still fell back, so CI cannot lose the kernel silently.
"""

from __future__ import annotations

import importlib.util
import os
import struct
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as hs
from kernel_runs import compiler_here, scenario_digest

from firmware_emulator import plant
from firmware_emulator.params import PlantParams, load_plant_params
from firmware_emulator.plant import PlantState, initial_state, reference_step
from hil_bench.core.declared import describe
from hil_bench.core.kernel_choice import PLANT_KERNEL_ENV
from hil_bench.core.transmission import JOINT_RANGE_DEG

ROOT = Path(__file__).resolve().parents[2]


def _compiled() -> ModuleType | None:
    try:
        from firmware_emulator import _plantc
    except ImportError:
        return None
    return _plantc


PLANTC = _compiled()
needs_c = pytest.mark.skipif(PLANTC is None, reason="firmware_emulator._plantc is not built here")


def _c_step(
    state: PlantState, cmd: tuple[float, float], enabled: bool, dt_s: float, p: PlantParams
) -> PlantState:
    assert PLANTC is not None
    kp = plant._kernel_params(p, PLANTC.PARAM_NAMES)
    out: PlantState = PLANTC.step(state, cmd, enabled, dt_s, kp, PlantState)
    return out


def _bits(value: Any) -> Any:
    """A state's fields with each float as its bit pattern (and bools kept apart from 0/1)."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    return tuple(_bits(getattr(value, f)) for f in value.__dataclass_fields__)


def _outcome(fn: Any, *args: Any) -> Any:
    try:
        return _bits(fn(*args))
    except (ValueError, OverflowError) as exc:  # math.cos(inf) raises in both kernels
        return type(exc).__name__


# -- parameters within their declared bounds ------------------------------------------------

#: Plant keys the step reads (sensors, initial and substeps are drawn apart).
_ROWS = [
    r
    for r in describe(PlantParams)
    if not r["key"].startswith(("sensors.", "initial.")) and r["key"] != "substeps"
]


#: Keys that set ``max_substep_s``: anywhere in their bounds (an inertia of 1e-300) would ask
#: for astronomically many sub-steps, in either kernel.
_SETS_SUBSTEP = ("inertia", "stiffness", "damping")


def _value(row: dict[str, Any]) -> hs.SearchStrategy[Any]:
    if isinstance(row["default"], bool):
        return hs.booleans()
    b = row["bounds"]
    lo = b.get("ge", b.get("gt"))
    hi = b.get("le", b.get("lt"))
    default = float(row["default"])
    # Around the default (a plant that runs) or at the bounds (stops, ablations at 0).
    near = hs.floats(0.25, 4.0).map(lambda f: min(hi, max(lo, default * f)))
    edges = [v for v in (lo, hi, 0.0) if lo <= v <= hi and not (v == lo and "gt" in b)]
    choices = [hs.just(default), near, hs.sampled_from(edges)]
    if not any(word in row["key"] for word in _SETS_SUBSTEP):
        anywhere = hs.floats(lo, hi, exclude_min="gt" in b)
        choices += [
            anywhere,
            anywhere.map(lambda v: min(hi, max(lo, v * (1.0 + 1e-9)))),
        ]  # not round
    return hs.one_of(*choices)


@hs.composite
def plant_params(draw: hs.DrawFn) -> PlantParams:
    flat = {r["key"]: draw(_value(r)) for r in _ROWS}
    for a in ("actuator1", "actuator2"):
        fs, fc = flat[f"{a}.static_friction_nmm"], flat[f"{a}.coulomb_friction_nmm"]
        flat[f"{a}.static_friction_nmm"], flat[f"{a}.coulomb_friction_nmm"] = (
            max(fs, fc),
            min(fs, fc),
        )
    nested: dict[str, Any] = {"substeps": draw(hs.integers(10, 40))}
    for key, value in flat.items():
        section, name = key.split(".")
        nested.setdefault(section, {})[name] = value
    return load_plant_params(nested)


@hs.composite
def plant_states(draw: hs.DrawFn, p: PlantParams) -> PlantState:
    """At rest somewhere (in the stops, on the plate), or moving with arbitrary internals."""
    (lo1, hi1), (lo2, hi2) = JOINT_RANGE_DEG
    q = (draw(hs.floats(lo1 - 1.0, hi1 + 1.0)), draw(hs.floats(lo2 - 1.0, hi2 + 1.0)))
    rest = initial_state(p, q)
    if draw(hs.booleans()):
        return rest
    pair = hs.tuples(hs.floats(-300.0, 300.0), hs.floats(-300.0, 300.0))
    dp = draw(hs.tuples(hs.floats(-0.5, 0.5), hs.floats(-0.5, 0.5)))
    return PlantState(
        t_s=draw(hs.floats(0.0, 10.0)),
        joint_deg=q,
        joint_vel_deg_s=draw(pair),
        motor_torque_nmm=draw(pair),
        link_torque_nmm=draw(pair),
        contact_nmm=0.0,
        in_contact=draw(hs.booleans()),
        contact_anchor_deg=q[0] + draw(hs.floats(-1.0, 1.0)),
        friction_nmm=draw(hs.tuples(hs.floats(-30.0, 30.0), hs.floats(-30.0, 30.0))),
        actuator_stuck=draw(hs.tuples(hs.booleans(), hs.booleans())),
        actuator_deg=(rest.actuator_deg[0] + dp[0], rest.actuator_deg[1] + dp[1]),
        actuator_vel_deg_s=draw(pair),
    )


_command = hs.floats(-1200.0, 1200.0) | hs.sampled_from([0.0, -0.0, 750.0, -5000.0, 5000.0])
_drives = hs.lists(
    hs.tuples(
        hs.tuples(_command, _command),
        hs.booleans() | hs.just(True),
        hs.sampled_from([0.001, 0.001, 0.0005, 0.0037]),  # the last needs more sub-steps
        hs.integers(1, 12),  # steps held
    ),
    min_size=1,
    max_size=4,
)


@needs_c
@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(hs.data())
def test_compiled_step_is_the_reference_bit_for_bit(data: hs.DataObject) -> None:
    p = data.draw(plant_params())
    state = data.draw(plant_states(p))
    event("compliant" if p.transmission.enabled else "rigid")
    ref = c = state
    seen: set[str] = set()
    for cmd, enabled, dt_s, n in data.draw(_drives):
        for _ in range(n):
            r_out = _outcome(reference_step, ref, cmd, enabled, dt_s, p)
            c_out = _outcome(_c_step, c, cmd, enabled, dt_s, p)
            assert c_out == r_out
            if isinstance(r_out, str):
                event(f"both raised {r_out}")
                return
            ref = reference_step(ref, cmd, enabled, dt_s, p)
            c = _c_step(c, cmd, enabled, dt_s, p)
            seen |= {"in contact"} if ref.in_contact else set()
            seen |= {"sliding"} if not all(ref.actuator_stuck) else set()
            seen |= {"stuck"} if any(ref.actuator_stuck) else set()
            (lo1, hi1), (lo2, hi2) = JOINT_RANGE_DEG
            q1, q2 = ref.joint_deg
            seen |= {"in a stop"} if not (lo1 <= q1 <= hi1 and lo2 <= q2 <= hi2) else set()
            seen |= {"motors off"} if not enabled else set()
    for what in sorted(seen):
        event(what)


@needs_c
@pytest.mark.parametrize("rigid", [False, True])
def test_a_long_contact_run_is_the_reference_bit_for_bit(rigid: bool) -> None:
    """Seconds of stick-slip on the plate, into a stop and back: no drift builds up."""
    p = load_plant_params({"transmission": {"enabled": not rigid}})
    ref = c = initial_state(p, (0.0, 20.0))
    seen = {"contact": False, "stop": False, "slide": False}
    for k in range(4000):
        cmd = (900.0 if 1500 <= k < 2000 else -80.0 + 0.1 * (k % 400), 260.0 + (k % 97))
        ref = reference_step(ref, cmd, k % 1000 < 900, 0.001, p)
        c = _c_step(c, cmd, k % 1000 < 900, 0.001, p)
        assert _bits(c) == _bits(ref), k
        seen["contact"] |= ref.in_contact
        seen["stop"] |= ref.joint_deg[0] > JOINT_RANGE_DEG[0][1]
        seen["slide"] |= not all(ref.actuator_stuck)
    assert all(seen.values()), seen


@pytest.mark.skipif(not compiler_here(), reason="no C compiler or Python headers here")
def test_this_install_built_the_compiled_plant() -> None:
    """With a compiler the install builds the kernel (the Extension is optional, so a broken
    build would otherwise pass unnoticed), and it is the one ``step`` runs unless forced off."""
    assert importlib.util.find_spec("firmware_emulator._plantc") is not None
    assert PLANTC is not None
    forced = os.environ.get(PLANT_KERNEL_ENV, "").strip().lower() == "python"
    assert ("python" if forced else "c") == plant.PLANT_KERNEL


# -- the kernel choice, seen from outside ---------------------------------------------------


@needs_c
@pytest.mark.slow
@pytest.mark.crossprocess
def test_paper_scenario_trace_and_metrics_are_the_same_with_either_kernel() -> None:
    """The whole paper scenario (3 s lock-step), Python reference vs C: identical trace and
    report metrics (sha256 of both), and the report says which kernel ran."""
    py, c = scenario_digest(PLANT_KERNEL_ENV, "python"), scenario_digest(PLANT_KERNEL_ENV, "c")
    assert (py["plant"], py["report_plant"]) == ("python", "python")
    assert (c["plant"], c["report_plant"]) == ("c", "c")
    assert py["rows"] == c["rows"] == 3000
    assert c["digest"] == py["digest"]


# A bad HIL_BENCH_PLANT_KERNEL: tests/bus/test_codec_kernel.py, with the codec's variable.


def test_the_marshalled_parameters_follow_the_names() -> None:
    """A changed parameter reaches the kernel: each listed key path moves its own entry."""
    if PLANTC is None:
        pytest.skip("firmware_emulator._plantc is not built here")
    names = PLANTC.PARAM_NAMES
    base = load_plant_params(None)
    kp = plant._kernel_params(base, names)
    assert len(kp) == 5 + len(names)
    for i, name in enumerate(names):
        *sections, key = name.split(".")
        old = base
        for part in [*sections, key]:
            old = getattr(old, part)
        new: Any = (
            (not old)
            if isinstance(old, bool)
            else (old + 1 if isinstance(old, int) else (old * 0.9 if old else 1.0))
        )
        over: dict[str, Any] = {key: new} if not sections else {sections[0]: {key: new}}
        kp2 = plant._kernel_params(load_plant_params(over), names)
        moved = {j for j in range(len(kp)) if kp2[j] != kp[j]}
        assert 5 + i in moved, name
        assert moved <= {4, 5 + i}, (name, moved)  # only it (and maybe max_substep_s)
