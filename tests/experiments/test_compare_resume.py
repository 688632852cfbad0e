"""An interrupted ``compare`` keeps json/md for the finished runs; ``--resume`` continues."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from hil_bench.cli import main
from hil_bench.experiments.compare import run_compare

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
SHORT = ("plant.plate.flexion_deg=6", "duration_s=1.2", "expect.switch.time_s=null")


def _key(records: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
    return [(r["index"], r["label"], r["values"]["seed"], r["metrics"]) for r in records]


@pytest.mark.slow  # three comparisons and their figures
def test_interrupted_compare_keeps_json_and_md_and_resume_finishes_it(tmp_path):
    def ctrl_c_after_three(done: int, total: int, rec: dict[str, Any]) -> None:
        if done == 3:
            raise KeyboardInterrupt

    out = tmp_path / "cmp"
    kw: dict[str, Any] = {"seeds": 2, "base_overrides": SHORT, "ablation": False, "workers": 1}
    first = run_compare(PAPER, out_dir=out, progress=ctrl_c_after_three, **kw)
    assert first.interrupted and len(first.records) == 3
    doc = json.loads((out / "compare.json").read_text(encoding="utf-8"))
    assert doc["interrupted"] is True and doc["finished"] == 3 and doc["jobs"] == 4
    assert (out / "compare.md").read_text(encoding="utf-8").strip()
    assert len((out / "results.jsonl").read_text(encoding="utf-8").splitlines()) == 3

    again = run_compare(PAPER, out_dir=out, resume=True, **kw)
    assert not again.interrupted and again.reused == 1  # the headline pair runs again
    assert len(again.records) == 4
    fresh = run_compare(PAPER, **kw)  # no folder: the same runs, no files or figure
    assert _key(again.records) == _key(fresh.records)
    doc = json.loads((out / "compare.json").read_text(encoding="utf-8"))
    assert doc["interrupted"] is False and doc["finished"] == 4
    assert (out / "compare.png").exists()


def test_cli_resume_needs_an_existing_folder(tmp_path):
    res = CliRunner().invoke(main, ["compare", str(PAPER), "--resume", str(tmp_path / "none")])
    assert res.exit_code == 2
    assert "no such folder" in res.output
