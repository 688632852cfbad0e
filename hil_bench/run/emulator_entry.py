"""The ``firmware-emulator`` console script.

The plant kernel is chosen while ``firmware_emulator.plant`` imports, before click
parses anything, so a bad ``HIL_BENCH_PLANT_KERNEL`` must be caught around that import:
one line and exit 2, never a traceback (as ``hil-bench`` does in ``cli.run_main``).
"""

from __future__ import annotations

import sys


def entry() -> None:
    from hil_bench.core.kernel_choice import KernelChoiceError  # never imports the plant

    try:
        from hil_bench.run.firmware_emulator import main
    except KernelChoiceError as exc:
        print(f"firmware-emulator: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    main()


if __name__ == "__main__":
    entry()
