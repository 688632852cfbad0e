"""The import-layering contracts in pyproject.toml hold (what ``.ci/run`` runs)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_import_contracts_are_kept():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    done = subprocess.run(
        [exe, "--config", str(ROOT / "pyproject.toml")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "3 kept, 0 broken" in done.stdout


def test_the_emulator_loads_no_part_of_the_bench_but_the_contract():
    """At run time too: importing every emulator module pulls in only core and the contract."""
    code = (
        "import sys, firmware_emulator.dsp, firmware_emulator.node, firmware_emulator.faults, "
        "firmware_emulator.fault_kinds, firmware_emulator.plant, firmware_emulator.sensors; "
        "print('\\n'.join(m for m in sys.modules if m.startswith('hil_bench')))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    loaded = set(done.stdout.split())
    allowed = {"hil_bench", "hil_bench.bus", "hil_bench.bus.codec", "hil_bench.bus.frames"}
    allowed |= {"hil_bench.bus.e2e", "hil_bench.bus._codecc", "hil_bench.core"}  # C: codec's
    allowed.add("hil_bench.bus.message")  # the codec's can.Message builder (python-can only)
    allowed.add("hil_bench.bus.dbctable")  # the DBC's table, the codec is built from
    assert "hil_bench.bus.codec" in loaded  # the check sees the emulator's imports at all
    assert {m for m in loaded if not m.startswith("hil_bench.core.")} <= allowed, loaded
