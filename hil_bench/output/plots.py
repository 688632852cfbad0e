"""Figures for ``compare`` and ``sweep`` (matplotlib, Agg canvas, no pyplot state).

Each function builds its own ``Figure`` on an Agg canvas and writes a PNG and,
beside it, an SVG of the same name (vector, for papers and zooming), so it is
safe from threads and needs no display. Axes are labelled in words with their
unit, from the declared parameters, never with raw key paths.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from matplotlib import rc_context
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import LogFormatterSciNotation

from hil_bench.output.trace import TraceBuffer

if TYPE_CHECKING:
    from hil_bench.experiments.sweep import Axis, SweepResult

Array = npt.NDArray[np.float64]

#: Verdict -> (colour, one-letter cell label).
VERDICT_STYLE: dict[str, tuple[str, str]] = {
    "stable": ("#4caf50", "S"),
    "oscillating": ("#ff9800", "O"),
    "contact_lost": ("#7e57c2", "L"),
    "fault": ("#e53935", "F"),
    "no_contact": ("#bdbdbd", "N"),
    "undetermined": ("#eeeeee", "?"),
    "error": ("#212121", "E"),
}
RUN_STYLE = {
    "controller1": ("#d62728", "Controller 1 (conventional)"),
    "controller2": ("#1f77b4", "Controller 2 (hybrid)"),
}


#: Vector copies written next to each PNG.
VECTOR_FORMATS = (".svg",)
PNG_DPI = 150


def _save(fig: Figure, path: Path) -> Path:
    """The PNG at ``path`` and an SVG beside it; returns the PNG's path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=PNG_DPI)
    # The layout is in figure fractions, done by that draw: kept, not computed again for
    # each copy (it was half of a stability map's cost).
    fig.set_layout_engine("none")
    with rc_context({"svg.fonttype": "none"}):  # text stays text: searchable, editable
        for suffix in VECTOR_FORMATS:
            fig.savefig(path.with_suffix(suffix))
    return path


_UNIT_WORDS = {"nmm", "deg", "s", "us", "ms", "hz", "pct", "per", "sample", "rad", "s2", "coeff"}


def axis_label(key: str) -> str:
    """``plant.plate.stiffness_nmm_per_deg`` -> ``Environment stiffness K_e [N·mm/deg]``.

    The words are the first clause of the parameter's declared reason when it is
    short, else the key's last two parts in words; the unit is the declared one.
    """
    from hil_bench.scenario.keys import settable_keys

    row = next((r for r in settable_keys() if r["key"] == key), None)
    if row is None:
        return key
    doc = str(row["doc"])
    words = doc
    for sep in (" (", ";", ",", ":", ". "):
        words = words.split(sep)[0]
    words = words.strip().rstrip(".")
    if not words or len(words) > 40:
        parts = " ".join(key.split(".")[-2:]).replace("_", " ").split()
        words = " ".join(p for p in parts if p not in _UNIT_WORDS) or key
    unit = str(row["unit"])
    if unit.startswith("1 (") and unit.endswith(")"):
        unit = unit[3:-1]
    return f"{words} [{unit}]" if unit and unit != "1" else words


def _value_at(data: Any, key: str) -> Any:
    for part in key.split("."):
        if not isinstance(data, dict) or part not in data:
            return None
        data = data[part]
    return data


def operating_point(result: SweepResult) -> dict[str, float] | None:
    """The swept keys' values in the scenario itself (its file plus the base overrides)."""
    from hil_bench.scenario.schema import ScenarioError, load_scenario

    try:
        sc = load_scenario(Path(result.source), result.base_overrides)
    except (ScenarioError, OSError):
        return None
    data = sc.model_dump()
    point = {}
    for a in result.axes:
        v = _value_at(data, a.key)
        if not isinstance(v, int | float) or isinstance(v, bool):
            return None
        point[a.key] = float(v)
    return point


