"""The comparison: the paper's table from the runs, claims, ablation identities, outputs, CLI."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
from click.testing import CliRunner
from rerun.chunk import RrdReader

from hil_bench.cli import main
from hil_bench.experiments.compare import (
    CLAIMS,
    PAPER_TABLE,
    CompareResult,
    chatter_metrics,
    fidelity_count,
    judge_claim,
    reduction_verdict,
    robustness_cases,
    robustness_document,
    run_compare,
    within_band,
)

pytestmark = [pytest.mark.slow]

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "glass_plate_contact.yaml"
# Plate at 6° (contact ≈0.3 s) and 1.2 s long: the same experiment, a quarter of the time.
SHORT = ("plant.plate.flexion_deg=6", "duration_s=1.2", "expect.switch.time_s=null")


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[CompareResult, Path]]:
    """``compare`` on the paper's scenario as it is, with the ablation, on 2 processes."""
    out = tmp_path_factory.mktemp("compare")
    strict = rr.strict_mode()
    rr.set_strict_mode(True)  # a bad archetype in the recording fails instead of warning
    try:
        result = run_compare(PAPER, out_dir=out, workers=2)
    finally:
        rr.set_strict_mode(strict)
    yield result, out


def _row(doc: dict[str, Any], key: str) -> dict[str, Any]:
    return next(r for r in doc["table"] if r["metric"] == key)


# -- the paper's scenario -----------------------------------------------------------------


def test_outputs_table_json_markdown_figure_recording(
    paper_run: tuple[CompareResult, Path],
) -> None:
    result, out = paper_run
    doc = json.loads((out / "compare.json").read_text(encoding="utf-8"))
    assert [r["metric"] for r in doc["table"]] == [m.key for m in PAPER_TABLE]
    for r, m in zip(doc["table"], PAPER_TABLE, strict=True):
        assert r["controller1"]["paper"] == m.controller1
        assert r["controller2"]["paper"] == m.controller2
        for c in ("controller1", "controller2"):
            e = r[c]["emulated"]["mean"]
            assert e is not None and e > 0
            assert r[c]["ratio"] == pytest.approx(e / r[c]["paper"])
    assert [c["claim"] for c in doc["claims"]] == [c.key for c in CLAIMS]
    assert all(
        c["verdict"] in ("reproduced", "not reproduced", "contradicted") for c in doc["claims"]
    )
    md = (out / "compare.md").read_text(encoding="utf-8")
    assert "| metric | C1 paper | C1 emulated | C1 ratio | C2 paper |" in md
    assert "| joint 1 position RMSE (deg) | 0.12 |" in md
    assert "### The paper's claims" in md and "### Ablation" in md
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"
    roots = {str(ch.entity_path).split("/")[1] for ch in RrdReader(out / "compare.rrd").stream()}
    assert {"controller1", "controller2"} <= roots
    assert set(result.outputs) == {"recording", "figure", "json", "markdown"}


def test_both_controllers_ran_on_the_same_seed_and_plant(
    paper_run: tuple[CompareResult, Path],
) -> None:
    result, _ = paper_run
    heads = [r for r in result.records if r["label"] in ("controller1", "controller2")]
    assert [r["seed"] for r in heads] == [1, 1]
    assert all(not r["aborted"] and r["switch"]["count"] >= 1 for r in heads)
    # the runs in this process (recording) and those on workers are the same runs
    assert result.runs["controller1"].report.metrics == heads[0]["metrics"]


def test_ablation_none_is_controller1_and_all_is_controller2_exactly(
    paper_run: tuple[CompareResult, Path],
) -> None:
    result, _ = paper_run
    by = {r["label"]: r for r in result.records}
    for abl, ctl in (("ablation:none", "controller1"), ("ablation:all", "controller2")):
        a, b = by[abl], by[ctl]
        assert a["overrides"] != b["overrides"]  # written differently ...
        assert a["metrics"] == b["metrics"]  # ... the same run, bit for bit
        assert a["switch"] == b["switch"]
        assert a["trace_sha256"] == b["trace_sha256"]
    assert by["ablation:none"]["trace_sha256"] != by["ablation:all"]["trace_sha256"]
    cons = result.document["ablation"]["consistency"]
    assert cons == {"none_equals_controller1": True, "all_equals_controller2": True}
    rows = [r["label"] for r in result.document["ablation"]["rows"]]
    assert rows == [
        "none",
        "+friction_compensation",
        "+torque_interpolation",
        "+handover",
        "+selection",
        "+per_actuator_mapping",
        "all",
    ]


