"""Closed-loop benchmark: episodes and sweeps of the human-aware controller, tables, plots and reports."""
