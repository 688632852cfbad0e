"""The desired torque's profile after the ramp (``contact.then``): steps, sines and chirps."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
from click.testing import CliRunner
from test_control_step import run

from hil_bench.cli import main
from hil_bench.control import ControllerParamsError, load_controller_params
from hil_bench.control.torque import profile_offset
from hil_bench.scenario.schema import ScenarioError, load_scenario_text

PROFILE = [
    {"offset_nmm": -20.0, "duration_s": 0.010},
    {"sine_amplitude_nmm": 30.0, "sine_frequency_hz": 25.0, "duration_s": 0.040},
    {"chirp_amplitude_nmm": 40.0, "chirp_from_hz": 10.0, "chirp_to_hz": 50.0, "duration_s": 0.04},
]


def test_the_desired_torque_follows_the_profile_after_the_ramp_then_the_target() -> None:
    p = load_controller_params({"contact": {"target_nmm": 200.0, "ramp_s": 0.02, "then": PROFILE}})
    _, outputs, events, _ = run(p, [0.0, 40.0] + [200.0] * 150)
    assert [e.kind for e in events] == ["switch"]
    td = [o.torque_desired_nmm[1] for o in outputs[1:]]  # from the switch cycle on
    ramp = 20
    assert td[ramp - 1] < 200.0 and td[ramp] == pytest.approx(180.0)  # the step, after the ramp
    assert all(v == pytest.approx(180.0) for v in td[ramp : ramp + 10])
    sine = td[ramp + 10 : ramp + 50]
    # 25 Hz at 1 kHz: a quarter period is 10 cycles, so the peak is the amplitude exactly
    assert sine[0] == pytest.approx(200.0) and sine[10] == pytest.approx(230.0)
    assert sine[30] == pytest.approx(170.0)
    chirp = td[ramp + 50 : ramp + 90]
    assert max(chirp) == pytest.approx(240.0, abs=0.5) and min(chirp) == pytest.approx(160, abs=0.5)

    # the chirp speeds up: more zero crossings of T_d - target in its second half
    def crossings(xs: list[float]) -> int:
        return sum((a - 200.0) * (b - 200.0) < 0 for a, b in itertools.pairwise(xs))

    assert crossings(chirp[20:]) > crossings(chirp[:20])
    assert all(v == pytest.approx(200.0) for v in td[ramp + 90 :])  # the target again


def test_a_chirp_sweeps_its_band_linearly() -> None:
    seg = ((0.0, 2.0, 0.0, 1.0, 1.0, 10.0),)  # 1 Hz + 10 Hz/s: 21 Hz at 2 s
    # the phase is 2π (f0 τ + sweep τ²/2): at τ = 1 s that is 2π·6, a zero; a quarter cycle of
    # the 11 Hz instantaneous frequency later it is at its peak
    assert profile_offset(1.0, seg) == pytest.approx(0.0, abs=1e-9)
    assert profile_offset(1.0 + 0.25 / 11.0, seg) == pytest.approx(1.0, abs=2e-3)
    assert profile_offset(-0.1, seg) == 0.0 and profile_offset(2.0, seg) == 0.0


def test_the_profile_plays_on_abduction_when_abduction_is_the_torque_dof() -> None:
    p = load_controller_params(
        {
            "contact": {
                "torque_dof": "abduction",
                "target_nmm": 100.0,
                "ramp_s": 0.0,
                "then": PROFILE,
            }
        }
    )
    theta = (0.0, 26.0)
    _, outputs, _, _ = run(p, [0.0] * 20, theta=theta, abduction_text=100.0)
    td = [o.torque_desired_nmm for o in outputs]
    assert td[0][0] == pytest.approx(80.0) and td[5][0] == pytest.approx(80.0)
    assert all(t[1] == 0.0 for t in td)


@pytest.mark.parametrize(
    ("segment", "key", "message"),
    [
        (
            {"chirp_amplitude_nmm": 1400.0, "chirp_from_hz": 1, "chirp_to_hz": 30, "duration_s": 1},
            "then.0.chirp_amplitude_nmm",
            "outside ±1500",
        ),
        (
            {"sine_amplitude_nmm": 195.0, "sine_frequency_hz": 5, "duration_s": 1},
            "then.0.sine_amplitude_nmm",
            "let go of the contact",
        ),
        ({"offset_nmm": -400.0, "duration_s": 1}, "then.0.offset_nmm", "let go of the contact"),
        (
            {"chirp_amplitude_nmm": 10.0, "chirp_from_hz": 1, "chirp_to_hz": 300, "duration_s": 1},
            "then.0.chirp_to_hz",
            "less than or equal to 100",
        ),
        ({"sine_amplitude_nmm": 10.0, "sine_frequency_hz": 5}, "then.0.duration_s", "missing"),
    ],
)
def test_a_bad_profile_names_file_line_and_key(segment: dict, key: str, message: str) -> None:
    text = (
        "name: x\nduration_s: 1\ncontroller:\n  contact:\n    target_nmm: 200\n    then:\n"
        f"      - {segment}\n"
    ).replace("'", "")
    with pytest.raises(ScenarioError) as exc:
        load_scenario_text(text, source="bad.yaml")
    lines = str(exc.value).splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"bad.yaml:7: controller.contact.{key}: "), lines[0]
    assert message in lines[0]
    with pytest.raises(ControllerParamsError, match=key.replace(".", r"\.")):
        load_controller_params({"contact": {"target_nmm": 200.0, "then": [segment]}})


def test_the_cli_refuses_a_bad_profile_in_one_line_with_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\nduration_s: 1\ncontroller:\n  contact:\n    target_nmm: 200\n    then:\n"
        "      - {sine_amplitude_nmm: 250, sine_frequency_hz: 5, duration_s: 1}\n"
    )
    r = CliRunner().invoke(main, ["validate", str(bad)])
    assert r.exit_code == 2
    assert "Traceback" not in r.output
    assert f"{bad}:7: controller.contact.then.0.sine_amplitude_nmm:" in r.output


def test_params_lists_the_profile() -> None:
    r = CliRunner().invoke(main, ["params"])
    assert r.exit_code == 0
    row = next(line for line in r.output.splitlines() if line.startswith("controller.contact.then"))
    assert "chirp_from_hz" in row and "sine_amplitude_nmm" in row


def test_an_empty_profile_is_the_constant_target() -> None:
    a = load_controller_params({"contact": {"ramp_s": 0.0}})
    b = load_controller_params({"contact": {"ramp_s": 0.0, "then": []}})
    ta = [o.torque_desired_nmm[1] for o in run(a, [0.0, 40.0] + [300.0] * 20)[1]]
    tb = [o.torque_desired_nmm[1] for o in run(b, [0.0, 40.0] + [300.0] * 20)[1]]
    assert ta == tb and ta[-1] == 300.0


def test_with_a_profile_the_torque_error_is_against_the_desired_torque_and_overshoot_unmeasured(
    tmp_path: Path,
) -> None:
    """Review: with ``contact.then`` the report still compared the measured torque with the
    constant target, so the commanded chirp counted as joint 2 tracking error (and its
    lag behind the chirp did not), and the chirp's +50 as 25 % overshoot."""
    import numpy as np

    from hil_bench.run.runner import RunOptions, run_scenario
    from hil_bench.scenario.schema import load_scenario

    root = Path(__file__).parents[2]
    sc = load_scenario(root / "scenarios" / "identification_contact.yaml")
    res = run_scenario(sc, RunOptions(recording=False, handle_sigint=False))
    m, sw = res.report.metrics, res.report.switch
    d = res.trace
    text2, td2 = d.column("text2_nmm"), d.column("td2_nmm")
    ev = next(e for e in sw.events if e.to_mode == "torque")
    switch = int(np.argmin(np.abs(d.column("t_s") - ev.t_s)))
    start = switch + round(sc.host.torque_window_after_switch_s / (sc.period_us * 1e-6))
    err_desired = td2[start:] - text2[start:]
    err_target = sc.controller.contact.target_nmm - text2[start:]
    rmse = float(np.sqrt(np.mean(err_desired**2)))
    rmse_vs_target = float(np.sqrt(np.mean(err_target**2)))
    assert m["joint2_torque_rmse_nmm"] == pytest.approx(rmse)
    assert abs(rmse - rmse_vs_target) > 1.0  # the two readings differ on this run (25.7, 20.4)
    assert sw.overshoot_pct is None and sw.settling_time_s is None


