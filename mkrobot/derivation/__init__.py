"""Derivation of the decoupling terms from a model, and the checks that prove them."""
