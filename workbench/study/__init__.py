"""Optuna studies and distributed task runs."""
