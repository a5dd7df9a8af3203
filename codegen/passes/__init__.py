"""Exact rewrites of CasADi SX expressions before emission: canonical forms, folding of
linear forms, shared values and pairs, simplification of sums of products, the structure of
a symmetric matrix, and the order of the emitted program. Each pass keeps the value in exact
arithmetic. Knows nothing of robots.
"""
