"""Networks' parameters as views into one flat tensor, so that an optimiser steps one tensor.

At 3 x 64 an Adam step's cost is mostly its per-parameter bookkeeping in Python, not its
arithmetic: over one flat parameter per network the step does the same arithmetic element by
element (the same result bit for bit) at a fraction of the cost. The layers' parameters stay
``nn.Parameter`` views into it and their gradients views into its gradient, which backward
accumulates into in place; so gradients are zeroed (``zero_gradients``), never set to None.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


def flatten(modules: Iterable[nn.Module]) -> nn.Parameter:
    """One parameter holding every parameter of ``modules`` (in order); theirs become views
    into it, their gradients views into its gradient (zeros)."""
    params = [p for module in modules for p in module.parameters()]
    data = torch.cat([p.detach().reshape(-1) for p in params])
    grad = torch.zeros_like(data)
    offset = 0
    for p in params:
        size = p.numel()
        p.data = data[offset : offset + size].view_as(p)
        p.grad = grad[offset : offset + size].view_as(p)
        offset += size
    flat = nn.Parameter(data)
    flat.grad = grad
    return flat


def zero_gradients(flats: Iterable[nn.Parameter]) -> None:
    for flat in flats:
        assert flat.grad is not None, "a flat parameter's gradient is never None"
        flat.grad.zero_()
