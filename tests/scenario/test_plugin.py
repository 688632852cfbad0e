"""The pytest plugin: scenarios as test items, failures in the bench's terms."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "scenarios" / "glass_plate_contact.yaml").read_text()


@pytest.mark.slow
def test_plugin_collects_and_runs_the_shipped_scenarios(pytester):
    res = pytester.runpytest(
        str(ROOT / "scenarios"),
        "--hil-duration=0.05",
        "--hil-mode=lockstep",  # collection and verdicts, not this machine's load
        f"--hil-out={pytester.path / 'runs'}",
        "-p",
        "no:cacheprovider",
    )
    res.assert_outcomes(passed=len(list((ROOT / "scenarios").glob("*.yaml"))))


def test_plugin_reports_a_failing_scenario_naming_the_check(pytester):
    pytester.makefile(
        ".yaml",
        too_strict=PAPER.replace(
            "joint1_position_rmse_deg: 0.05", "joint1_position_rmse_deg: 0.0001"
        ).replace("name: glass_plate_contact", "name: too_strict"),
    )
    res = pytester.runpytest(f"--hil-out={pytester.path / 'runs'}", "-p", "no:cacheprovider")
    res.assert_outcomes(failed=1)
    out = res.stdout.str()
    assert "tracking.joint1_position_rmse_deg" in out and "limit 0.0001" in out
    assert "recording:" in out and "trace.rrd" in out


def test_plugin_fails_an_invalid_scenario_at_collection(pytester):
    pytester.makefile(".yaml", broken=PAPER.replace("duration_s: 3.0", "duration_s: -3"))
    res = pytester.runpytest("-p", "no:cacheprovider")
    res.assert_outcomes(errors=1)
    assert "duration_s: Input should be greater than 0" in res.stdout.str()


def test_plugin_leaves_other_yaml_alone(pytester):
    pytester.makefile(".yaml", config="key: value\nlist: [1, 2]\n")
    res = pytester.runpytest("-p", "no:cacheprovider")
    assert res.ret == 5  # nothing collected


BROKEN_YAML = "name: broken_scenario\nduration_s: 1.0\nreference: {abduction: [hold_deg: 0.0\n"


def test_a_yaml_syntax_error_in_a_scenario_like_file_is_a_collection_error(pytester):
    # not in a folder named scenarios/, not named on the command line: the keys give it away
    pytester.mkdir("experiments")
    (pytester.path / "experiments" / "mine.yaml").write_text(BROKEN_YAML)
    res = pytester.runpytest("-p", "no:cacheprovider")
    res.assert_outcomes(errors=1)
    out = res.stdout.str()
    assert "mine.yaml" in out and "Traceback" not in out


def test_a_yaml_syntax_error_named_on_the_command_line_is_a_collection_error(pytester):
    f = pytester.path / "odd.yaml"
    f.write_text("just: [unclosed\n")
    res = pytester.runpytest(str(f), "-p", "no:cacheprovider")
    res.assert_outcomes(errors=1)


def test_other_broken_yaml_is_still_left_alone(pytester):
    pytester.makefile(".yaml", config="just: [unclosed\n")
    res = pytester.runpytest("-p", "no:cacheprovider")
    assert res.ret == 5  # nothing collected, no error


def test_hil_set_and_hil_seed_override_every_scenario(pytester):
    pytester.makefile(".yaml", paper=PAPER)
    out = pytester.path / "runs"
    res = pytester.runpytest(
        "--hil-duration=0.05",
        "--hil-seed=7",
        "--hil-set",
        "controller.gains.kp_nmm_per_deg=120",
        f"--hil-out={out}",
        "-p",
        "no:cacheprovider",
    )
    res.assert_outcomes(passed=1)
    (report,) = out.glob("*/report.json")
    rep = json.loads(report.read_text())
    assert rep["seed"] == 7


def test_a_bad_hil_set_is_a_collection_error_naming_the_key(pytester):
    pytester.makefile(".yaml", paper=PAPER)
    res = pytester.runpytest(
        "--hil-set", "controller.gains.kp_nm_per_deg=1", "-p", "no:cacheprovider"
    )
    res.assert_outcomes(errors=1)
    assert "did you mean controller.gains.kp_nmm_per_deg?" in res.stdout.str()
