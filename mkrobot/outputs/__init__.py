"""The tracked outputs of dynamic linearization and their internal dynamics.

``tracked`` defines the outputs (the paper's axle, and a filtered point on the body whose
internal dynamics are stable on a rigid robot); the checks of an output's internal (zero)
dynamics, its relative degree and a robustness screen live beside them.
"""
from mkrobot.outputs.tracked import (AXLE, OUTPUT_NAMES, AxleOutput, BodyPointOutput, Output,
                                     OutputError, state_size)

__all__ = ["AXLE", "OUTPUT_NAMES", "AxleOutput", "BodyPointOutput", "Output", "OutputError",
           "state_size"]
