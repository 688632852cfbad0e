"""Types of the compiled plant step (firmware_emulator/_plantc.c)."""

from firmware_emulator.plant import Pair, PlantState

#: Parameter key paths the kernel reads, in order, after the derived entries.
PARAM_NAMES: tuple[str, ...]
#: PlantState's fields in the order the kernel fills them.
STATE_FIELDS: tuple[str, ...]

def step(
    state: PlantState,
    command_nmm: Pair,
    enabled: bool,
    dt_s: float,
    kernel_params: tuple[float, ...],
    state_type: type[PlantState],
    /,
) -> PlantState: ...