# -- every number comes from the runs ------------------------------------------------------


def test_a_gain_change_changes_the_table() -> None:
    base = run_compare(PAPER, base_overrides=SHORT, ablation=False, workers=1).document
    soft = run_compare(
        PAPER,
        base_overrides=(*SHORT, "controller.gains.kp_nmm_per_deg=60"),
        ablation=False,
        workers=1,
    ).document
    for key in ("joint1_position_rmse_deg", "joint1_position_mae_deg"):
        for c in ("controller1", "controller2"):
            a, b = _row(base, key)[c], _row(soft, key)[c]
            assert a["paper"] == b["paper"]
            assert a["emulated"]["mean"] != b["emulated"]["mean"]
            assert a["ratio"] != b["ratio"]
    assert soft["overrides"][-1] == "controller.gains.kp_nmm_per_deg=60"


def test_seeds_give_mean_and_std() -> None:
    doc = run_compare(PAPER, seeds=2, base_overrides=SHORT, ablation=False, workers=1).document
    assert doc["seeds"] == [1, 2]
    e = _row(doc, "joint2_torque_rmse_nmm")["controller2"]["emulated"]
    assert e["n"] == 2 and len(e["values"]) == 2 and e["values"][0] != e["values"][1]
    assert e["std"] > 0
    assert isinstance(_row(doc, "joint2_torque_rmse_nmm")["distinguishable"], bool)


# -- the claims' verdicts --------------------------------------------------------------------


def test_the_papers_own_table_reproduces_its_claims() -> None:
    c1 = {m.key: m.controller1 for m in PAPER_TABLE}
    c2 = {m.key: m.controller2 for m in PAPER_TABLE}
    assert [judge_claim(c, c1, c2)["verdict"] for c in CLAIMS] == ["reproduced"] * 3


@pytest.mark.parametrize(
    ("reduction", "verdict"),
    [
        (75.0, "reproduced"),
        (65.0, "reproduced"),
        (85.0, "reproduced"),
        (95.0, "stronger"),
        (30.0, "weaker"),
        (0.0, "contradicted"),
        (-20.0, "contradicted"),
        (None, "not measured"),
    ],
)
def test_reduction_verdicts(reduction: float | None, verdict: str) -> None:
    assert reduction_verdict(reduction, (65.0, 85.0)) == verdict


def test_claim_not_reproduced_is_said_plainly() -> None:
    claim = CLAIMS[0]
    c1 = {"joint1_position_rmse_deg": 1.0, "joint1_position_mae_deg": 1.0}
    c2 = {"joint1_position_rmse_deg": 0.02, "joint1_position_mae_deg": 0.3}
    j = judge_claim(claim, c1, c2)
    assert j["verdict"] == "not reproduced" and not j["reproduced"]
    assert "RMSE 98.0 % (stronger)" in j["explanation"]
    assert "MAE 70.0 % (reproduced)" in j["explanation"]
    worse = judge_claim(
        CLAIMS[2], {"joint1_torque_variation_nmm": 40.0}, {"joint1_torque_variation_nmm": 52.0}
    )
    assert worse["verdict"] == "contradicted" and "NOT lower" in worse["explanation"]


# -- the command line ----------------------------------------------------------------------


