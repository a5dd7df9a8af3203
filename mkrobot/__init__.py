"""mkrobot: dynamic linearization of the MK robot, from symbolic model to embedded C."""

__version__ = "0.1.0"