def compare_figure(
    runs: dict[str, TraceBuffer],
    switch_t_s: dict[str, float | None],
    *,
    target_nmm: float,
    title: str,
    path: Path,
    table: Sequence[dict[str, Any]] | None = None,
    band: float = 0.3,
) -> Path:
    """Flexion torque vs target (switch marked), abduction position error, actuator commands;
    with ``table`` (compare's rows) a last panel with each figure against the paper's."""
    fig = Figure(figsize=(10, 12 if table else 9), layout="constrained")
    if table:
        axes = fig.subplots(4, 1, gridspec_kw={"height_ratios": [1, 1, 1, 1.1]})
        ax_t, ax_e, ax_u, ax_p = axes
        ax_e.sharex(ax_t)
        ax_u.sharex(ax_t)
        _paper_panel(ax_p, table, band)
    else:
        ax_t, ax_e, ax_u = fig.subplots(3, 1, sharex=True)
    for name, buf in runs.items():
        colour, label = RUN_STYLE.get(name, ("#555555", name))
        t = buf.column("t_s")
        ax_t.plot(t, buf.column("text2_nmm"), color=colour, lw=1.0, label=f"{label}: T_ext")
        ax_t.plot(t, buf.column("td2_nmm"), color=colour, lw=0.8, ls=":", label=f"{label}: T_d")
        ts = switch_t_s.get(name)
        if ts is not None:
            for ax in (ax_t, ax_e, ax_u):
                ax.axvline(
                    ts,
                    color=colour,
                    lw=0.8,
                    ls="--",
                    label=f"{label}: switch at {ts:.3f} s" if ax is ax_t else None,
                )
        ax_e.plot(
            t,
            buf.column("ref_pos1_deg") - buf.column("pos1_deg"),
            color=colour,
            lw=1.0,
            label=label,
        )
        ax_u.plot(t, buf.column("cmd1_nmm"), color=colour, lw=1.0, label=f"{label}: actuator 1")
        ax_u.plot(
            t, buf.column("cmd2_nmm"), color=colour, lw=1.0, ls="--", label=f"{label}: actuator 2"
        )
    ax_t.axhline(target_nmm, color="black", lw=0.8, label=f"target {target_nmm:g} N·mm")
    ax_t.set_ylabel("flexion external torque [N·mm]")
    ax_t.set_title("Joint 2 (flexion): external torque against the target")
    ax_e.set_ylabel("θ1,d − θ1 [deg]")
    ax_e.set_title("Joint 1 (abduction): position error")
    ax_u.set_ylabel("command [N·mm]")
    ax_u.set_title("Actuator commands")
    ax_u.set_xlabel("time [s]")
    for ax in (ax_t, ax_e, ax_u):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, path)


def _paper_panel(ax: Axes, table: Sequence[dict[str, Any]], band: float) -> None:
    """Emulated / paper for the ten table figures; the paper's values are the line at 1."""
    names = list(RUN_STYLE)
    x = np.arange(len(table), dtype=np.float64)
    width = 0.38
    ax.axhspan(1.0 - band, 1.0 + band, color="#4caf50", alpha=0.12, label=f"paper ±{band:.0%}")
    ax.axhline(1.0, color="black", lw=1.0, label="paper's value")
    top = 1.0 + band
    for j, name in enumerate(names):
        colour, label = RUN_STYLE[name]
        ratios = [row[name]["ratio"] for row in table]
        values = [np.nan if r is None else float(r) for r in ratios]
        pos = x + (j - 0.5) * width
        ax.bar(pos, values, width, color=colour, alpha=0.8, label=label)
        for px, row, v in zip(pos, table, values, strict=True):
            if np.isfinite(v):
                top = max(top, v)
                ax.annotate(
                    f"{row[name]['emulated']['mean']:.3g}\n(paper {row[name]['paper']:g})",
                    (px, v),
                    ha="center",
                    va="bottom",
                    fontsize=6,
                )
    ax.set_xticks(x)
    ax.set_xticklabels([f"{row['label']}\n[{row['unit']}]" for row in table], fontsize=7)
    ax.set_ylim(0.0, 1.2 * top)
    ax.set_ylabel("emulated / paper")
    ax.set_title("The paper's table: each figure against the paper's value (= 1)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")


