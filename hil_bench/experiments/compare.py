"""The paper's comparison: Controller 1 vs Controller 2, its claims, and an ablation.

Both controllers run the same scenario in lock-step, on the same plant and the
same seed; only ``controller.kind`` differs (``--set`` overrides apply to both).
Controller 1 is *our* definition of the paper's "conventional torque control
with averaged actuator signals" (docs/design.md §3, ``hil_bench.control.conventional``).

**The table.** For each of the paper's five metrics: the paper's figure, the
emulated figure and their ratio (emulated / paper), per controller. With several
seeds (``seeds = scenario.seed, scenario.seed + 1, …``) the emulated figure is the
mean ± sample standard deviation over seeds and the ratio uses the mean.

**The claims** are checked with tolerances written down here, not tuned:

- "joint 1 position error reduced by about 75 %": both the RMSE and the MAE
  reductions ``100·(1 − C2/C1)`` lie in 75 ± 10 % (65–85 %). The paper's own
  reductions are 75 % (RMSE) and 80 % (MAE), inside that band.
- "joint 2 torque error reduced by nearly 50 %": both reductions lie in
  50 ± 10 % (40–60 %); the paper's own are 47 % and 52 %.
- "lower joint 1 torque variation": Controller 2's value is below Controller 1's.

A reduction outside its band is reported as *stronger* (larger than claimed) or
*weaker* (smaller, but still a reduction); no reduction at all *contradicts* the
claim. Only "reproduced" counts as reproduced. With several seeds the verdict
uses the means, and each metric says whether the two controllers differ by more
than two standard errors (``|m1 − m2| > 2·sqrt(s1²/n + s2²/n)``), so a
difference can be told from noise.

**The ablation** starts from Controller 1 (``kind: conventional``, every
ingredient off) and switches on each ingredient of Controller 2 *alone*, then
all five together. An ingredient's contribution to a metric is its change from
Controller 1, also given as a share of the whole Controller 1 → Controller 2
change; "interaction" is what the sum of the single contributions leaves
unexplained. The "none" and "all" rows are separate runs, written with explicit
ingredients; the report checks that they equal Controller 1 and Controller 2
exactly (same metrics and the same trace hash).

**Fidelity** (issue 11): all ten ratios and how many lie within ±30 %
(``MATCH_BAND``); joint 1's position error also over a fixed contact window
(``checks.tracking.CONTACT_WINDOW_S``), which does not depend on the run's length.

**The SNRF shape factor**: Controller 2 once more with the paper's a = 10 read as
10 s/deg, with a chatter check in free space (``chatter_metrics``).

**Robustness** (``--robustness``): the two controllers on ``robustness_cases``, one
plant change at a time, and how many cases keep "Controller 2 better on all five".

Jobs run through ``hil_bench.experiments.sweep.execute`` (serial, local processes or Dask).
The first seed's two controller runs run in this process, into one Rerun
recording with the entity roots ``controller1`` and ``controller2``, and feed
the figure.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_emulator.params import PlantParams
from hil_bench.control.conventional import INGREDIENT_ORDER
from hil_bench.control.position import shape_s_per_deg
from hil_bench.core import ctrl_c
from hil_bench.experiments.sweep import (
    RESULTS_FILE,
    JobSpec,
    execute,
    load_previous_records,
    read_scenario_text,
    run_one,
)
from hil_bench.output.report import write_json
from hil_bench.output.trace import RerunTrace, TraceBuffer
from hil_bench.run.runner import RunResult
from hil_bench.scenario.schema import Scenario, load_scenario_text


@dataclass(frozen=True)
class PaperMetric:
    key: str
    label: str
    unit: str
    controller1: float
    controller2: float


#: The paper's table (seed paper, "experimental results").
PAPER_TABLE: tuple[PaperMetric, ...] = (
    PaperMetric("joint1_position_rmse_deg", "joint 1 position RMSE", "deg", 0.12, 0.03),
    PaperMetric("joint1_position_mae_deg", "joint 1 position MAE", "deg", 0.20, 0.04),
    PaperMetric("joint2_torque_rmse_nmm", "joint 2 torque RMSE", "N·mm", 15.0, 8.0),
    PaperMetric("joint2_torque_mae_nmm", "joint 2 torque MAE", "N·mm", 25.0, 12.0),
    PaperMetric("joint1_torque_variation_nmm", "joint 1 torque variation", "N·mm", 52.0, 40.0),
)
METRIC_KEYS = tuple(m.key for m in PAPER_TABLE)
SHORT = {
    "joint1_position_rmse_deg": "J1 pos RMSE",
    "joint1_position_mae_deg": "J1 pos MAE",
    "joint2_torque_rmse_nmm": "J2 trq RMSE",
    "joint2_torque_mae_nmm": "J2 trq MAE",
    "joint1_torque_variation_nmm": "J1 trq var",
}


@dataclass(frozen=True)
class Claim:
    key: str
    text: str
    metrics: tuple[str, ...]
    band_pct: tuple[float, float] | None  # reduction band; None: "lower" only
    tolerance: str


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "joint1_position_error",
        "joint 1 position error reduced by about 75 %",
        ("joint1_position_rmse_deg", "joint1_position_mae_deg"),
        (65.0, 85.0),
        "'about 75 %' = RMSE and MAE reductions both within 75 ± 10 % (paper: 75 %, 80 %)",
    ),
    Claim(
        "joint2_torque_error",
        "joint 2 torque error reduced by nearly 50 %",
        ("joint2_torque_rmse_nmm", "joint2_torque_mae_nmm"),
        (40.0, 60.0),
        "'nearly 50 %' = RMSE and MAE reductions both within 50 ± 10 % (paper: 47 %, 52 %)",
    ),
    Claim(
        "joint1_torque_variation",
        "lower joint 1 torque variation",
        ("joint1_torque_variation_nmm",),
        None,
        "'lower' = Controller 2's value below Controller 1's (paper: 52 → 40 N·mm)",
    ),
)

CONTROLLERS = ("controller1", "controller2")

#: A table figure counts as matched when emulated / paper lies within 1 ± this (the
#: fidelity goal of issue 11: all ten figures within ±30 %, mean over seeds).
MATCH_BAND = 0.30
#: Joint 1 position error over the fixed contact window (``checks.tracking``), reported
#: beside the whole-run figures so that a loop whose error grows in contact is visible.
WINDOW_KEYS = ("joint1_position_rmse_contact_deg", "joint1_position_mae_contact_deg")


def _ingredients(on: Sequence[str]) -> tuple[str, ...]:
    return tuple(
        f"controller.ingredients.{n}={'true' if n in on else 'false'}" for n in INGREDIENT_ORDER
    )


def configurations(ablation: bool = True) -> list[tuple[str, tuple[str, ...]]]:
    """``(label, overrides)``: the two controllers, then the ablation (none, each alone, all)."""
    out: list[tuple[str, tuple[str, ...]]] = [
        ("controller1", ("controller.kind=conventional",)),
        ("controller2", ("controller.kind=hybrid",)),
    ]
    if ablation:
        conv = "controller.kind=conventional"
        out.append(("ablation:none", (conv, *_ingredients(()))))
        for name in INGREDIENT_ORDER:
            out.append((f"ablation:+{name}", (conv, *_ingredients((name,)))))
        out.append(("ablation:all", (conv, *_ingredients(INGREDIENT_ORDER))))
    return out


def comparison_jobs(
    text: str,
    source: str,
    *,
    seeds: Sequence[int],
    base_overrides: Sequence[str] = (),
    ablation: bool = True,
) -> list[JobSpec]:
    specs: list[JobSpec] = []
    configs = configurations(ablation)
    for seed in seeds:
        for label, ov in configs:
            specs.append(
                JobSpec(
                    len(specs),
                    text,
                    source,
                    (*base_overrides, *ov, f"seed={seed}"),
                    label=label,
                    values={"seed": seed, "config": label},
                )
            )
    return specs


# -- statistics and verdicts -------------------------------------------------------------


def _stats(values: Sequence[float | None]) -> dict[str, Any]:
    v = [float(x) for x in values if x is not None]
    n = len(v)
    if not n:
        return {"mean": None, "std": None, "n": 0, "values": list(values)}
    mean = sum(v) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in v) / (n - 1)) if n > 1 else 0.0
    return {"mean": mean, "std": std, "n": n, "values": list(values)}


def reduction_pct(c1: float | None, c2: float | None) -> float | None:
    if c1 is None or c2 is None or c1 <= 0:
        return None
    return 100.0 * (1.0 - c2 / c1)


def reduction_verdict(red: float | None, band: tuple[float, float]) -> str:
    """``reproduced`` inside the band, else ``stronger``/``weaker``/``contradicted``."""
    if red is None:
        return "not measured"
    lo, hi = band
    if lo <= red <= hi:
        return "reproduced"
    if red > hi:
        return "stronger"
    return "weaker" if red > 0 else "contradicted"


def judge_claim(
    claim: Claim, c1: dict[str, float | None], c2: dict[str, float | None]
) -> dict[str, Any]:
    """One claim against the (mean) metrics of the two controllers."""
    parts = []
    for key in claim.metrics:
        a, b = c1.get(key), c2.get(key)
        red = reduction_pct(a, b)
        if claim.band_pct is not None:
            v = reduction_verdict(red, claim.band_pct)
        elif a is None or b is None:
            v = "not measured"
        else:
            v = "reproduced" if b < a else "contradicted"
        parts.append(
            {"metric": key, "controller1": a, "controller2": b, "reduction_pct": red, "verdict": v}
        )
    verdicts = [p["verdict"] for p in parts]
    if all(v == "reproduced" for v in verdicts):
        verdict = "reproduced"
    elif "not measured" in verdicts:
        verdict = "not measured"
    elif "contradicted" in verdicts:
        verdict = "contradicted"
    else:
        verdict = "not reproduced"
    return {
        "claim": claim.key,
        "text": claim.text,
        "tolerance": claim.tolerance,
        "band_pct": list(claim.band_pct) if claim.band_pct else None,
        "metrics": parts,
        "verdict": verdict,
        "reproduced": verdict == "reproduced",
        "explanation": _explain(claim, parts, verdict),
    }


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f} %"


def _explain(claim: Claim, parts: list[dict[str, Any]], verdict: str) -> str:
    def name(key: str) -> str:
        return "RMSE" if "rmse" in key else "MAE" if "mae" in key else "variation"

    if claim.band_pct is None:
        p = parts[0]
        if p["verdict"] == "not measured":
            return "not measured (no contact phase)"
        word = "lower" if p["verdict"] == "reproduced" else "NOT lower"
        return (
            f"Controller 2 {num(p['controller2'])} vs Controller 1 {num(p['controller1'])} "
            f"N·mm: {word} ({_pct(p['reduction_pct'])} reduction)"
        )
    lo, hi = claim.band_pct
    reds = ", ".join(
        f"{name(p['metric'])} {_pct(p['reduction_pct'])} ({p['verdict']})" for p in parts
    )
    tail = {
        "reproduced": f"inside the {lo:g}–{hi:g} % band",
        "contradicted": "at least one error is not reduced at all",
        "not measured": "a metric is missing (no contact phase?)",
    }.get(
        verdict,
        f"outside the {lo:g}–{hi:g} % band: "
        + (
            "the direction agrees, the size does not"
            if all(p["reduction_pct"] is not None and p["reduction_pct"] > 0 for p in parts)
            else "see the metrics"
        ),
    )
    return f"reductions: {reds}; {tail}"


def num(v: float | None) -> str:
    """3 significant digits (integers from 100 up)."""
    if v is None:
        return "–"
    if abs(v) >= 100:
        return f"{v:.0f}"
    return f"{v:.3g}"


def _pm(s: dict[str, Any]) -> str:
    if s["mean"] is None:
        return "–"
    return num(s["mean"]) if s["n"] <= 1 else f"{num(s['mean'])} ± {num(s['std'])}"


# -- the document ----------------------------------------------------------------------


def _same_run(a: dict[str, Any], b: dict[str, Any]) -> bool:
    keys = ("metrics", "switch", "verdict", "stability", "trace_sha256", "cycles")
    return all(a.get(k) == b.get(k) for k in keys) and "error" not in a


def build_document(
    scenario: Scenario,
    records: Sequence[dict[str, Any]],
    seeds: Sequence[int],
    *,
    ablation: bool,
    base_overrides: Sequence[str] = (),
    command: str | None = None,
) -> dict[str, Any]:
    """Everything ``compare.json`` holds, computed from the run records alone."""
    by: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(records, key=lambda r: int(r["index"])):
        by.setdefault(str(r["label"]), []).append(r)

    def metric_values(label: str, key: str) -> list[float | None]:
        return [(r.get("metrics") or {}).get(key) for r in by.get(label, [])]

    table = []
    means: dict[str, dict[str, float | None]] = {c: {} for c in CONTROLLERS}
    for m in PAPER_TABLE:
        row: dict[str, Any] = {"metric": m.key, "label": m.label, "unit": m.unit}
        for c, paper in zip(CONTROLLERS, (m.controller1, m.controller2), strict=True):
            s = _stats(metric_values(c, m.key))
            means[c][m.key] = s["mean"]
            row[c] = {
                "paper": paper,
                "emulated": s,
                "ratio": s["mean"] / paper if s["mean"] is not None else None,
            }
        s1, s2 = row["controller1"]["emulated"], row["controller2"]["emulated"]
        row["reduction_pct"] = {
            "paper": reduction_pct(m.controller1, m.controller2),
            "emulated": reduction_pct(s1["mean"], s2["mean"]),
        }
        if s1["n"] > 1 and s2["n"] > 1:
            se = math.sqrt(s1["std"] ** 2 / s1["n"] + s2["std"] ** 2 / s2["n"])
            row["distinguishable"] = abs(s1["mean"] - s2["mean"]) > 2 * se
        else:
            row["distinguishable"] = None
        table.append(row)
    claims = [judge_claim(c, means["controller1"], means["controller2"]) for c in CLAIMS]
    fidelity = fidelity_count(table)
    window = {c: {key: _stats(metric_values(c, key)) for key in WINDOW_KEYS} for c in CONTROLLERS}
    runs = {
        c: [
            {
                k: r.get(k)
                for k in (
                    "seed",
                    "verdict",
                    "switch",
                    "passed",
                    "aborted",
                    "abort_reason",
                    "faults",
                    "error",
                    "stability",
                )
            }
            for r in by.get(c, [])
        ]
        for c in CONTROLLERS
    }
    doc: dict[str, Any] = {
        "scenario": scenario.name,
        "description": scenario.description,
        "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "command": command,
        "mode": "lockstep",
        "duration_s": scenario.duration_s,
        "seeds": list(seeds),
        "overrides": list(base_overrides),
        "controller1_definition": "ours (docs/design.md §3): the hybrid step with every "
        "Controller 2 ingredient off (hil_bench.control.conventional)",
        "table": table,
        "fidelity": fidelity,
        "contact_window": window,
        "claims": claims,
        "runs": runs,
        "ablation": _ablation(by, means) if ablation else None,
    }
    return doc


def within_band(ratio: float | None, band: float = MATCH_BAND) -> bool:
    """Whether emulated / paper lies within ``1 ± band``."""
    return ratio is not None and abs(ratio - 1.0) <= band + 1e-12


def fidelity_count(table: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """All the table's ratios (emulated / paper) and how many lie within ±MATCH_BAND."""
    ratios = {f"{c}.{row['metric']}": row[c]["ratio"] for row in table for c in CONTROLLERS}
    within = sum(1 for r in ratios.values() if within_band(r))
    return {
        "band_pct": 100.0 * MATCH_BAND,
        "ratios": ratios,
        "within": within,
        "of": len(ratios),
        "text": f"{within} of {len(ratios)} within ±{100.0 * MATCH_BAND:g} %",
    }


