"""codegen: CasADi SX Functions to deterministic, float-clean C; build; ctypes loading.

Knows nothing of robots.
"""
