"""Options of C emission: precision, symbol prefix, linkage, the trigonometry."""
from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Precision:
    """A C floating-point type with its literal suffix and math-function suffix."""

    name: str
    c_type: str
    literal_suffix: str
    math_suffix: str


F32 = Precision("f32", "float", "f", "f")
F64 = Precision("f64", "double", "", "")
PRECISIONS = {p.name: p for p in (F32, F64)}


@dataclass(frozen=True)
class EmitOptions:
    """How functions are written as C.

    Attributes
    ----------
    precision : ``"f32"`` (float-clean: float literals, ``sinf`` ...) or ``"f64"``.
    prefix : prepended to every emitted function name; a C identifier fragment.
    static : emit kernels with internal linkage (``static``), so only wrappers are exported.
    sincos : sine and cosine through the sincos of :mod:`codegen.sincos`, emitted with the
        kernels (one call per argument for both): float arithmetic only in f32 (no libm);
        in f64 libm's ``sin``/``cos`` only beyond ``sincos.FAST_LIMIT_F64``. Otherwise
        libm's ``sin``/``cos`` (``sinf``/``cosf``).
    """

    precision: str = "f64"
    prefix: str = ""
    static: bool = True
    sincos: bool = False

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision: must be one of {', '.join(PRECISIONS)}, "
                             f"got {self.precision!r}")
        if self.prefix and not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", self.prefix):
            raise ValueError(f"prefix: must be a C identifier fragment, got {self.prefix!r}")

    @property
    def real(self) -> Precision:
        """The :class:`Precision` named by ``precision``."""
        return PRECISIONS[self.precision]
