"""The files ``identify`` and ``twin`` leave: plant YAML, JSON, Markdown, figures, recording.

The plant file is a plain mapping of plant parameters (the keys of
``firmware_emulator.params.PlantParams``), so it is what ``firmware-emulator
--plant`` reads, what a scenario's ``plant:`` section holds, and what ``--set
plant=@FILE`` merges. Each value's 95 % interval and method stand beside it as
a comment.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from hil_bench.experiments.identify import Estimate, Identification
from hil_bench.experiments.twin import Prediction, TwinReport, joint_signals


def _fmt(x: float) -> str:
    return f"{x:.6g}" if math.isfinite(x) else "–"


def plant_yaml(ident: Identification, header: str) -> str:
    """The identified parameters as commented YAML (identified values only)."""
    lines = [f"# {line}" for line in header.splitlines()]
    by_group: dict[str, list[Estimate]] = {}
    for e in [*ident.identified(), *ident.derived]:
        group, _, _ = e.key.partition(".")
        by_group.setdefault(group, []).append(e)
    for group, ests in by_group.items():
        lines.append(f"{group}:")
        for e in ests:
            leaf = e.key.split(".", 1)[1]
            value = str(round(e.value)) if leaf == "delay_cycles" else _fmt(e.value)
            why = (
                f"95 % CI {_fmt(e.ci_low)} .. {_fmt(e.ci_high)} {e.unit}; {e.method}"
                if e.identified
                else e.method
            )
            lines.append(f"  {leaf}: {value}  # {why}")
    return "\n".join(lines) + "\n"


def identify_json(ident: Identification, sources: list[str], cycles: int) -> dict[str, Any]:
    return {
        "sources": sources,
        "cycles": cycles,
        "identified": [e.as_dict() for e in ident.identified()],
        "not_identified": [e.as_dict() for e in ident.not_identified()],
        "derived": [e.as_dict() for e in ident.derived],
        "fits": [
            {"name": f.name, "r2": round(f.r2, 6), "rmse": round(f.rmse, 6), "samples": f.samples}
            for f in ident.fits
        ],
        "notes": ident.notes,
    }


def identify_md(ident: Identification, sources: list[str], cycles: int, figure: str) -> str:
    out = [
        "# Identification",
        "",
        f"From {cycles} cycles of {', '.join(f'`{s}`' for s in sources)}.",
        "",
        "| parameter | value | 95 % interval | unit | method |",
        "|---|---:|---|---|---|",
    ]
    for e in ident.identified():
        out.append(
            f"| `{e.key}` | {_fmt(e.value)} | {_fmt(e.ci_low)} .. {_fmt(e.ci_high)} | {e.unit} | "
            f"{e.method} |"
        )
    if ident.not_identified():
        out += ["", "## Not identified (the emulator keeps its default)", ""]
        out += [f"- `{e.key}`: {e.why}" for e in ident.not_identified()]
    if ident.derived:
        out += ["", "## Derived (written only to keep the plant file consistent)", ""]
        out += [f"- `{e.key}` = {_fmt(e.value)} {e.unit}: {e.method}" for e in ident.derived]
    out += [
        "",
        "## Fit quality",
        "",
        "| regression | R² | RMSE | samples |",
        "|---|---:|---:|---:|",
    ]
    out += [f"| {f.name} | {f.r2:.4f} | {f.rmse:.4g} | {f.samples} |" for f in ident.fits]
    if ident.notes:
        out += ["", *[f"- {n}" for n in ident.notes]]
    out += ["", f"![fit against data]({figure})", ""]
    return "\n".join(out)


def fit_figure(ident: Identification, path: Path) -> None:
    """One panel per regression: measured and fitted, a window of at most 3000 samples."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = max(len(ident.fits), 1)
    fig = Figure(figsize=(10, 2.6 * n))
    FigureCanvasAgg(fig)
    for i, f in enumerate(ident.fits):
        ax = fig.add_subplot(n, 1, i + 1)
        k = min(f.measured.size, 3000)
        ax.plot(f.measured[:k], lw=0.8, color="#4c72b0", label="measured")
        ax.plot(f.predicted[:k], lw=0.8, color="#dd8452", label="fit")
        ax.set_title(f"{f.name}: R² {f.r2:.3f}, RMSE {f.rmse:.3g} N·mm", fontsize=9)
        ax.set_xlabel("sample (of the regression's samples)")
        ax.set_ylabel("torque, N·mm")
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def twin_md(report: TwinReport) -> str:
    out = [
        "# Twin: recorded commands replayed open-loop into the emulator",
        "",
        f"{report.compared} of {report.cycles} cycles compared, from "
        f"{', '.join(f'`{s}`' for s in report.source)}.",
        "",
        "NRMSE = model RMSE / scale. The model RMSE is the RMS error with the recorded "
        "sensor noise taken out (`sqrt(RMSE² − noise²)`: the twin's torques are noise-free, "
        "the recording's are not, and the noise is no model error). The scale is the run's "
        "largest recorded range of that quantity over both joints: a joint the run holds "
        "still has a range of noise and creep, so its own range would make the score "
        "arbitrary; the last column shows it anyway.",
        "",
        "| signal | NRMSE | max error | RMSE | noise | model RMSE | scale | own range "
        "| model RMSE / own range |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, s in report.signals.items():
        floor = " (floored)" if s.range_floored else ""
        u = s.unit
        out.append(
            f"| {name} | {s.nrmse * 100:.2f} % | {s.max_error:.4g} {u} | {s.rmse:.4g} {u} "
            f"| {s.noise_sd:.4g} {u} | {s.model_rmse:.4g} {u} | {s.scale:.4g} {u}{floor} "
            f"| {s.range:.4g} {u} | {s.nrmse_own_range * 100:.2f} % |"
        )
    return "\n".join(out) + "\n"


def twin_figure(
    t_s: np.ndarray, rec: dict[str, np.ndarray], sim: dict[str, np.ndarray], path: Path
) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 9))
    FigureCanvasAgg(fig)
    for i, (name, unit) in enumerate(
        (
            ("joint1_deg", "deg"),
            ("joint2_deg", "deg"),
            ("joint1_torque_nmm", "N·mm"),
            ("joint2_torque_nmm", "N·mm"),
        )
    ):
        ax = fig.add_subplot(4, 1, i + 1)
        ax.plot(t_s, rec[name], lw=0.8, color="#4c72b0", label="recorded")
        ax.plot(t_s, sim[name], lw=0.8, color="#dd8452", label="twin")
        ax.set_ylabel(f"{name.split('_')[0]}, {unit}")
        ax.legend(loc="upper right", fontsize=8)
    fig.axes[-1].set_xlabel("time in the log, s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def twin_recording(
    t_s: np.ndarray, rec: dict[str, np.ndarray], sim: dict[str, np.ndarray], path: Path
) -> None:
    """Recording and twin under separate roots (``/recorded``, ``/twin``), one timeline."""
    import rerun as rr

    stream = rr.RecordingStream("hil-bench-twin")
    stream.save(str(path))
    ns = np.round(t_s * 1e9).astype("int64")
    times = [rr.TimeColumn("t", duration=ns.astype("timedelta64[ns]"))]
    for root, data in (("recorded", rec), ("twin", sim)):
        for name, values in data.items():
            v = np.nan_to_num(values.astype(np.float64), nan=np.nan)
            stream.send_columns(
                f"/{root}/{name}", indexes=times, columns=rr.Scalars.columns(scalars=v)
            )
    stream.flush()
    stream.disconnect()


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")


def twin_signals(
    actuator_deg: np.ndarray, joint_torque_nmm: np.ndarray, pred: Prediction
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    return joint_signals(actuator_deg, joint_torque_nmm), joint_signals(
        pred.actuator_deg, pred.joint_torque_nmm
    )