def test_cli_compare(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = [
        "compare",
        str(PAPER),
        "--no-ablation",
        "--workers",
        "1",
        "--out",
        str(out),
        *[a for o in SHORT for a in ("--set", o)],
    ]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "joint 1 position RMSE (deg)" in res.output and "Claims:" in res.output
    assert "joint 2 torque error reduced by nearly 50 %" in res.output
    for name in ("compare.json", "compare.md", "compare.png", "compare.rrd"):
        assert (out / name).exists(), name
    md = (out / "compare.md").read_text(encoding="utf-8")
    assert "hil-bench compare" in md and "--no-ablation" in md


@pytest.mark.parametrize(
    "args",
    [
        ["--set", "controller.gains.kp_nmm_per_deg=-1"],
        ["--set", "controller.gains.nope=1"],
        ["--seeds", "0"],
    ],
)
def test_cli_compare_bad_input_exits_2(args: list[str], tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["compare", str(PAPER), "--out", str(tmp_path), *args])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output


def test_cli_compare_help_has_examples() -> None:
    res = CliRunner().invoke(main, ["compare", "--help"])
    assert res.exit_code == 0 and "Examples:" in res.output


# -- issue 11: fidelity count, fixed contact window, robustness, SNRF readings -------------


def test_the_ten_ratios_and_their_count_are_in_json_and_markdown(
    paper_run: tuple[CompareResult, Path],
) -> None:
    _result, out = paper_run
    doc = json.loads((out / "compare.json").read_text(encoding="utf-8"))
    fid = doc["fidelity"]
    assert fid["of"] == 10 and len(fid["ratios"]) == 10
    # the count is the number of the table's own ratios inside ±30 %, recomputed here
    ratios = [r[c]["ratio"] for r in doc["table"] for c in ("controller1", "controller2")]
    assert sorted(fid["ratios"].values()) == sorted(ratios)
    assert fid["within"] == sum(1 for r in ratios if 0.7 <= r <= 1.3)
    md = (out / "compare.md").read_text(encoding="utf-8")
    assert f"{fid['within']} of 10 within ±30 %" in md
    assert "contact window" in md


@pytest.mark.parametrize(
    ("ratio", "inside"),
    [(1.0, True), (0.7, True), (1.3, True), (0.69, False), (1.31, False), (None, False)],
)
def test_within_band_edges(ratio: float | None, inside: bool) -> None:
    assert within_band(ratio) is inside


def test_fidelity_count_of_a_made_up_table() -> None:
    table = [
        {"metric": m.key, "controller1": {"ratio": r1}, "controller2": {"ratio": r2}}
        for m, (r1, r2) in zip(
            PAPER_TABLE,
            [(1.0, 2.0), (0.5, 0.8), (None, 1.2), (1.29, 0.71), (3.0, 0.1)],
            strict=True,
        )
    ]
    fid = fidelity_count(table)
    assert (fid["within"], fid["of"]) == (5, 10)
    assert fid["text"] == "5 of 10 within ±30 %"


def test_robustness_cases_cover_the_grid_and_validate() -> None:
    from firmware_emulator.params import PlantParams
    from hil_bench.experiments.sweep import read_scenario_text
    from hil_bench.scenario.schema import load_scenario_text

    p = PlantParams()
    cases = robustness_cases(p)
    labels = [c[0] for c in cases]
    assert labels[0] == "nominal" and len(labels) == len(set(labels)) == 16
    stiff = [o for lab, ov in cases if lab.startswith("plate K_e") for o in ov]
    assert stiff == [
        f"plant.plate.stiffness_nmm_per_deg={k}" for k in ("200", "500", "1000", "2000")
    ]
    assert (
        sum(1 for lab in labels if "-30 %" in lab)
        == sum(1 for lab in labels if "+30 %" in lab)
        == 5
    )
    text = read_scenario_text(PAPER)
    for label, ov in cases:  # every case is a valid plant (e.g. static stays >= Coulomb)
        sc = load_scenario_text(text, str(PAPER), ov)
        if label == "stiction margin -30 %":
            a = sc.plant.actuator1
            margin = p.actuator1.static_friction_nmm - p.actuator1.coulomb_friction_nmm
            assert a.static_friction_nmm - a.coulomb_friction_nmm == pytest.approx(0.7 * margin)
        if label.startswith("sensor noise"):
            assert sc.plant.sensors.torque_noise_sigma_nmm == 2 * p.sensors.torque_noise_sigma_nmm


def test_robustness_noise_case_doubles_the_slow_part_only_when_it_is_on() -> None:
    from firmware_emulator.params import PlantParams, SensorParams

    def noise_case(p: PlantParams) -> tuple[str, ...]:
        return next(ov for lab, ov in robustness_cases(p) if lab.startswith("sensor noise"))

    off = PlantParams()
    assert noise_case(off) == (
        f"plant.sensors.torque_noise_sigma_nmm={2 * off.sensors.torque_noise_sigma_nmm:g}",
    )
    on = PlantParams(
        sensors=SensorParams(torque_noise_sigma_nmm=8.0, torque_noise_slow_sigma_nmm=2.5)
    )
    assert noise_case(on) == (
        "plant.sensors.torque_noise_sigma_nmm=16",
        "plant.sensors.torque_noise_slow_sigma_nmm=5",
    )


def _rec(case: str, seed: int, label: str, scale: float) -> dict[str, Any]:
    metrics = {
        m.key: scale * (m.controller1 if label == "controller1" else m.controller2)
        for m in PAPER_TABLE
    }
    return {"label": label, "values": {"case": case, "seed": seed}, "metrics": metrics}


def test_robustness_document_counts_cases_where_controller2_wins_everywhere() -> None:
    cases = [("nominal", ()), ("worse", ("x=1",))]
    records = [
        _rec(case, seed, label, 1.0)
        for case in ("nominal", "worse")
        for seed in (1, 2)
        for label in ("controller1", "controller2")
    ]
    # in "worse", seed 2's Controller 2 loses joint 1 torque variation by a lot
    for r in records:
        if r["values"] == {"case": "worse", "seed": 2} and r["label"] == "controller2":
            r["metrics"]["joint1_torque_variation_nmm"] = 200.0
    rob = robustness_document(cases, records, [1, 2])
    assert (rob["holds"], rob["of"]) == (1, 2)
    nominal, worse = rob["cases"]
    assert nominal["holds"] and nominal["seeds_holding"] == 2
    assert not worse["holds"] and worse["seeds_holding"] == 1
    assert worse["controller2_better"]["joint1_torque_variation_nmm"] is False
    assert "1 of 2 cases" in rob["text"]


def test_cli_compare_robustness(tmp_path: Path) -> None:
    out = tmp_path / "rob"
    args = [
        "compare",
        str(PAPER),
        "--no-ablation",
        "--robustness",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    args += [a for o in SHORT for a in ("--set", o)]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "compare.json").read_text(encoding="utf-8"))
    rob = doc["robustness"]
    assert rob["of"] == 16 and 0 <= rob["holds"] <= 16
    assert len(doc["robustness_records"]) == 16 * 2
    assert "--robustness" in doc["command"]
    assert "### Robustness" in (out / "compare.md").read_text(encoding="utf-8")


