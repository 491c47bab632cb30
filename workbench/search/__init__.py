"""Batched look-ahead tree search over skills and their fitted models."""