def _diff(a: float | None, b: float | None) -> float | None:
    return a - b if a is not None and b is not None else None


def _ablation(
    by: dict[str, list[dict[str, Any]]], means: dict[str, dict[str, float | None]]
) -> dict[str, Any]:
    labels = ["ablation:none", *(f"ablation:+{n}" for n in INGREDIENT_ORDER), "ablation:all"]
    c1, c2 = means["controller1"], means["controller2"]
    rows = []
    for label in labels:
        recs = by.get(label, [])
        row: dict[str, Any] = {
            "label": label.removeprefix("ablation:"),
            "metrics": {},
            "delta": {},
            "share_pct": {},
            "verdicts": [r.get("verdict") for r in recs],
        }
        for key in METRIC_KEYS:
            s = _stats([(r.get("metrics") or {}).get(key) for r in recs])
            row["metrics"][key] = s
            d = _diff(s["mean"], c1.get(key))
            total = _diff(c2.get(key), c1.get(key))
            row["delta"][key] = d
            row["share_pct"][key] = 100.0 * d / total if d is not None and total else None
        rows.append(row)
    interaction: dict[str, float | None] = {}
    for key in METRIC_KEYS:
        singles = [r["delta"][key] for r in rows if r["label"].startswith("+")]
        total = _diff(c2.get(key), c1.get(key))
        interaction[key] = (
            total - sum(singles) if total is not None and None not in singles else None
        )
    none_ok = [
        _same_run(a, b)
        for a, b in zip(by.get("ablation:none", []), by.get("controller1", []), strict=False)
    ]
    all_ok = [
        _same_run(a, b)
        for a, b in zip(by.get("ablation:all", []), by.get("controller2", []), strict=False)
    ]
    return {
        "order": list(INGREDIENT_ORDER),
        "rows": rows,
        "interaction": interaction,
        "consistency": {
            "none_equals_controller1": bool(none_ok) and all(none_ok),
            "all_equals_controller2": bool(all_ok) and all(all_ok),
        },
    }


