"""Which compiled kernels run: the plant step (``_plantc``) and the frame codec (``_codecc``).

Each has a Python reference (``plant``, ``hil_bench.bus.codec``) and an environment
variable read once, when its module imports: ``python`` forces the reference, ``c``
requires the compiled kernel, unset or ``auto`` takes it where it was built. Apart from
both modules so that a front end can catch ``KernelChoiceError`` (raised while they
import) without importing them again.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

#: Environment variable choosing the plant kernel: ``python`` (the reference), ``c``, or auto.
PLANT_KERNEL_ENV = "HIL_BENCH_PLANT_KERNEL"
#: Environment variable choosing the codec kernel, read as ``PLANT_KERNEL_ENV`` is.
CODEC_KERNEL_ENV = "HIL_BENCH_CODEC_KERNEL"

__all__ = [
    "CODEC_KERNEL_ENV",
    "PLANT_KERNEL_ENV",
    "KernelChoiceError",
    "load_codec_kernel",
    "load_kernel",
]


class KernelChoiceError(ImportError):
    """A kernel variable names no kernel, or one this install does not have (the front
    ends, ``cli.run_main`` and ``run.emulator_entry``, turn it into one line and exit 2)."""


def _choose(env: str, module: str, what: str) -> ModuleType | None:
    """``module`` imported, or None for the Python reference (forced, or not built here)."""
    want = os.environ.get(env, "").strip().lower()
    if want not in ("", "auto", "c", "python"):
        raise KernelChoiceError(f"{env}={want!r}: expected c, python or auto")
    if want == "python":
        return None
    try:
        # Typed where it is used: a C module has no annotations.
        compiled = importlib.import_module(module)
    except ImportError as exc:
        if want == "c":
            raise KernelChoiceError(
                f"{env}=c but the compiled {what} is not built here ({exc})"
            ) from None
        return None
    return compiled


def load_kernel() -> ModuleType | None:
    """The compiled plant step, or None for the Python reference (forced, or not built here)."""
    return _choose(PLANT_KERNEL_ENV, "firmware_emulator._plantc", "plant")


def load_codec_kernel() -> ModuleType | None:
    """The compiled codec, or None for the Python reference (forced, or not built here)."""
    return _choose(CODEC_KERNEL_ENV, "hil_bench.bus._codecc", "codec")
