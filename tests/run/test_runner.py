"""The runner end to end on the in-process emulator (lock-step, deterministic)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from click.testing import CliRunner

from hil_bench.bus.frames import DspState
from hil_bench.bus.open import BusSpec
from hil_bench.cli import main
from hil_bench.output.trace import SERIES
from hil_bench.run.runner import RunOptions, SetupError, run_scenario
from hil_bench.run.supervisor import StopKind
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"
SHIPPED = sorted(SC.glob("*.yaml"))


def quick(**kw):
    return RunOptions(recording=False, handle_sigint=False, **kw)


@pytest.fixture(scope="module")
def paper_report():
    """One lock-step run of the paper scenario as shipped, for the tests that compare to it."""
    return run_scenario(load_scenario(SC / "glass_plate_contact.yaml"), quick()).report


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_scenario_smoke_runs(path, shipped_run):
    r = shipped_run(path)
    rep = r.report
    assert rep.shortened
    if rep.aborted and rep.timing.lateness is not None:
        # real time on a loaded machine: the loop was woken late (missed deadlines) and the
        # DSP or the host stopped the run; that is a safe end the bench reports, not a crash
        assert rep.timing.lateness.missed_deadlines > 0, rep.abort_reason
        assert r.stop.kind in (StopKind.ABORT, StopKind.HOST_SAFE_STOP), r.stop
    else:
        assert not rep.aborted, rep.abort_reason
    assert rep.timing.cycles == 600 or rep.stop_reason != "end of scenario"
    assert rep.stop.motors_disabled is True


def test_paper_scenario_passes_and_is_deterministic(paper_report):
    a = paper_report
    b = run_scenario(load_scenario(SC / "glass_plate_contact.yaml"), quick()).report
    assert a.passed, [c for c in a.checks if not c.passed]
    assert a.metrics == b.metrics
    assert a.switch.events == b.switch.events
    assert a.switch.count == 1
    assert 1.2 <= a.switch.events[0].t_s <= 1.45
    c = run_scenario(load_scenario(SC / "glass_plate_contact.yaml", ["seed=2"]), quick()).report
    assert c.metrics != a.metrics  # the seed reaches the sensor noise


def test_a_changed_gain_changes_the_result(paper_report):
    base = paper_report
    soft = run_scenario(
        load_scenario(SC / "glass_plate_contact.yaml", ["controller.gains.kp_nmm_per_deg=40"]),
        quick(),
    ).report
    assert soft.metrics["joint1_position_rmse_deg"] != base.metrics["joint1_position_rmse_deg"]


def test_recording_and_report_written_and_read_back(tmp_path):
    rr.set_strict_mode(True)
    sc = load_scenario(SC / "glass_plate_contact.yaml")
    r = run_scenario(sc, RunOptions(out_dir=tmp_path, handle_sigint=False, duration_s=0.5))
    rep = json.loads((tmp_path / "report.json").read_text())
    for key in (
        "scenario",
        "controller",
        "mode",
        "seed",
        "passed",
        "metrics",
        "switch",
        "timing",
        "checks",
        "faults",
        "frames",
        "recording",
    ):
        assert key in rep
    assert rep["recording"] == "trace.rrd" and rep["recording_error"] is None
    rows: dict[str, int] = {}
    texts = 0
    for chunk in rr.chunk.RrdReader(str(tmp_path / "trace.rrd")).stream():
        path = str(chunk.entity_path)
        if chunk.is_static:
            continue
        if path.startswith("/events"):
            texts += chunk.to_record_batch().num_rows
            continue
        rows[path] = rows.get(path, 0) + chunk.to_record_batch().num_rows
    for entity in SERIES:
        assert rows.get("/" + entity) == r.report.timing.cycles == 500, (entity, rows)
    assert texts >= 2  # enable, disable at least


@pytest.mark.slow
def test_low_damping_plate_is_contact_loss_and_fails_unless_expected():
    path = SC / "low_damping_plate.yaml"
    rep = run_scenario(load_scenario(path), quick()).report
    assert rep.switch.contact_lost and rep.passed
    rep = run_scenario(load_scenario(path, ["expect.switch.contact_lost=false"]), quick()).report
    assert not rep.passed
    failing = [c.name for c in rep.checks if not c.passed]
    assert failing == ["switch.contact_lost"]


def test_watchdog_scenario_faults_and_stops_safely():
    rep = run_scenario(load_scenario(SC / "watchdog_trip.yaml"), quick()).report
    assert rep.passed, [c for c in rep.checks if not c.passed]
    assert [f.name for f in rep.faults] == ["watchdog"]
    assert rep.stop.dsp_state == "FAULT" and rep.stop.motors_disabled
    checks = {c.name: c for c in rep.checks}
    assert 10.0 <= checks["faults.safe_stop_ms"].value <= 12.0
    # without expecting it, the same fault aborts the run and fails it
    rep = run_scenario(
        load_scenario(SC / "watchdog_trip.yaml", ["expect.faults=[]", "expect.safe_stop_ms=null"]),
        quick(),
    ).report
    assert rep.aborted and not rep.passed and "watchdog" in rep.abort_reason
    assert rep.stop.motors_disabled


def test_stop_request_mid_run_keeps_report_and_recording(tmp_path):
    """The same path as Ctrl-C (the SIGINT handler sets this event)."""
    stop = threading.Event()

    def progress(k: int, n: int) -> None:
        if k >= 1000:
            stop.set()

    sc = load_scenario(SC / "glass_plate_contact.yaml")
    run_scenario(
        sc, RunOptions(out_dir=tmp_path, handle_sigint=False, stop=stop, progress=progress)
    )
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["aborted"] and not rep["passed"] and "stopped" in rep["abort_reason"]
    assert 1000 <= rep["timing"]["cycles"] < 1100
    assert rep["stop"]["disable_sent"] and rep["stop"]["motors_disabled"]
    assert (tmp_path / "trace.rrd").stat().st_size > 0
    list(rr.chunk.RrdReader(str(tmp_path / "trace.rrd")).stream())


def test_real_hardware_needs_the_hardware_flag():
    sc = load_scenario(SC / "glass_plate_contact.yaml")
    with pytest.raises(SetupError, match="--hardware"):
        run_scenario(sc, quick(emulator="none", bus=BusSpec("virtual", "nobody-here")))


def test_a_dead_peer_is_a_clear_setup_error_naming_the_bus():
    sc = load_scenario(SC / "glass_plate_contact.yaml")
    spec = BusSpec("virtual", "nobody-here")
    with pytest.raises(SetupError, match=r"no DSP answered on bus virtual:nobody-here"):
        run_scenario(sc, quick(emulator="none", hardware=True, bus=spec))


def test_process_placement_refuses_the_in_process_virtual_bus(tmp_path):
    sc = load_scenario(SC / "glass_plate_contact.yaml")
    with pytest.raises(SetupError, match="shared between processes"):
        run_scenario(sc, quick(emulator="process", out_dir=tmp_path))


def run_paper_cli(out: Path, *args: str):
    """``hil-bench run`` on the paper scenario, in-process, writing under ``out``."""
    return CliRunner().invoke(
        main, ["run", str(SC / "glass_plate_contact.yaml"), "--out", str(out), *args]
    )


def test_unknown_bus_is_exit_2(tmp_path):
    res = run_paper_cli(tmp_path, "--interface", "nosuchbus")
    assert res.exit_code == 2
    assert "nosuchbus" in res.output and "Traceback" not in res.output


def test_udp_multicast_outside_a_namespace_is_refused(tmp_path):
    from hil_bench.bus.open import in_private_netns

    if in_private_netns():
        pytest.skip("already inside a private network namespace")
    res = run_paper_cli(tmp_path, "--interface", "udp_multicast")
    assert res.exit_code == 2 and "private network namespace" in res.output


@pytest.mark.slow
def test_cli_run_exit_codes(tmp_path):
    ok = run_paper_cli(tmp_path, "-q")
    assert ok.exit_code == 0, ok.output
    bad = run_paper_cli(tmp_path, "-q", "--set", "expect.tracking.joint1_position_rmse_deg=0.0001")
    assert bad.exit_code == 1
    assert "FAIL" in bad.output


def test_lockstep_trace_has_every_cycle_and_fresh_measurements():
    r = run_scenario(load_scenario(SC / "glass_plate_contact.yaml"), quick(duration_s=0.5))
    assert r.trace.rows == 500
    assert np.all(r.trace.column("fresh") == 1.0)
    assert r.report.frames.missing == 0 and r.report.frames.rejected == 0


@pytest.mark.realtime
@pytest.mark.slow
def test_long_realtime_run_is_prepared_before_enabling():
    """Regression: a long run's references were computed after ENABLE, which took longer
    than the watchdog; the DSP faulted before the first command. The watchdog here is
    60 ms, far above this VM's measured worst wake-up (41 ms), and 1000 s of references
    take well over that to compute.

    That bug's mark is that no measurement ever came from an ENABLED DSP. Later in the run,
    a loaded machine's late wake-ups can let the plant, driven by a stale command, fault
    (over-torque on the plate): a safe end the bench reports, not this bug."""
    stop = threading.Event()

    def progress(k: int, n: int) -> None:
        if k >= 500:
            stop.set()

    sc = load_scenario(
        SC / "glass_plate_contact.yaml",
        [
            "mode=realtime",
            "duration_s=1000",
            "expect.switch=null",
            "dsp.watchdog_ms=60",
            "host.reference_floor_max_s=0.1",
            "host.max_missing_cycles=200",
        ],
    )
    res = run_scenario(sc, quick(stop=stop, progress=progress))
    rep, rows = res.report, res.trace.rows
    fresh = np.flatnonzero(res.trace.column("fresh")[:rows] == 1.0)
    assert fresh.size, rep.abort_reason
    states = res.trace.column("dsp_state")[: fresh[0] + 1]  # written where it changes
    known = states[~np.isnan(states)]
    assert known.size and known[-1] == DspState.ENABLED.value, (known, rep.abort_reason)
    if rep.abort_reason == "stopped by request":
        assert rep.faults == []
    else:
        assert rep.timing.lateness is not None and rep.timing.lateness.missed_deadlines > 0
        assert res.stop.kind in (StopKind.ABORT, StopKind.HOST_SAFE_STOP), res.stop
        assert rep.stop.motors_disabled is True, rep.abort_reason


@pytest.mark.slow
def test_an_unreachable_viewer_does_not_hang_or_lose_the_run(tmp_path):
    """Regression: --connect to a viewer that is not running hung at the final flush,
    and the report (written after closing the recording) was never written."""
    sc = load_scenario(SC / "glass_plate_contact.yaml")
    r = run_scenario(
        sc,
        RunOptions(
            out_dir=tmp_path,
            handle_sigint=False,
            duration_s=0.2,
            connect="rerun+http://127.0.0.1:9/proxy",
        ),
    )
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["recording_error"]  # the viewer was never reached; the report says so
    assert r.report.stop.motors_disabled
    list(rr.chunk.RrdReader(str(tmp_path / "trace.rrd")).stream())


@pytest.mark.realtime
@pytest.mark.slow
def test_realtime_recording_from_the_writer_process_is_complete(tmp_path):
    """Real time logs to Rerun from a separate process (the GIL stays with the loop);
    the file must still hold every cycle of every entity."""
    sc = load_scenario(
        SC / "glass_plate_contact.yaml",
        [
            "mode=realtime",
            "dsp.watchdog_ms=100",
            "host.reference_floor_max_s=0.1",
            "host.max_missing_cycles=200",
        ],
    )
    r = run_scenario(sc, RunOptions(out_dir=tmp_path, handle_sigint=False, duration_s=0.4))
    assert r.report.recording_error is None
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(tmp_path / "trace.rrd")).stream():
        if not chunk.is_static and not str(chunk.entity_path).startswith("/events"):
            p = str(chunk.entity_path)
            rows[p] = rows.get(p, 0) + chunk.to_record_batch().num_rows
    # every cycle the run ran; under load real time skips cycles woken a period late, so
    # the count is the report's, not 400
    cycles = r.report.timing.cycles
    assert cycles > 0 and all(rows.get("/" + e) == cycles for e in SERIES), (cycles, rows)


def test_the_trace_records_the_commands_sent_after_the_host_limit():
    """Regression: the trace stored the controller's commands, not the clipped ones sent."""
    sc = load_scenario(SC / "glass_plate_contact.yaml", ["host.torque_limit_nmm=40"])
    r = run_scenario(sc, quick(duration_s=0.3))
    assert r.report.host.torque_limited_cycles > 0
    sent = np.abs(np.concatenate([r.trace.column("cmd1_nmm"), r.trace.column("cmd2_nmm")]))
    assert np.nanmax(sent) <= 40.0


def test_lockstep_writers_leave_no_thread_in_the_loops_process(tmp_path):
    """The traffic log's writer formats every frame: as a thread it held the loop's GIL a
    third of the time. Lock-step forks it (losslessly), as the recording's writer. In a
    fresh interpreter: this one may hold other threads, and then no writer is forked."""
    code = f"""
import json, threading
from pathlib import Path
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario
threads = []
on_phase = lambda name: name == "running" and threads.append(threading.active_count())
sc = load_scenario(Path({str(SC / "glass_plate_contact.yaml")!r}))
out = Path({str(tmp_path)!r})
r = run_scenario(sc, RunOptions(out_dir=out, duration_s=0.2, on_phase=on_phase))
print(json.dumps([threads, r.report.artifact_errors, r.report.recording_error,
                  r.report.frames.sent + r.report.frames.received]))
"""
    # a safety net, not a pace: a forked writer that hangs must fail the test, not the suite
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr
    threads, artifact_errors, recording_error, frames = json.loads(done.stdout.splitlines()[-1])
    assert threads == [1]
    assert artifact_errors == [] and recording_error is None
    assert len((tmp_path / "traffic.log").read_text().splitlines()) == frames
