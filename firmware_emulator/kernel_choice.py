"""Which plant step runs: the compiled ``_plantc`` or the Python reference (``plant`` module doc).

Apart from ``plant`` so that a front end can catch ``PlantKernelError`` (raised while
``plant`` imports) without importing ``plant`` again.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

#: Environment variable choosing the kernel: ``python`` (the reference), ``c``, or unset (auto).
PLANT_KERNEL_ENV = "HIL_BENCH_PLANT_KERNEL"

__all__ = ["PLANT_KERNEL_ENV", "PlantKernelError", "load_kernel"]


class PlantKernelError(ImportError):
    """``HIL_BENCH_PLANT_KERNEL`` names no kernel, or one this install does not have."""


def load_kernel() -> ModuleType | None:
    """The compiled step, or None for the Python reference (forced, or not built here)."""
    want = os.environ.get(PLANT_KERNEL_ENV, "").strip().lower()
    if want not in ("", "auto", "c", "python"):
        raise PlantKernelError(f"{PLANT_KERNEL_ENV}={want!r}: expected c, python or auto")
    if want == "python":
        return None
    try:
        # Typed where it is used (``plant._Kernel``): a C module has no annotations.
        compiled = importlib.import_module("firmware_emulator._plantc")
    except ImportError as exc:
        if want == "c":
            raise PlantKernelError(
                f"{PLANT_KERNEL_ENV}=c but the compiled plant is not built here ({exc})"
            ) from None
        return None
    return compiled
