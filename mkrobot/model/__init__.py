"""Models of the MK robot: the paper's printed equations of motion (``paper``)."""
from mkrobot.model.paper import STATE_NAMES, STATE_SIZE, MKModel

__all__ = ["MKModel", "STATE_NAMES", "STATE_SIZE"]