# -- text and Markdown -----------------------------------------------------------------


def _render(
    headers: list[str], rows: list[list[str]], markdown: bool, *, numeric: bool = True
) -> str:
    """A Markdown or aligned text table; ``numeric``: right-align all but the first column."""
    if markdown:
        lines = [
            "| " + " | ".join(headers) + " |",
            "|" + "|".join("---:" if i and numeric else "---" for i in range(len(headers))) + "|",
        ]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    w = [max(len(x) for x in col) for col in zip(headers, *rows, strict=True)]
    out = ["  ".join(h.ljust(w[i]) if i == 0 else h.rjust(w[i]) for i, h in enumerate(headers))]
    out.append("  ".join("-" * x for x in w))
    out += [
        "  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r)) for r in rows
    ]
    return "\n".join(out)


def _ratio(r: float | None) -> str:
    """The ratio, marked ``✓`` inside the ±MATCH_BAND band."""
    return num(r) + (" ✓" if within_band(r) else "") if r is not None else "–"


def window_text(doc: dict[str, Any], *, markdown: bool = False) -> str:
    """Joint 1 position error, whole run vs the fixed contact window, per controller."""
    headers = ["controller", "J1 RMSE run (deg)", "J1 MAE run (deg)"]
    headers += ["J1 RMSE contact window (deg)", "J1 MAE contact window (deg)"]
    rows = []
    table = {r["metric"]: r for r in doc["table"]}
    for c in CONTROLLERS:
        w = doc["contact_window"][c]
        rows.append(
            [
                c,
                _pm(table["joint1_position_rmse_deg"][c]["emulated"]),
                _pm(table["joint1_position_mae_deg"][c]["emulated"]),
                _pm(w["joint1_position_rmse_contact_deg"]),
                _pm(w["joint1_position_mae_contact_deg"]),
            ]
        )
    return _render(headers, rows, markdown)


