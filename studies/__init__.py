"""Scenarios, runs, metrics, figures, the reproduction report and the command-line interface."""
