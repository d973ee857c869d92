"""Flights in one process: the closed loop, the paper's studies, sweeps, tuning, metrics and time series."""