def table_text(doc: dict[str, Any], *, markdown: bool = False) -> str:
    seeds = doc["seeds"]
    emu = "emulated" if len(seeds) == 1 else f"emulated (mean ± sd, {len(seeds)} seeds)"
    headers = [
        "metric",
        "C1 paper",
        f"C1 {emu}",
        "C1 ratio",
        "C2 paper",
        f"C2 {emu}",
        "C2 ratio",
        "reduction paper",
        "reduction emulated",
    ]
    rows = []
    for r in doc["table"]:
        c1, c2 = r["controller1"], r["controller2"]
        red = _pct(r["reduction_pct"]["emulated"])
        if r["distinguishable"] is False:
            red += " (within noise)"
        rows.append(
            [
                f"{r['label']} ({r['unit']})",
                num(c1["paper"]),
                _pm(c1["emulated"]),
                _ratio(c1["ratio"]),
                num(c2["paper"]),
                _pm(c2["emulated"]),
                _ratio(c2["ratio"]),
                _pct(r["reduction_pct"]["paper"]),
                red,
            ]
        )
    return _render(headers, rows, markdown)


def claims_text(doc: dict[str, Any], *, markdown: bool = False) -> str:
    headers = ["paper's claim", "tolerance", "emulated", "verdict"]
    rows = [
        [c["text"], c["tolerance"], c["explanation"], c["verdict"].upper()] for c in doc["claims"]
    ]
    return _render(headers, rows, markdown, numeric=False)


def runs_text(doc: dict[str, Any], *, markdown: bool = False) -> str:
    headers = [
        "controller",
        "seed",
        "switches",
        "first switch",
        "overshoot",
        "settling",
        "contact lost",
        "stability",
    ]
    rows = []
    for c in CONTROLLERS:
        for r in doc["runs"][c]:
            sw = r.get("switch") or {}
            rows.append(
                [
                    c,
                    str(r.get("seed")),
                    str(sw.get("count", "–")),
                    f"{sw['t_s']:.3f} s" if sw.get("t_s") is not None else "–",
                    _pct(sw.get("overshoot_pct")),
                    f"{sw['settling_time_s']:.3f} s"
                    if sw.get("settling_time_s") is not None
                    else "–",
                    "yes" if sw.get("contact_lost") else "no",
                    str(r.get("verdict")) + (f" ({r['error']})" if r.get("error") else ""),
                ]
            )
    return _render(headers, rows, markdown)


def ablation_text(doc: dict[str, Any], *, markdown: bool = False) -> str:
    ab = doc["ablation"]
    if ab is None:
        return ""
    headers = ["configuration", *(SHORT[k] for k in METRIC_KEYS)]
    rows = []
    for r in ab["rows"]:
        cells = [r["label"]]
        for k in METRIC_KEYS:
            s = r["metrics"][k]
            cell = _pm(s)
            if r["label"] != "none" and r["delta"][k] is not None:
                share = r["share_pct"][k]
                cell += f" (Δ {r['delta'][k]:+.3g}" + (
                    f", {round(share)} %)" if share is not None else ")"
                )
            cells.append(cell)
        rows.append(cells)
    rows.append(
        [
            "interaction (all − C1 − Σ single Δ)",
            *(f"{v:+.3g}" if v is not None else "–" for v in ab["interaction"].values()),
        ]
    )
    return _render(headers, rows, markdown)


