"""Coarse skill dynamics: the successor model T and the success model u, and their fitting."""