def test_overshoot_and_settling_expectations_are_refused_with_a_profile() -> None:
    text = """
name: p
duration_s: 1.0
controller:
  contact: {target_nmm: 200, ramp_s: 0.1, then: [{offset_nmm: 10, duration_s: 0.1}]}
reference:
  flexion: [{from_deg: 15, to_deg: 40, speed_deg_s: 20}]
expect:
  switch: {max_overshoot_pct: 20}
"""
    with pytest.raises(ScenarioError, match=r"expect\.switch\.max_overshoot_pct.*constant target"):
        load_scenario_text(text, "p.yaml")


CUT = """
name: cut
duration_s: 2.0
controller:
  contact:
    target_nmm: 200
    ramp_s: 0.1
    then:
      - {offset_nmm: 10, duration_s: 0.5}
      - {sine_amplitude_nmm: 20, sine_frequency_hz: 5, duration_s: 0.5}
      - {offset_nmm: -10, duration_s: 0.5}
reference:
  flexion: [{from_deg: 15, to_deg: 40, speed_deg_s: 20}]
"""


def test_a_profile_the_run_did_not_play_to_its_end_is_said_segment_by_segment() -> None:
    """A torque profile longer than what was left of the run was cut without a word."""
    from hil_bench.control import ControlEvent
    from hil_bench.run.assess import profile_cut

    sc = load_scenario_text(CUT, "cut.yaml")

    def switch(t: float) -> tuple[int, ControlEvent]:
        return (round(t * 1000), ControlEvent("switch", t, "flexion", "position", "torque", 50.0))

    def loss(t: float) -> tuple[int, ControlEvent]:
        return (
            round(t * 1000),
            ControlEvent("contact_loss", t, "flexion", "torque", "position", 5.0),
        )

    assert "never ran" in (profile_cut(sc, [], 2.0) or "")
    assert profile_cut(sc, [switch(0.4)], 2.0) is None  # 0.1 ramp + 1.5 s: ends at 2.0
    note = profile_cut(sc, [switch(1.0)], 2.0)  # 0.9 s of the 1.5 s profile
    assert note is not None
    assert "the run ended 0.900 s into the 1.5 s profile" in note
    assert "segment 2 of 3 ran 0.400 of its 0.5 s; segment 3 never ran" in note
    boundary = profile_cut(sc, [switch(1.4)], 2.0)  # cut as segment 2 would begin
    assert boundary is not None and "segment 1 of 3 ran whole; segments 2–3 never ran" in boundary
    note = profile_cut(sc, [switch(0.2), loss(0.5)], 2.0)
    assert note is not None and "contact was lost at 0.500 s, 0.200 s into" in note
    assert "segment 1 of 3 ran 0.200" in note and "segments 2–3 never ran" in note
    early = profile_cut(sc, [switch(1.95)], 2.0)
    assert early is not None and "before the profile began" in early
    reference = "reference:\n  flexion: [{from_deg: 15, to_deg: 40, speed_deg_s: 20}]\n"
    no_profile = load_scenario_text(CUT.split("    then:")[0] + reference, "n.yaml")
    assert profile_cut(no_profile, [switch(1.9)], 2.0) is None


def test_a_cut_profile_is_in_the_report_and_the_summary(tmp_path: Path) -> None:
    import json

    root = Path(__file__).parents[2]
    scenario = root / "scenarios" / "identification_contact.yaml"  # a 7 s profile
    r = CliRunner().invoke(main, ["run", str(scenario), "--duration", "8", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    (report,) = tmp_path.glob("*/report.json")
    notes = json.loads(report.read_text())["host"]["notes"]
    (cut,) = [n for n in notes if n.startswith("controller.contact.then: the run ended")]
    assert "of 2 ran" in cut
    assert f"note: {cut}" in r.output