def markdown(doc: dict[str, Any]) -> str:
    seeds = doc["seeds"]
    lines = [
        f"## {doc['scenario']}: Controller 1 vs Controller 2",
        "",
        f"Measured {doc['date']} with `{doc['command'] or 'hil-bench compare'}` "
        f"(lock-step, {doc['duration_s']:g} s, seed{'s' if len(seeds) > 1 else ''} "
        f"{', '.join(map(str, seeds))}"
        + (
            f"; overrides {', '.join(f'`{o}`' for o in doc['overrides'])}"
            if doc["overrides"]
            else ""
        )
        + ").",
        "Controller 1 is our definition of the paper's conventional controller "
        "(docs/design.md §3). "
        "Ratio = emulated / paper (✓: within ±30 %); reduction = 1 − C2/C1; "
        "MAE is the maximum absolute error.",
        "",
        table_text(doc, markdown=True),
        "",
        f"**{doc['fidelity']['text']}** (the ten ratios, mean over seeds).",
        "",
        "Joint 1 position error over the whole run and over a fixed contact window "
        "(1 s from switch + 0.3 s):",
        "",
        window_text(doc, markdown=True),
        "",
        "### The paper's claims",
        "",
        claims_text(doc, markdown=True),
        "",
        "### The runs",
        "",
        runs_text(doc, markdown=True),
    ]
    if doc.get("snrf") is not None:
        lines += [
            "",
            "### The SNRF shape factor a: 10 s/rad or 10 s/deg?",
            "",
            f"Controller 2, seed {doc['snrf']['seed']}, with the paper's a = 10 in either unit. "
            "Free space (0.1 s to the switch), where joint 1 rests and its velocity error is "
            "the noisy velocity estimate alone: the share of cycles in which that noise alone "
            "drives tanh(a·θ̇e1) beyond 0.76, and the RMS cycle-to-cycle command change "
            "(chatter).",
            "",
            snrf_text(doc["snrf"], markdown=True),
        ]
    rob = doc.get("robustness")
    if rob is not None:
        lines += [
            "",
            "### Robustness (one plant change at a time)",
            "",
            f"**{rob['text']}.** Each cell: mean Controller 1 → Controller 2 (✗: C2 not lower).",
            "",
            robustness_text(rob, markdown=True),
        ]
    if doc["ablation"] is not None:
        cons = doc["ablation"]["consistency"]
        lines += [
            "",
            "### Ablation (from Controller 1, one ingredient alone, then all)",
            "",
            "Each cell: value (Δ from Controller 1, share of the C1 → C2 change).",
            "",
            ablation_text(doc, markdown=True),
            "",
            "Ablation 'none' equals Controller 1: "
            f"{'yes' if cons['none_equals_controller1'] else 'NO'}; 'all' equals Controller 2: "
            f"{'yes' if cons['all_equals_controller2'] else 'NO'} "
            "(metrics and trace hash).",
        ]
    return "\n".join(lines) + "\n"


def console_text(doc: dict[str, Any]) -> str:
    seeds = doc["seeds"]
    parts = [
        f"{doc['scenario']}: Controller 1 (conventional, ours) vs Controller 2 (hybrid), "
        f"lock-step, seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}",
        "",
        table_text(doc),
        f"{doc['fidelity']['text']} (ratio = emulated / paper)",
        "",
        window_text(doc),
        "",
        "Claims:",
    ]
    for c in doc["claims"]:
        parts.append(f"  [{c['verdict'].upper()}] {c['text']}")
        parts.append(f"      {c['explanation']}")
        parts.append(f"      tolerance: {c['tolerance']}")
    parts += ["", runs_text(doc)]
    if doc.get("snrf") is not None:
        parts += ["", "SNRF shape factor, both readings (Controller 2):", snrf_text(doc["snrf"])]
    rob = doc.get("robustness")
    if rob is not None:
        parts += ["", f"Robustness: {rob['text']}", robustness_text(rob)]
    if doc["ablation"] is not None:
        cons = doc["ablation"]["consistency"]
        parts += [
            "",
            "Ablation (value, Δ from Controller 1, share of the C1→C2 change):",
            ablation_text(doc),
            f"  none == Controller 1: {cons['none_equals_controller1']}, "
            f"all == Controller 2: {cons['all_equals_controller2']}",
        ]
    return "\n".join(parts)


# -- robustness: does the conclusion survive a different plant? ---------------------------

#: Factors of the friction parameters in the robustness grid (issue 11: each ±30 %).
FRICTION_FACTORS = (0.7, 1.3)
#: Plate stiffnesses of the robustness grid, N·mm/deg (issue 11: 200-2000).
PLATE_STIFFNESSES_NMM_PER_DEG = (200.0, 500.0, 1000.0, 2000.0)
#: Sensor noise factor of the robustness grid (issue 11: ×2).
NOISE_FACTOR = 2.0


_MU_KEY = "plant.plate.tangential_friction_coeff"


def _g(v: float) -> str:
    return f"{v:.6g}"


