"""Build hooks: the wheel carries the DBC and the scenarios in hil_bench/data/, the
compiled plant step and the compiled frame codec.

They stay where users and tools look for them in the repository (``dbc/``,
``scenarios/``); ``hil_bench.core.shipped`` finds the copies in an installed
wheel and the originals in a checkout. Everything else is in pyproject.toml.

``firmware_emulator._plantc`` is ``firmware_emulator/plant.py``'s step in C, bit for bit
(no FMA contraction, no fast-math, no -march); it is optional: without a compiler the
install still succeeds and the plant runs its Python reference.
``hil_bench.bus._codecc`` is ``Sender.encode``/``Receiver.receive`` in C, optional alike
(``hil_bench/bus/codec.py`` is its reference).
"""

from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = {"dbc": "*.dbc", "scenarios": "*.yaml"}
PLANT_C = Extension(
    "firmware_emulator._plantc",
    sources=["firmware_emulator/_plantc.c"],
    extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
    optional=True,
)
CODEC_C = Extension(
    "hil_bench.bus._codecc",
    sources=["hil_bench/bus/_codecc.c"],
    extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
    optional=True,
)


class BuildPyWithData(build_py):
    def run(self) -> None:
        super().run()
        for folder, pattern in SHIPPED.items():
            sources = sorted((ROOT / folder).glob(pattern))
            if not sources:
                raise SystemExit(f"setup.py: no {pattern} in {ROOT / folder}")
            target = Path(self.build_lib) / "hil_bench" / "data" / folder
            self.mkpath(str(target))
            for src in sources:
                self.copy_file(str(src), str(target / src.name))


setup(cmdclass={"build_py": BuildPyWithData}, ext_modules=[PLANT_C, CODEC_C])
