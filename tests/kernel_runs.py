"""What the compiled kernels' tests share: whether this machine can build them, and this
interpreter run in a child process under a kernel choice (read at import)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: The paper scenario in lock-step: both kernels' names, the report's, frame counts, and
#: one sha256 of the trace (but its wall-time columns) and the report metrics.
SCENARIO_DIGEST = """
import hashlib, json, sys
import numpy as np
from firmware_emulator import plant
from hil_bench.bus import codec
from hil_bench.output.trace import COL
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario
res = run_scenario(load_scenario(sys.argv[1]), RunOptions(recording=False, handle_sigint=False))
d = res.trace.data[: res.trace.rows]
keep = [i for name, i in COL.items() if name not in ("lateness_us", "ctrl_us", "loop_us")]
h = hashlib.sha256(np.ascontiguousarray(d[:, keep]).tobytes())
h.update(json.dumps(res.report.metrics, sort_keys=True).encode())
f = res.report.frames
print(json.dumps({"plant": plant.PLANT_KERNEL, "report_plant": res.report.host.plant_kernel,
                  "codec": codec.CODEC_KERNEL, "report_codec": res.report.host.codec_kernel,
                  "rows": int(res.trace.rows), "digest": h.hexdigest(),
                  "frames": [f.sent, f.received, f.rejected]}))
"""


def compiler_here() -> bool:
    cc = (sysconfig.get_config_var("CC") or "").split()
    headers = Path(sysconfig.get_paths()["include"]) / "Python.h"
    return bool(cc) and shutil.which(cc[0]) is not None and headers.exists()


def python_with(variable: str, kernel: str, *args: str) -> subprocess.CompletedProcess[str]:
    """This interpreter run with ``variable=kernel`` in its environment."""
    env = {**os.environ, variable: kernel}
    cmd = [sys.executable, *args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900, check=False)


def scenario_digest(variable: str, kernel: str) -> dict[str, Any]:
    scenario = str(ROOT / "scenarios/glass_plate_contact.yaml")
    done = python_with(variable, kernel, "-c", SCENARIO_DIGEST, scenario)
    assert done.returncode == 0, done.stderr
    out: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return out


def one_clear_line(variable: str, value: str, *front_end: str) -> str:
    """The stderr of a front end started with a bad kernel name: exit 2, one line."""
    done = python_with(variable, value, *front_end)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    (line,) = done.stderr.strip().splitlines()
    return line