def robustness_cases(plant: PlantParams) -> list[tuple[str, tuple[str, ...]]]:
    """``(label, overrides)``: the nominal plant, then one change at a time.

    Friction parameters, each scaled on both actuators together: the dry level
    (static and Coulomb together, so the stiction margin scales with it), the
    stiction margin alone (static − Coulomb, Coulomb kept), the viscous
    coefficient, the load-dependent coefficient, and the pad's tangential
    friction coefficient. Then the plate stiffness over 200-2000 N·mm/deg and the
    torque-sensor noise doubled (its slow part too, when it is on).
    """
    cases: list[tuple[str, tuple[str, ...]]] = [("nominal", ())]
    for k in PLATE_STIFFNESSES_NMM_PER_DEG:
        cases.append((f"plate K_e {k:g} N·mm/deg", (f"plant.plate.stiffness_nmm_per_deg={k:g}",)))
    acts = (("actuator1", plant.actuator1), ("actuator2", plant.actuator2))
    for f in FRICTION_FACTORS:
        pct = f"{100.0 * (f - 1.0):+.0f} %"
        dry: list[str] = []
        margin: list[str] = []
        visc: list[str] = []
        load: list[str] = []
        for name, a in acts:
            key = f"plant.{name}."
            dry += [
                f"{key}static_friction_nmm={_g(a.static_friction_nmm * f)}",
                f"{key}coulomb_friction_nmm={_g(a.coulomb_friction_nmm * f)}",
            ]
            m = a.static_friction_nmm - a.coulomb_friction_nmm
            margin.append(f"{key}static_friction_nmm={_g(a.coulomb_friction_nmm + m * f)}")
            visc.append(f"{key}viscous_nmm_per_deg_s={_g(a.viscous_nmm_per_deg_s * f)}")
            load.append(f"{key}load_friction_coeff={_g(a.load_friction_coeff * f)}")
        mu = plant.plate.tangential_friction_coeff * f
        cases += [
            (f"dry friction {pct}", tuple(dry)),
            (f"stiction margin {pct}", tuple(margin)),
            (f"viscous friction {pct}", tuple(visc)),
            (f"load-dependent friction {pct}", tuple(load)),
            (f"pad friction coefficient {pct}", (f"{_MU_KEY}={_g(mu)}",)),
        ]
    sp = plant.sensors
    noise = [f"plant.sensors.torque_noise_sigma_nmm={_g(sp.torque_noise_sigma_nmm * NOISE_FACTOR)}"]
    if sp.torque_noise_slow_sigma_nmm > 0.0:  # the slow part scales with the floor
        slow = sp.torque_noise_slow_sigma_nmm * NOISE_FACTOR
        noise.append(f"plant.sensors.torque_noise_slow_sigma_nmm={_g(slow)}")
    cases.append((f"sensor noise ×{NOISE_FACTOR:g}", tuple(noise)))
    return cases


def robustness_jobs(
    text: str,
    source: str,
    cases: Sequence[tuple[str, tuple[str, ...]]],
    *,
    seeds: Sequence[int],
    base_overrides: Sequence[str] = (),
) -> list[JobSpec]:
    specs: list[JobSpec] = []
    for case, case_ov in cases:
        for seed in seeds:
            for label, ov in configurations(ablation=False):
                specs.append(
                    JobSpec(
                        len(specs),
                        text,
                        source,
                        (*base_overrides, *case_ov, *ov, f"seed={seed}"),
                        label=label,
                        values={"case": case, "seed": seed, "config": label},
                    )
                )
    return specs


def robustness_document(
    cases: Sequence[tuple[str, tuple[str, ...]]],
    records: Sequence[dict[str, Any]],
    seeds: Sequence[int],
) -> dict[str, Any]:
    """Per case: both controllers' mean metrics and whether Controller 2 is better on all five.

    "Better" is the paper's conclusion: a lower mean (over seeds) on every metric. The
    per-seed count says how often it holds run by run.
    """
    rows = []
    for case, ov in cases:
        recs = [r for r in records if r["values"].get("case") == case]
        means: dict[str, dict[str, float | None]] = {}
        for c in CONTROLLERS:
            mine = [r for r in recs if r["label"] == c]
            means[c] = {
                k: _stats([(r.get("metrics") or {}).get(k) for r in mine])["mean"]
                for k in METRIC_KEYS
            }
        better = {k: _lower(means["controller2"][k], means["controller1"][k]) for k in METRIC_KEYS}
        per_seed = 0
        for seed in seeds:
            m = {
                r["label"]: r.get("metrics") or {} for r in recs if r["values"].get("seed") == seed
            }
            if len(m) == 2 and all(
                _lower(m["controller2"].get(k), m["controller1"].get(k)) for k in METRIC_KEYS
            ):
                per_seed += 1
        broken = [
            f"{r['label']} seed {r['values']['seed']}: {r.get('error') or r.get('abort_reason')}"
            for r in recs
            if r.get("error") or r.get("aborted")
        ]
        rows.append(
            {
                "case": case,
                "overrides": list(ov),
                "means": means,
                "controller2_better": better,
                "holds": all(better.values()),
                "seeds_holding": per_seed,
                "broken_runs": broken,
            }
        )
    holds = sum(1 for r in rows if r["holds"])
    return {
        "seeds": list(seeds),
        "cases": rows,
        "holds": holds,
        "of": len(rows),
        "text": f"Controller 2 better on all five metrics in {holds} of {len(rows)} cases "
        f"(means over {len(seeds)} seed{'s' if len(seeds) > 1 else ''})",
    }


def _lower(a: float | None, b: float | None) -> bool:
    return a is not None and b is not None and a < b


