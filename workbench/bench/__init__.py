"""Benchmarks a user can rerun: `workbench bench train`, `workbench bench learn`."""