def _edges(values: Sequence[float], log: bool) -> Array:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 1:
        return np.array([v[0] / 1.5, v[0] * 1.5]) if log else np.array([v[0] - 0.5, v[0] + 0.5])
    if log:
        mids = np.sqrt(v[:-1] * v[1:])
        return np.concatenate([[v[0] ** 2 / mids[0]], mids, [v[-1] ** 2 / mids[-1]]])
    mids = (v[:-1] + v[1:]) / 2
    return np.concatenate([[2 * v[0] - mids[0]], mids, [2 * v[-1] - mids[-1]]])


_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


class PlainLogFormatter(LogFormatterSciNotation):
    """A log axis's tick labels in plain text (``10⁻²``, ``2×10⁻¹``), not mathtext.

    Parsing the mathtext labels was a third of drawing a stability map.
    """

    def __call__(self, x: float, pos: int | None = None) -> str:
        label = super().__call__(x, pos)
        m = re.fullmatch(r"\$\\mathdefault\{(.*)\}\$", label)
        if m is None:
            return label
        body = m.group(1).replace(r"\times", "×")
        return re.sub(r"\^\{(-?\d+)\}", lambda e: e.group(1).translate(_SUPERSCRIPT), body)


def _log_scale(ax: Axes, which: str) -> None:
    """A log scale on ``ax``'s ``which`` axis ("x" or "y"), labelled by ``PlainLogFormatter``."""
    getattr(ax, f"set_{which}scale")("log")
    axis = getattr(ax, f"{which}axis")
    axis.set_major_formatter(PlainLogFormatter())
    axis.set_minor_formatter(PlainLogFormatter(labelOnlyBase=False))


def _axis_coords(axis: Axis) -> tuple[Array, bool, list[str] | None]:
    """Cell edges, log scale?, categorical tick labels."""
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in axis.values)
    if axis.spacing == "list" or not numeric:
        if numeric and sorted(axis.values) == list(axis.values) and len(axis.values) > 1:
            return _edges([float(v) for v in axis.values], False), False, None
        cells = np.arange(len(axis.values) + 1, dtype=np.float64) - 0.5
        return cells, False, [str(v) for v in axis.values]
    log = axis.spacing == "log10"
    return _edges([float(v) for v in axis.values], log), log, None


def _legend(ax: Axes, verdicts: set[str]) -> None:
    lines, _ = ax.get_legend_handles_labels()
    handles: list[Any] = [
        Patch(facecolor=VERDICT_STYLE[v][0], label=f"{VERDICT_STYLE[v][1]} {v}")
        for v in VERDICT_STYLE
        if v in verdicts
    ]
    ax.legend(handles=handles + lines, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))


def _verdict_cells(
    ax: Axes, x_edges: Any, y_edges: Any, grid: np.ndarray, cmap: ListedColormap
) -> None:
    """One cell per run, coloured by its verdict's index in ``VERDICT_STYLE`` (NaN: not run)."""
    ax.pcolormesh(
        x_edges,
        y_edges,
        np.ma.masked_invalid(grid),
        cmap=cmap,
        vmin=-0.5,
        vmax=len(VERDICT_STYLE) - 0.5,
        edgecolors="white",
        linewidth=0.5,
    )