def robustness_text(rob: dict[str, Any], *, markdown: bool = False) -> str:
    headers = ["case", *(f"{SHORT[k]} C1 → C2" for k in METRIC_KEYS), "C2 better on all", "seeds"]
    rows = []
    for r in rob["cases"]:
        cells = [r["case"]]
        for k in METRIC_KEYS:
            a, b = r["means"]["controller1"][k], r["means"]["controller2"][k]
            cells.append(f"{num(a)} → {num(b)}" + ("" if r["controller2_better"][k] else " ✗"))
        cells.append("yes" if r["holds"] else "NO")
        cells.append(f"{r['seeds_holding']}/{len(rob['seeds'])}")
        rows.append(cells)
    return _render(headers, rows, markdown)


# -- the SNRF shape factor: which unit? ------------------------------------------------------

#: The paper's a = 10 read per degree, in the parameter's unit (s/rad): 10 s/deg = 572.96 s/rad.
STEEP_SNRF_S_PER_RAD = 10.0 * 180.0 / math.pi
SNRF_KEY = "controller.gains.snrf_shape_s_per_rad"


def chatter_metrics(
    buf: TraceBuffer, switch_t_s: float | None, a_s_per_deg: float
) -> dict[str, Any]:
    """How much the friction compensation switches on noise, in free space (before the switch).

    Joint 1 is held at rest there, so its velocity error is the noisy velocity estimate
    alone: ``saturated_fraction`` is the share of cycles with ``|a·θ̇e1| > 1`` (tanh beyond
    76 % of u_ms on noise), ``command_step_rms_nmm`` the RMS cycle-to-cycle change of the
    actuator commands (chatter), ``velocity_noise_deg_s`` the spread of the estimate.
    """
    t = buf.column("t_s")
    end = switch_t_s if switch_t_s is not None else float(t[-1])
    free = (t >= 0.1) & (t < end)  # after the first 0.1 s (the enable transient)
    de1 = (buf.column("ref_vel1_deg_s") - buf.column("vel1_deg_s"))[free]
    cmd = np.stack([buf.column("cmd1_nmm")[free], buf.column("cmd2_nmm")[free]])
    steps = np.diff(cmd, axis=1)
    return {
        "velocity_noise_deg_s": float(np.std(de1)) if de1.size else None,
        "saturated_fraction": float(np.mean(np.abs(a_s_per_deg * de1) > 1.0)) if de1.size else None,
        "command_step_rms_nmm": float(np.sqrt(np.mean(steps * steps))) if steps.size else None,
    }


def snrf_readings(
    text: str,
    source: str,
    *,
    seed: int,
    base_overrides: Sequence[str],
    shallow: tuple[dict[str, Any], RunResult | None],
) -> dict[str, Any]:
    """Controller 2 with the paper's a read as 10 s/rad and as 10 s/deg, side by side.

    ``shallow`` is the first seed's Controller 2 run (record, result) as configured; the
    steep reading is one more run, same seed, with ``a = 10 s/deg``.
    """
    rows = []
    spec = JobSpec(
        0,
        text,
        source,
        (
            *base_overrides,
            "controller.kind=hybrid",
            f"{SNRF_KEY}={STEEP_SNRF_S_PER_RAD:.6f}",
            f"seed={seed}",
        ),
        label="controller2 a=10 s/deg",
        values={"seed": seed},
    )
    steep = run_one(spec)
    configured = _configured_shape(text, source, base_overrides)
    for name, shape_s_per_rad, (rec, res) in (
        ("as configured", configured, shallow),
        ("10 s/deg", STEEP_SNRF_S_PER_RAD, steep),
    ):
        a = shape_s_per_deg(shape_s_per_rad)
        chat = (
            chatter_metrics(res.trace, (rec.get("switch") or {}).get("t_s"), a)
            if res is not None
            else {}
        )
        rows.append(
            {
                "reading": name,
                "shape_s_per_rad": shape_s_per_rad,
                "shape_s_per_deg": a,
                "metrics": {k: (rec.get("metrics") or {}).get(k) for k in METRIC_KEYS},
                "chatter": chat,
                "verdict": rec.get("verdict"),
            }
        )
    return {"seed": seed, "readings": rows}


def _configured_shape(text: str, source: str, base_overrides: Sequence[str]) -> float:
    sc = load_scenario_text(text, source, (*base_overrides, "controller.kind=hybrid"))
    return float(sc.controller.gains.snrf_shape_s_per_rad)


def snrf_text(snrf: dict[str, Any], *, markdown: bool = False) -> str:
    headers = [
        "a",
        "s/deg",
        *(SHORT[k] for k in METRIC_KEYS),
        "θ̇ noise (deg/s)",
        "|a·θ̇e1| > 1",
        "Δu RMS (N·mm/cycle)",
    ]
    rows = []
    for r in snrf["readings"]:
        c = r["chatter"]
        frac = c.get("saturated_fraction")
        rows.append(
            [
                f"{r['reading']} ({num(r['shape_s_per_rad'])} s/rad)",
                f"{r['shape_s_per_deg']:.4g}",
                *(num(r["metrics"][k]) for k in METRIC_KEYS),
                num(c.get("velocity_noise_deg_s")),
                "–" if frac is None else f"{100.0 * frac:.0f} %",
                num(c.get("command_step_rms_nmm")),
            ]
        )
    return _render(headers, rows, markdown)


# -- running it ------------------------------------------------------------------------


@dataclass
class CompareResult:
    document: dict[str, Any]
    records: list[dict[str, Any]]
    runs: dict[str, RunResult]  # the first seed's two runs (traces for the figure)
    outputs: dict[str, str]
    interrupted: bool = False  # Ctrl-C: the document covers the runs that finished
    reused: int = 0  # records taken over from an earlier, interrupted comparison


