"""Controller 1, the paper's "conventional torque control with averaged actuator signals".

The paper does not define Controller 1 in enough detail to implement it. Our
definition (docs/design.md §3), documented as ours: it is the hybrid step of
``hybrid`` with every ingredient that distinguishes Controller 2 switched off:

- ``friction_compensation`` off: joint-space PD + gravity feed-forward only;
- ``torque_interpolation`` off: ``T_d`` is a step to the target at the switch;
- ``handover`` off: ``u_thr = 0``, the integral starts from zero at the switch;
- ``selection`` off: on contact the *whole* joint goes to torque control,
  abduction regulated to zero external torque, flexion to the target;
- ``per_actuator_mapping`` off: the averaged mapping (joint-level friction
  values, one mean torque gain for both motors).

Because each is its own switch, an ablation can go from Controller 1 to
Controller 2 one ingredient at a time (``ablation``).

After the switch both controllers run the same flexion law, as the paper gives no
other: its torque law ``u_f = K_fi ∫(T_d − T) dt + u_thr`` has no friction term or
feed-forward, and its modifications act at the switch. The paper puts the joint 2
difference on the actuators and the other DoF ("control signals averaged across
actuators … inaccuracies due to differences in motor characteristics and friction";
"unwanted force coupling … decoupled control"), so it has to arrive through the
differential (docs/design.md §3).
"""

from __future__ import annotations

from typing import Any

from hil_bench.control.params import ControllerParams, Ingredients, load_controller_params

#: Order in which ``ablation`` adds the ingredients to Controller 1.
INGREDIENT_ORDER: tuple[str, ...] = tuple(Ingredients.model_fields)


def conventional_params(mapping: dict[str, Any] | None = None) -> ControllerParams:
    """Controller 1: a scenario's ``controller:`` mapping with ``kind: conventional``."""
    return load_controller_params({**(mapping or {}), "kind": "conventional"})


def hybrid_params(mapping: dict[str, Any] | None = None) -> ControllerParams:
    """Controller 2: ``mapping`` with ``kind: hybrid`` (all ingredients on unless given)."""
    return load_controller_params({**(mapping or {}), "kind": "hybrid"})


def ablation(mapping: dict[str, Any] | None = None) -> list[tuple[str, ControllerParams]]:
    """Controller 1, then one more ingredient at a time, ending at Controller 2.

    Returns ``(label, params)`` pairs; the label names the ingredient just added.
    Ingredients set explicitly in ``mapping`` are overridden by the sweep.
    """
    base = dict(mapping or {})
    base.pop("ingredients", None)
    steps: list[tuple[str, ControllerParams]] = []
    enabled: dict[str, bool] = {}
    steps.append(("controller1", conventional_params(base)))
    for name in INGREDIENT_ORDER:
        enabled[name] = True
        steps.append((f"+{name}", conventional_params({**base, "ingredients": dict(enabled)})))
    return steps
