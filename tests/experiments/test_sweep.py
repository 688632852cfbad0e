"""Sweeps: grid syntax, stability verdicts, serial = local processes = Dask, interruption, CLI.

Runs are shortened: the plate is moved to 6° (contact ≈0.3 s after the start at
20 deg/s) and the run ends at 1.0 s, so one run takes ≈0.2 s of wall time.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from hil_bench.cli import main
from hil_bench.experiments.sweep import (
    KE_KEY,
    KFI_KEY,
    RESULTS_FILE,
    SUMMARY_FILE,
    GridError,
    JobSpec,
    classify,
    execute,
    grid_points,
    parse_axis,
    parse_grid,
    run_job,
    run_sweep,
    stability_analysis,
)
from hil_bench.output.sections import FaultSeen, SwitchEvent, SwitchSummary
from hil_bench.output.trace import COL, TraceBuffer
from hil_bench.scenario.schema import ScenarioError

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "glass_plate_contact.yaml"
SHORT = ("plant.plate.flexion_deg=6", "duration_s=1.0", "expect.switch.time_s=null")
GRID_2X2 = [f"{KE_KEY}=500,5000", f"{KFI_KEY}=0.1,1"]


def _job(*overrides: str) -> JobSpec:
    return JobSpec(0, PAPER.read_text(encoding="utf-8"), str(PAPER), (*SHORT, *overrides))


# -- grid syntax --------------------------------------------------------------------------


def test_linear_and_log_axes() -> None:
    a = parse_axis("controller.gains.kp_nmm_per_deg=100:200:3")
    assert a.values == (100, 150, 200) and a.texts == ("100", "150", "200")
    b = parse_axis("plant.plate.stiffness_nmm_per_deg=100:10000:3:log10")
    assert b.values == (100, 1000, 10000) and b.spacing == "log10"
    c = parse_axis(f"{KFI_KEY}=0.01:1:log10")  # the form: default 5 points
    assert len(c.values) == 5 and c.texts[1] == "0.0316228"
    d = parse_axis("controller.kind=hybrid,conventional")
    assert d.values == ("hybrid", "conventional") and d.spacing == "list"


def test_grid_order_is_c_order() -> None:
    points = grid_points(parse_grid(["seed=1,2", f"{KFI_KEY}=0.1,0.2,0.3"]))
    assert [p.index for p in points] == list(range(6))
    assert points[1].overrides == ("seed=1", f"{KFI_KEY}=0.2")
    assert points[3].values == {"seed": 2, KFI_KEY: 0.1}


@pytest.mark.parametrize(
    "arg",
    [
        "no_equals_sign",
        "=1:2:3",
        "k=",
        "k=1:x:3",
        "k=1:2:3:cubic",
        "k=0:1:3:log10",
        "k=1:2:0",
        "k=1:2:three",
        "k=1:2:3:4:lin",
        "k=a,,b",
        "k=a,a",
        "k=1:1.0000001:3",
    ],
)
def test_bad_grid_syntax(arg: str) -> None:
    with pytest.raises(GridError):
        parse_axis(arg)


def test_same_key_twice_is_an_error() -> None:
    with pytest.raises(GridError, match="twice"):
        parse_grid(["seed=1,2", "seed=3,4"])


def test_unknown_key_is_the_scenario_validation_message(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"--grid plant.plate.stiffnes=1: .*unknown key"):
        run_sweep(PAPER, parse_grid(["plant.plate.stiffnes=1,2"]), out_dir=tmp_path)
    with pytest.raises(ScenarioError, match="less than or equal to 1"):
        run_sweep(PAPER, parse_grid([f"{KFI_KEY}=0.5:2:2"]), out_dir=tmp_path)
    assert not (tmp_path / RESULTS_FILE).exists()  # nothing ran


# -- the verdict ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """The parts of a Report that ``classify`` reads."""

    faults: list[FaultSeen]
    aborted: bool
    switch: SwitchSummary


def _synthetic(error: np.ndarray, *, switch_t_s: float = 0.5) -> tuple[TraceBuffer, Outcome]:
    n = error.size
    buf = TraceBuffer(n)
    buf.data[:, COL["t_s"]] = np.arange(n) * 1e-3
    buf.data[:, COL["text2_nmm"]] = 300.0 - error
    buf.rows = n
    report = Outcome(
        faults=[],
        aborted=False,
        switch=SwitchSummary(
            count=1,
            events=[SwitchEvent(switch_t_s, "flexion", "position", "torque", 0.0)],
            max_jump_nmm=None,
            overshoot_pct=None,
            settling_time_s=None,
            contact_lost=False,
            contact_loss_events=[],
        ),
    )
    return buf, report


def _verdict(error: np.ndarray) -> dict[str, Any]:
    buf, report = _synthetic(error)
    return classify(
        buf,
        report,
        target_nmm=300.0,
        torque_dof="flexion",
        band_pct=5.0,
        settle_window_s=0.3,
        period_s=1e-3,
    )


def test_classify_noise_drift_and_oscillation() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(3000) * 1e-3
    noise = rng.normal(0.0, 1.0, t.size)
    assert _verdict(noise)["verdict"] == "stable"
    slow = 200.0 * np.exp(-(t - 0.5).clip(0) / 0.8) + noise  # converging, not oscillating
    v = _verdict(slow)
    assert v["verdict"] == "stable" and v["alternations"] == 0
    osc = 40.0 * np.sin(2 * math.pi * 12.0 * t) + noise
    v = _verdict(osc)
    assert v["verdict"] == "oscillating" and v["alternations"] >= 20
    small = 10.0 * np.sin(2 * math.pi * 12.0 * t) + noise  # inside the ±15 N·mm band
    assert _verdict(small)["verdict"] == "stable"


def test_classify_precedence() -> None:
    buf, report = _synthetic(np.zeros(3000))
    kw: dict[str, Any] = dict(
        target_nmm=300.0, torque_dof="flexion", band_pct=5.0, settle_window_s=0.3, period_s=1e-3
    )
    assert (
        classify(buf, replace(report, faults=[FaultSeen("over_torque", 0.0)], aborted=True), **kw)[
            "verdict"
        ]
        == "fault"
    )
    lost = replace(report, switch=replace(report.switch, contact_lost=True))
    assert classify(buf, lost, **kw)["verdict"] == "contact_lost"
    none = replace(report, switch=replace(report.switch, count=0, events=[]))
    assert classify(buf, none, **kw)["verdict"] == "no_contact"


def test_known_unstable_and_known_good_settings() -> None:
    # high K_fi on a stiff, lightly damped plate
    bad = run_job(_job(f"{KE_KEY}=3000", f"{KFI_KEY}=0.5", "plant.plate.damping_nmm_s_per_deg=2"))
    assert bad["verdict"] in ("oscillating", "contact_lost", "fault"), bad
    # the paper's gains on the glass plate
    good = run_job(_job())
    assert good["verdict"] == "stable", good
    assert good["stability"]["settled"] is True
    # the glass plate's damping, but K_fi at the schema's cap on a very stiff plate
    osc = run_job(_job(f"{KE_KEY}=5000", f"{KFI_KEY}=1"))
    assert osc["verdict"] == "oscillating" and osc["stability"]["p2p_nmm"] > 100


# -- execution ---------------------------------------------------------------------------


def _specs() -> list[JobSpec]:
    text = PAPER.read_text(encoding="utf-8")
    return [
        JobSpec(p.index, text, str(PAPER), (*SHORT, *p.overrides), values=p.values)
        for p in grid_points(parse_grid(GRID_2X2))
    ]


@pytest.fixture(scope="module")
def serial() -> list[dict[str, Any]]:
    return execute(_specs(), workers=1)


def test_serial_records_are_complete_and_ordered(serial: list[dict[str, Any]]) -> None:
    assert [r["index"] for r in serial] == [0, 1, 2, 3]
    verdicts = {(r["values"][KE_KEY], r["values"][KFI_KEY]): r["verdict"] for r in serial}
    assert verdicts[(500, 0.1)] == "stable"
    assert verdicts[(5000, 1)] == "oscillating"
    json.dumps(serial, allow_nan=False)  # JSON as it is


@pytest.mark.crossprocess
@pytest.mark.slow
def test_local_processes_give_identical_results(serial: list[dict[str, Any]]) -> None:
    assert execute(_specs(), workers=2) == serial


@pytest.mark.crossprocess
@pytest.mark.slow
def test_local_dask_cluster_gives_identical_results(serial: list[dict[str, Any]]) -> None:
    pytest.importorskip("dask.distributed")
    assert execute(_specs(), dask="local") == serial


@pytest.mark.slow
def test_interrupted_sweep_keeps_results_and_resumes(
    tmp_path: Path, serial: list[dict[str, Any]]
) -> None:
    axes = parse_grid(GRID_2X2)
    seen: list[int] = []

    def ctrl_c_after_two(done: int, total: int, rec: dict[str, Any]) -> None:
        seen.append(done)
        if done == 2:
            raise KeyboardInterrupt

    res = run_sweep(
        PAPER, axes, base_overrides=SHORT, out_dir=tmp_path, workers=1, progress=ctrl_c_after_two
    )
    assert res.interrupted and len(res.records) == 2
    lines = (tmp_path / RESULTS_FILE).read_text(encoding="utf-8").splitlines()
    assert len(lines) == 2
    summary = json.loads((tmp_path / SUMMARY_FILE).read_text(encoding="utf-8"))
    assert summary["interrupted"] is True and summary["finished"] == 2

    again = run_sweep(PAPER, axes, base_overrides=SHORT, out_dir=tmp_path, workers=1, resume=True)
    assert not again.interrupted and again.reused == 2
    assert again.records == serial
    assert (tmp_path / "stability_map.png").read_bytes()[:4] == b"\x89PNG"


# -- the stability analysis ---------------------------------------------------------------


def _cell(ke: float, kfi: float, verdict: str) -> dict[str, Any]:
    return {"values": {KE_KEY: ke, KFI_KEY: kfi}, "verdict": verdict}


def test_fitted_tau_separates_a_product_boundary() -> None:
    # unstable exactly where K_e·K_fi >= 100: the paper's form fits perfectly
    cells = [
        _cell(ke, kfi, "oscillating" if ke * kfi >= 100 else "stable")
        for ke in (100, 1000, 10000)
        for kfi in (0.01, 0.1, 1)
    ]
    st = stability_analysis(cells)
    assert st["agreement"] == 1.0
    assert 2 / st["tau"] > 10 and 2 / st["tau"] <= 100
    assert st["ke_independent"]["agreement"] < 1.0
    st_given = stability_analysis(cells, tau=2 / 1e6)  # a τ that predicts "all stable"
    assert st_given["agreement"] == pytest.approx(3 / 9)
    assert st_given["tau_source"] == "given (--tau)"


def test_all_stable_gives_only_a_bound() -> None:
    st = stability_analysis([_cell(100, 0.1, "stable"), _cell(200, 0.1, "stable")])
    assert st["tau"] is None and "upper bound" in st["note"]


# -- the command line ---------------------------------------------------------------------


@pytest.mark.slow
def test_cli_sweep_writes_results_and_map(tmp_path: Path) -> None:
    out = tmp_path / "map"
    args = [
        "sweep",
        str(PAPER),
        *[a for o in SHORT for a in ("--set", o)],
        "--grid",
        f"{KE_KEY}=500,5000",
        "--grid",
        f"{KFI_KEY}=0.1,1",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "[4/4]" in res.output  # progress lines (stderr is mixed in)
    assert "Stability condition K_fi < 2/(K_e·tau)" in res.output
    assert "agrees with the verdict in" in res.output
    assert (out / "stability_map.png").exists()
    summary = json.loads((out / SUMMARY_FILE).read_text(encoding="utf-8"))
    # On the compliant hand-like plant only the paper's point (K_e 500, K_fi 0.1) is stable:
    # a pure-integral torque loop through the transmission spring oscillates on the stiff
    # plate even at the paper's gain (the first, rigid plant gave 3 stable, 1 oscillating).
    assert summary["verdicts"] == {"stable": 1, "oscillating": 3}


@pytest.mark.parametrize(
    "grid",
    [
        "plant.plate.stiffnes=1:2:2",  # unknown key
        f"{KFI_KEY}=0.5:2:2",  # out of the schema's range
        "seed=1:x:2",  # bad syntax
        "seed",  # no '='
    ],
)
def test_cli_bad_grid_exits_2_without_traceback(grid: str, tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["sweep", str(PAPER), "--grid", grid, "--out", str(tmp_path)])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


def test_cli_sweep_help_has_examples() -> None:
    res = CliRunner().invoke(main, ["sweep", "--help"])
    assert res.exit_code == 0
    assert "Examples:" in res.output and "--grid plant.plate.stiffness_nmm_per_deg" in res.output
