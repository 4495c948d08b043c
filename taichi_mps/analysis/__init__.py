"""Measures of runs (front, residual height, impacts, signals) and the reports built on them."""
