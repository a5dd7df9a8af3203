"""Closed-loop simulation through the generated C or CasADi, and the CVODES reference."""