def test_snrf_readings_show_both_units_and_the_steep_one_chatters(
    paper_run: tuple[CompareResult, Path],
) -> None:
    result, _out = paper_run
    snrf = result.document["snrf"]
    shallow, steep = snrf["readings"]
    assert shallow["shape_s_per_rad"] == 10.0 and steep["shape_s_per_deg"] == pytest.approx(10.0)
    # the steep reading saturates tanh on the velocity noise of a joint at rest; 10 s/rad not
    assert steep["chatter"]["saturated_fraction"] > 0.5 > shallow["chatter"]["saturated_fraction"]
    assert steep["chatter"]["command_step_rms_nmm"] > 3 * shallow["chatter"]["command_step_rms_nmm"]


def test_chatter_metrics_on_a_made_up_trace() -> None:
    from hil_bench.output.trace import COL, TraceBuffer

    buf = TraceBuffer(1000)
    buf.rows = 1000
    buf.data[:, :] = 0.0
    buf.data[:, COL["t_s"]] = np.arange(1000) * 1e-3
    vel = np.where(np.arange(1000) % 2 == 0, 0.5, -0.5)  # ±0.5 deg/s of "noise"
    buf.data[:, COL["vel1_deg_s"]] = vel
    buf.data[:, COL["cmd1_nmm"]] = 10.0 * np.sign(-vel)  # a command switching ±10 each cycle
    c = chatter_metrics(buf, 0.8, a_s_per_deg=10.0)
    assert c["saturated_fraction"] == 1.0  # |10 · 0.5| = 5 > 1 on every cycle
    assert chatter_metrics(buf, 0.8, a_s_per_deg=0.1745)["saturated_fraction"] == 0.0
    # cmd1 steps by 20 each cycle, cmd2 not at all: RMS over both = sqrt(20² / 2)
    assert c["command_step_rms_nmm"] == pytest.approx(20.0 / np.sqrt(2.0))
    assert c["velocity_noise_deg_s"] == pytest.approx(0.5)
