"""Small pieces of C text shared by the API wrappers (``capi``, ``extended``): loop-free
element lists and finiteness sums."""
from __future__ import annotations


def elements(arguments) -> list[str]:
    """The C expressions of every value of ``arguments``, ``(name, size)`` pairs: size 0 for a
    scalar by value, -1 for a pointer to one value, else an array of that length."""
    result = []
    for name, size in arguments:
        if size == 0:
            result.append(name)
        elif size == -1:
            result.append(f"*{name}")
        else:
            result += [f"{name}[{i}]" for i in range(size)]
    return result


def nonfinite_sum(values: list[str], indent: int = 10) -> str:
    """``(x - x) + (y - y) + ...``: +0 when every value is finite, NaN otherwise (six terms
    a line)."""
    terms = [f"({v} - {v})" for v in values]
    rows = [" + ".join(terms[i:i + 6]) for i in range(0, len(terms), 6)]
    return ("\n" + " " * indent + "+ ").join(rows)


def join_lines(*blocks) -> str:
    """The lines of ``blocks`` (strings or lists of strings), one per line."""
    return "\n".join(line for block in blocks for line in
                     ([block] if isinstance(block, str) else block)) + "\n"
