"""Figures, tables, run metrics and the benchmark."""