def sweep_figure(result: SweepResult, path: Path) -> Path | None:
    """A verdict heat map (2 axes, with the paper's bound for K_e × K_fi) or strip (1 axis)."""
    from hil_bench.scenario.schema import KFI_KEY

    axes = result.axes
    by_index = {int(r["index"]): r for r in result.records}
    names = list(VERDICT_STYLE)
    cmap = ListedColormap([VERDICT_STYLE[v][0] for v in names])
    fig = Figure(figsize=(9, 6), layout="constrained")
    ax = fig.subplots()
    seen = {str(r["verdict"]) for r in result.records}
    point = operating_point(result)
    title = f"{result.scenario}: stability verdicts ({len(result.records)}/{result.total} runs)"
    if len(axes) == 1:
        a = axes[0]
        xe, log, cats = _axis_coords(a)
        grid = np.full((1, len(a.values)), np.nan)
        for i in range(len(a.values)):
            r = by_index.get(i)
            if r is not None:
                grid[0, i] = names.index(r["verdict"])
        _verdict_cells(ax, xe, [0, 1], grid, cmap)
        if log:
            _log_scale(ax, "x")
        if cats is not None:
            ax.set_xticks(range(len(cats)), cats)
        ax.set_yticks([])
        ax.set_xlabel(axis_label(a.key))
        if point is not None and cats is None:
            ax.axvline(
                point[a.key],
                color="black",
                lw=2.0,
                ls="--",
                label=f"this scenario: {point[a.key]:g}",
            )
    elif len(axes) == 2:
        if result.stability is not None and axes[0].key == KFI_KEY:
            ax_x, ax_y, transpose = axes[1], axes[0], True
        else:
            ax_x, ax_y, transpose = axes[0], axes[1], False
        xe, xlog, xcats = _axis_coords(ax_x)
        ye, ylog, ycats = _axis_coords(ax_y)
        nx, ny = len(ax_x.values), len(ax_y.values)
        grid = np.full((ny, nx), np.nan)
        labels: dict[tuple[int, int], str] = {}
        for i0 in range(len(axes[0].values)):
            for i1 in range(len(axes[1].values)):
                r = by_index.get(i0 * len(axes[1].values) + i1)
                if r is None:
                    continue
                ix, iy = (i0, i1) if not transpose else (i1, i0)
                grid[iy, ix] = names.index(r["verdict"])
                labels[(ix, iy)] = VERDICT_STYLE[r["verdict"]][1]
        _verdict_cells(ax, xe, ye, grid, cmap)
        if xlog:
            _log_scale(ax, "x")
        if ylog:
            _log_scale(ax, "y")
        if xcats is not None:
            ax.set_xticks(range(len(xcats)), xcats)
        if ycats is not None:
            ax.set_yticks(range(len(ycats)), ycats)
        xc = np.sqrt(xe[:-1] * xe[1:]) if xlog else (xe[:-1] + xe[1:]) / 2
        yc = np.sqrt(ye[:-1] * ye[1:]) if ylog else (ye[:-1] + ye[1:]) / 2
        if nx * ny <= 400:
            for (ix, iy), text in labels.items():
                ax.text(xc[ix], yc[iy], text, ha="center", va="center", fontsize=7)
        ax.set_xlabel(axis_label(ax_x.key))
        ax.set_ylabel(axis_label(ax_y.key))
        if point is not None and xcats is None and ycats is None:
            ax.plot(
                point[ax_x.key],
                point[ax_y.key],
                marker="*",
                ms=16,
                color="gold",
                mec="black",
                ls="none",
                label=f"this scenario ({point[ax_x.key]:g}, {point[ax_y.key]:g})",
            )
        st = result.stability
        if st is not None:
            tau = st.get("tau")
            if tau:
                kx = np.geomspace(xe[0], xe[-1], 200) if xlog else np.linspace(xe[0], xe[-1], 200)
                how = "fitted" if "fitted" in str(st.get("tau_source")) else "given"
                ax.plot(
                    kx,
                    2.0 / (kx * tau),
                    color="black",
                    lw=1.6,
                    label=f"paper's bound K_fi = 2/(K_e·τ)\nτ = {tau:.3g} deg/(N·mm), {how}",
                )
            ax.axhline(1.0, color="black", lw=0.8, ls=":", label="schema cap K_fi ≤ 1")
            ax.set_xlim(xe[0], xe[-1])
            ax.set_ylim(ye[0], ye[-1])
            agreement = st.get("agreement")
            ind = (st.get("ke_independent") or {}).get("agreement")
            if agreement is not None:
                title += (
                    f"\nbound agrees with {100 * agreement:.0f} % of {st['cells_judged']} cells"
                )
                title += (
                    f"; K_e-independent K_fi limit {100 * (ind or 0):.0f} %, "
                    f"'all stable' {100 * (st.get('baseline_all_stable') or 0):.0f} %"
                )
            elif st.get("note"):
                title += f"\n{st['note']}"
    else:
        return None
    _legend(ax, seen)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)