def run_compare(
    path: Path,
    *,
    seeds: int = 1,
    base_overrides: Sequence[str] = (),
    ablation: bool = True,
    robustness: bool = False,
    out_dir: Path | None = None,
    workers: int | None = None,
    dask: str | None = None,
    command: str | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    resume: bool = False,
) -> CompareResult:
    """Run the comparison; with ``out_dir`` write compare.json/.md/.png/.rrd there.

    ``robustness``: also run ``robustness_cases`` (each over the same seeds) and add
    how many keep the paper's conclusion.

    Each finished run's record goes to ``out_dir/results.jsonl`` at once. On
    ``KeyboardInterrupt`` the document is built from the runs that finished
    (``interrupted``), so compare.json and compare.md exist either way.
    ``resume`` takes over the records of an earlier comparison in ``out_dir``
    with the same jobs and runs only the rest; the first seed's two controller
    runs always run again (in lock-step they are identical), because the
    recording and the figure need their traces.
    """
    if seeds < 1:
        raise ValueError("seeds must be at least 1")
    text = read_scenario_text(path)
    source = str(path)
    base = load_scenario_text(text, source, tuple(base_overrides))
    seed_list = [base.seed + i for i in range(seeds)]
    specs = comparison_jobs(
        text, source, seeds=seed_list, base_overrides=base_overrides, ablation=ablation
    )
    for _label, ov in configurations(ablation):  # every configuration must validate
        load_scenario_text(text, source, (*base_overrides, *ov))
    cases = robustness_cases(base.plant) if robustness else []
    for _case, ov in cases:
        load_scenario_text(text, source, (*base_overrides, *ov))
    rob_specs = robustness_jobs(text, source, cases, seeds=seed_list, base_overrides=base_overrides)
    rob_specs = [dataclasses.replace(s, index=len(specs) + s.index) for s in rob_specs]
    total = len(specs) + len(rob_specs)
    headline = [s for s in specs if s.label in CONTROLLERS and s.values["seed"] == seed_list[0]]
    previous: dict[int, dict[str, Any]] = {}
    jsonl: Path | None = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        jsonl = out_dir / RESULTS_FILE
        if resume:
            previous = load_previous_records(jsonl, [*specs, *rob_specs])
            for s in headline:
                previous.pop(s.index, None)
        with jsonl.open("w", encoding="utf-8") as f:
            for i in sorted(previous):
                f.write(json.dumps(previous[i], allow_nan=False) + "\n")
    done: list[dict[str, Any]] = list(previous.values())
    fh = jsonl.open("a", encoding="utf-8") if jsonl is not None else None

    def take(rec: dict[str, Any]) -> None:
        done.append(rec)
        if fh is not None:
            fh.write(json.dumps(rec, allow_nan=False) + "\n")
            fh.flush()
        if progress is not None:
            progress(len(done), total, rec)
        ctrl_c.stop_if_came()  # as in ``execute``: a lost Ctrl-C stops after this result

    rest = [s for s in [*specs, *rob_specs] if s not in headline and s.index not in previous]
    outputs: dict[str, str] = {}
    trace: RerunTrace | None = None
    if out_dir is not None:
        trace = RerunTrace(out_dir / "compare.rrd", roots=list(CONTROLLERS))
        outputs["recording"] = str(out_dir / "compare.rrd")
    runs: dict[str, RunResult] = {}
    snrf: dict[str, Any] | None = None
    interrupted = False
    try:
        try:
            for spec in headline:
                rec, result = run_one(spec, trace=trace, root=spec.label)
                if result is not None:
                    runs[spec.label] = result
                take(rec)
        finally:
            if trace is not None:
                trace.close()
        headline_recs = {r["label"]: r for r in done if r["index"] in {s.index for s in headline}}
        if "controller2" in headline_recs:
            snrf = snrf_readings(
                text,
                source,
                seed=seed_list[0],
                base_overrides=base_overrides,
                shallow=(headline_recs["controller2"], runs.get("controller2")),
            )
        execute(rest, workers=workers, dask=dask, on_result=take)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if fh is not None:
            fh.close()
    rob_index = {s.index for s in rob_specs}
    records = sorted(
        (r for r in done if int(r["index"]) not in rob_index), key=lambda r: int(r["index"])
    )
    rob_records = sorted(
        (r for r in done if int(r["index"]) in rob_index), key=lambda r: int(r["index"])
    )
    doc = build_document(
        base, records, seed_list, ablation=ablation, base_overrides=base_overrides, command=command
    )
    doc["robustness"] = robustness_document(cases, rob_records, seed_list) if robustness else None
    doc["snrf"] = snrf
    if out_dir is not None:
        if len(runs) == 2:
            from hil_bench.output import plots

            sw = {
                c: (r.get("switch") or {}).get("t_s")
                for c in CONTROLLERS
                for r in records
                if r["label"] == c and r["values"]["seed"] == seed_list[0]
            }
            plots.compare_figure(
                {c: runs[c].trace for c in CONTROLLERS},
                sw,
                target_nmm=base.controller.contact.target_nmm,
                title=f"{base.name}: Controller 1 vs Controller 2 (seed {seed_list[0]}; "
                f"table panel: mean over {len(seed_list)} seed{'s' if len(seed_list) > 1 else ''})",
                path=out_dir / "compare.png",
                table=doc["table"],
                band=MATCH_BAND,
            )
            outputs["figure"] = str(out_dir / "compare.png")
        outputs["json"] = str(out_dir / "compare.json")
        outputs["markdown"] = str(out_dir / "compare.md")
        doc["outputs"] = outputs
        doc["records"] = records
        if robustness:
            doc["robustness_records"] = rob_records
        doc["interrupted"] = interrupted
        doc["finished"] = len(records) + len(rob_records)
        doc["jobs"] = total
        write_json(out_dir / "compare.json", doc)
        (out_dir / "compare.md").write_text(markdown(doc), encoding="utf-8")
    return CompareResult(doc, records, runs, outputs, interrupted, len(previous))
