"""The sdist carries the compiled plant's source, and a wheel built from it runs the C step."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HERE_HAS_IT = importlib.util.find_spec("firmware_emulator._plantc") is not None


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{cmd}\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.mark.slow
@pytest.mark.crossprocess
@pytest.mark.skipif(not HERE_HAS_IT, reason="this install has no compiler-built _plantc")
def test_a_wheel_built_from_the_sdist_runs_the_compiled_step(tmp_path: Path) -> None:
    """Offline: sdist of a clean copy, then a wheel from the unpacked sdist alone (so the
    sdist carries what the build needs), then the wheel's plant imported far from here."""
    src = tmp_path / "src"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".venv", ".git", "build", "*.egg-info", "__pycache__", "runs", "*.so"
        ),
    )
    dist = tmp_path / "dist"
    _run(
        [
            sys.executable,
            "-c",
            f"from setuptools import build_meta; build_meta.build_sdist({str(dist)!r})",
        ],
        cwd=src,
    )
    (sdist,) = dist.glob("hil_bench-*.tar.gz")
    with tarfile.open(sdist) as tar:
        names = tar.getnames()
        assert any(n.endswith("firmware_emulator/_plantc.c") for n in names), names
        assert any(n.endswith("firmware_emulator/_plantc.pyi") for n in names)
        tar.extractall(tmp_path / "unpacked", filter="data")
    (unpacked,) = (tmp_path / "unpacked").iterdir()
    wheels = tmp_path / "wheels"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
            str(unpacked),
        ],
        cwd=tmp_path,
    )
    (wheel,) = wheels.glob("hil_bench-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        assert any(n.startswith("firmware_emulator/_plantc.") and n.endswith(".so") for n in names)
        assert "firmware_emulator/_plantc.pyi" in names
        zf.extractall(tmp_path / "site")
    away = tmp_path / "elsewhere"
    away.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "HIL_BENCH_PLANT_KERNEL"}
    env["PYTHONPATH"] = str(tmp_path / "site")
    out = _run(
        [
            sys.executable,
            "-c",
            "from firmware_emulator import plant; print(plant.__file__, plant.PLANT_KERNEL)",
        ],
        away,
        env,
    ).split()
    assert out[0].startswith(str(tmp_path / "site")), out  # the wheel's copy, not the checkout's
    assert out[1] == "c"
