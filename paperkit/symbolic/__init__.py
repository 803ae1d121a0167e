"""Symbolic derivation of the robot model (sympy), its errata and the code generator."""
