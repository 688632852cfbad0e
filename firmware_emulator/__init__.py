"""An emulator of the finger's centralized DSP: CAN frames, state machine, plant."""
