"""Each shipped scenario run once, shortened, with every artifact: the smoke and the
report-schema tests judge the same run instead of each running all of them."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from hil_bench.run.runner import RunOptions, RunResult, run_scenario
from hil_bench.scenario.schema import load_scenario

SHIPPED_DURATION_S = 0.6


@pytest.fixture(scope="session")
def shipped_run(tmp_path_factory: pytest.TempPathFactory) -> Callable[[Path], RunResult]:
    """``shipped_run(path)``: that scenario's run for ``SHIPPED_DURATION_S``, made once."""
    runs: dict[Path, RunResult] = {}

    def run(path: Path) -> RunResult:
        if path not in runs:
            out = tmp_path_factory.mktemp(path.stem)
            opts = RunOptions(out_dir=out, handle_sigint=False, duration_s=SHIPPED_DURATION_S)
            runs[path] = run_scenario(load_scenario(path), opts)
        return runs[path]

    return run
