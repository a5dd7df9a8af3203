"""Load a shared library with ctypes and call its functions through numpy-checked wrappers."""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_CTYPES = {np.dtype(np.float64): ctypes.c_double, np.dtype(np.float32): ctypes.c_float,
           np.dtype(np.int32): ctypes.c_int32, np.dtype(np.int64): ctypes.c_int64}


@dataclass(frozen=True)
class Arg:
    """One C argument.

    Attributes
    ----------
    name : the argument's name, used in error messages and for the outputs.
    kind : ``"in"`` (const array), ``"out"`` (array written), ``"scalar"`` (by value),
        ``"out_scalar"`` (pointer to one value written), ``"inout"`` (an array read and
        written: given as an input, returned among the outputs; the caller's array is left
        as it was).
    shape : the array's shape (``()`` for scalars).
    dtype : numpy dtype of the elements.
    """

    name: str
    kind: str
    shape: tuple[int, ...] = ()
    dtype: str = "float64"


class CFunction:
    """A C function ``int f(args...)`` callable with numpy arrays.

    Calling returns ``(return_code, {output name: array or scalar})``. Inputs must have the
    declared shape and a real dtype; anything else raises ValueError naming the argument.
    """

    def __init__(self, library: ctypes.CDLL, name: str, args: list[Arg], restype=ctypes.c_int):
        self.name = name
        self.args = tuple(args)
        self._fn = getattr(library, name)
        self._fn.restype = restype
        argtypes = []
        for a in self.args:
            ctype = _CTYPES[np.dtype(a.dtype)]
            argtypes.append(ctype if a.kind == "scalar" else ctypes.POINTER(ctype))
        self._fn.argtypes = argtypes

    def __call__(self, *values):
        inputs = [a for a in self.args if a.kind in ("in", "scalar", "inout")]
        if len(values) != len(inputs):
            raise ValueError(f"{self.name}: expected {len(inputs)} inputs "
                             f"({', '.join(a.name for a in inputs)}), got {len(values)}")
        given = dict(zip((a.name for a in inputs), values))
        call, outputs = [], {}
        for a in self.args:
            dtype = np.dtype(a.dtype)
            ctype = _CTYPES[dtype]
            if a.kind == "scalar":
                value = np.asarray(given[a.name])
                if value.shape != () or not np.issubdtype(value.dtype, np.number):
                    raise ValueError(f"{self.name}: {a.name} must be a real scalar")
                call.append(ctype(value.item()))
            elif a.kind == "in":
                arr = _as_input(self.name, a, given[a.name])
                call.append(arr.ctypes.data_as(ctypes.POINTER(ctype)))
                outputs.setdefault("_keep", []).append(arr)
            elif a.kind == "inout":
                arr = np.array(_as_input(self.name, a, given[a.name]), dtype=dtype, order="C")
                outputs[a.name] = arr
                call.append(arr.ctypes.data_as(ctypes.POINTER(ctype)))
            else:
                arr = np.zeros(a.shape if a.kind == "out" else (1,), dtype=dtype)
                outputs[a.name] = arr
                call.append(arr.ctypes.data_as(ctypes.POINTER(ctype)))
        code = self._fn(*call)
        outputs.pop("_keep", None)
        for a in self.args:
            if a.kind == "out_scalar":
                outputs[a.name] = outputs[a.name][0]
        return code, outputs


def _as_input(fname: str, arg: Arg, value) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu" or arr.dtype == np.bool_:
        raise ValueError(f"{fname}: {arg.name} must be real numbers, got dtype {arr.dtype}")
    if arr.shape != arg.shape:
        raise ValueError(f"{fname}: {arg.name} must have shape {arg.shape}, got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.dtype(arg.dtype))


def load_library(path: str | Path) -> ctypes.CDLL:
    """Load a shared library by path."""
    return ctypes.CDLL(str(Path(path).resolve()))
