"""A wheel installed without a checkout carries the DBC, the scenarios and the compiled plant."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil_bench.cli import main

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.stem for p in (ROOT / "scenarios").glob("*.yaml"))


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{cmd}\n{done.stdout}\n{done.stderr}"
    return done.stdout


def _clean_copy(tmp_path: Path) -> Path:
    """The checkout without its build products (build/, egg-info, the compiled plant)."""
    src = tmp_path / "src"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".venv", ".git", "build", "*.egg-info", "__pycache__", "runs", "*.so"
        ),
    )
    return src


@pytest.mark.slow
@pytest.mark.crossprocess
def test_wheel_in_a_fresh_venv_lists_every_shipped_scenario(tmp_path):
    """Offline: build the wheel, install it alone into a new venv that borrows this venv's
    dependencies (a .pth line, so the checkout's editable install stays invisible), run
    ``hil-bench list`` and ``hil-bench dbc`` far from any checkout."""
    src = _clean_copy(tmp_path)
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
            str(src),
        ],
        cwd=tmp_path,
    )
    (wheel,) = wheels.glob("hil_bench-*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp_path)
    py = venv / "bin" / "python"
    site = Path(
        _run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            cwd=tmp_path,
        ).strip()
    )
    (site / "_borrowed_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run(
        [
            str(py),
            "-m",
            "pip",
            "install",
            "--no-index",
            "--no-deps",
            "-q",
            "--target",
            str(site),
            str(wheel),
        ],
        cwd=tmp_path,
    )
    away = tmp_path / "elsewhere"  # no ./scenarios here
    away.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = _run([str(py), "-c", "import hil_bench; print(hil_bench.__file__)"], away, env)
    assert where.startswith(str(site)), where  # the wheel, not the checkout
    listing = _run([str(py), "-m", "hil_bench", "list"], away, env)
    names = [line.split()[0] for line in listing.splitlines()]
    assert names == SHIPPED
    assert "INVALID" not in listing
    assert "ACTUATOR_CMD" in _run([str(py), "-m", "hil_bench", "dbc"], away, env)


def test_list_exits_2_when_a_scenario_is_invalid(tmp_path):
    shutil.copy(ROOT / "scenarios" / "glass_plate_contact.yaml", tmp_path)
    (tmp_path / "broken.yaml").write_text("name: broken\nduration_s: -1\n")
    result = CliRunner().invoke(main, ["list", str(tmp_path)])
    assert result.exit_code == 2, result.output
    assert "broken" in result.output and "INVALID" in result.output
    assert "glass_plate_contact" in result.output
    ok = tmp_path / "ok"
    ok.mkdir()
    shutil.copy(ROOT / "scenarios" / "glass_plate_contact.yaml", ok)
    assert CliRunner().invoke(main, ["list", str(ok)]).exit_code == 0


@pytest.mark.slow
@pytest.mark.crossprocess
@pytest.mark.skipif(
    importlib.util.find_spec("firmware_emulator._plantc") is None,
    reason="this install has no compiled plant (no compiler here)",
)
def test_a_wheel_built_from_the_sdist_alone_runs_the_compiled_plant(tmp_path):
    """Offline: the sdist of a clean copy carries ``_plantc.c`` and ``_codecc.c``; a wheel
    built from the unpacked sdist alone carries both compiled kernels, and its plant and
    codec, imported far from the checkout, run them (issue 13: the install stays two
    commands)."""
    dist = tmp_path / "dist"
    build_sdist = f"from setuptools import build_meta; build_meta.build_sdist({str(dist)!r})"
    _run([sys.executable, "-c", build_sdist], cwd=_clean_copy(tmp_path))
    (sdist,) = dist.glob("hil_bench-*.tar.gz")
    with tarfile.open(sdist) as tar:
        names = tar.getnames()
        assert any(n.endswith("firmware_emulator/_plantc.c") for n in names), names
        assert any(n.endswith("hil_bench/bus/_codecc.c") for n in names), names
        tar.extractall(tmp_path / "unpacked", filter="data")
    (unpacked,) = (tmp_path / "unpacked").iterdir()
    wheels = tmp_path / "wheels"
    pip_wheel = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation"]
    _run([*pip_wheel, "-q", "-w", str(wheels), str(unpacked)], cwd=tmp_path)
    (wheel,) = wheels.glob("hil_bench-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        assert any(n.startswith("firmware_emulator/_plantc.") and n.endswith(".so") for n in names)
        assert any(n.startswith("hil_bench/bus/_codecc.") and n.endswith(".so") for n in names)
        zf.extractall(site)
    away = tmp_path / "elsewhere"
    away.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.endswith("_KERNEL")}
    env["PYTHONPATH"] = str(site)
    code = (
        "from firmware_emulator import plant; from hil_bench.bus import codec; "
        "print(plant.__file__, plant.PLANT_KERNEL, codec.__file__, codec.CODEC_KERNEL)"
    )
    where, kernel, codec_where, codec_kernel = _run([sys.executable, "-c", code], away, env).split()
    assert where.startswith(str(site)), where  # the wheel's copy, not the checkout's
    assert codec_where.startswith(str(site)), codec_where
    assert (kernel, codec_kernel) == ("c", "c")
