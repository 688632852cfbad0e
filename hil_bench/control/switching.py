"""Switching between position and torque control, and contact loss.

The paper switches a DoF to torque control "when the measured torque exceeds a
threshold". Our rules, and why:

- **What is watched.** Only the DoF selected for torque control
  (``contact.torque_dof``, flexion by default) decides contact, through its
  *external* torque ``T_measured − ĝ(θ)`` (gravity alone exceeds 30 N·mm). With
  the ``selection`` ingredient off (Controller 1) the same trigger switches the
  whole joint; the other DoF is then regulated to zero external torque.
- **Direction.** Contact means ``sign(target) · T_ext ≥ threshold``, so a
  negative target (pushing the other way) works the same.
- **Exactly once per contact.** Once in torque mode a DoF leaves only through
  contact loss, never because the torque dipped under the threshold again, so
  sensor noise around the threshold cannot make it chatter.
- **Contact loss (beyond the paper).** ``sign(target) · T_ext`` below
  ``release_threshold_nmm`` (well under the switching threshold: hysteresis)
  for ``release_cycles`` *consecutive* cycles means the finger has left the
  surface; an integral loop would otherwise wind the finger into its stop. The
  torque-controlled DoFs fall back to position control holding the angle of
  that moment. **This is latched for the rest of the run:** the controller does
  not re-arm. A bench must report a lost contact rather than hide it behind a
  second, unplanned approach that would also restart the bounce-and-wind-up
  cycle of a badly damped contact.
"""

from __future__ import annotations

from enum import IntEnum


class Phase(IntEnum):
    """Where the joint is in the approach → contact → (released) sequence."""

    FREE = 0  # armed: position control, waiting for the threshold
    CONTACT = 1  # torque control on the selected DoFs
    RELEASED = 2  # contact lost; holding position, not re-armed (latched)


def contact_made(t_ext_nmm: float, direction: float, threshold_nmm: float) -> bool:
    """True when the external torque has crossed the switching threshold."""
    return direction * t_ext_nmm >= threshold_nmm


def release_count(
    count: int, t_ext_nmm: float, direction: float, release_threshold_nmm: float
) -> int:
    """Consecutive cycles below the release threshold, reset by any sample above it."""
    if direction * t_ext_nmm < release_threshold_nmm:
        return count + 1
    return 0
