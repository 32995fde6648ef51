"""Worked examples of the reference text, runnable from ``qpik example``."""
