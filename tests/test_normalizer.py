from __future__ import annotations

import numpy as np
import torch

from workbench.rl.normalizer import RunningNormalizer


def test_statistics_match_numpy_over_all_updates():
    rng = np.random.default_rng(0)
    chunks = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (10, 200, 37)]
    norm = RunningNormalizer(4, clip=100.0)
    for chunk in chunks:
        norm.update(chunk)
    data = np.concatenate(chunks)
    assert np.allclose(norm.mean.numpy(), data.mean(axis=0), atol=1e-5)
    assert np.allclose(norm.std.numpy(), data.std(axis=0), atol=1e-4)
    normalised = norm(torch.as_tensor(data, dtype=torch.float32)).numpy()
    assert np.allclose(normalised.mean(axis=0), 0.0, atol=1e-4)


def test_outputs_are_clipped_and_constant_inputs_do_not_divide_by_zero():
    norm = RunningNormalizer(2, clip=5.0, eps=0.01)
    norm.update(np.ones((50, 2)))
    assert torch.all(norm.std >= 0.01)
    out = norm(torch.tensor([[1000.0, -1000.0]]))
    assert out.tolist() == [[5.0, -5.0]]


def test_state_round_trip():
    norm = RunningNormalizer(3)
    norm.update(np.random.default_rng(1).normal(size=(20, 3)))
    copy = RunningNormalizer(3)
    copy.load_state_dict(norm.state_dict())
    x = torch.randn(5, 3)
    assert torch.equal(copy(x), norm(x)) and copy.count == 20
