"""hil-bench: a hardware-in-the-loop bench over CAN for the HIT/DLR finger base joint."""

__version__ = "0.1.0"
