"""Fitting a skill's T and u on its recorded outcomes, and scoring them on held-out records.

Records are split once, by a seeded permutation, into train / validation / test. T (L2 on the
normalised change of state; on all records or on those that succeeded, ``successor_data``) and
u (binary cross-entropy) are fitted separately with Adam; each
stops when its validation loss has not improved for ``patience`` epochs and keeps its best
weights. The test split is scored against two references fitted on the same training split:
"nothing moves" (s_final = s) and a linear least-squares model of the change of state.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import pandas as pd
import torch
from torch import nn

from workbench.envs.robot import ObservationLayout
from workbench.models.skill_model import SkillModel, SkillModelConfig

Records = dict[str, np.ndarray]


def split_indices(n: int, config: SkillModelConfig, seed: int) -> dict[str, np.ndarray]:
    order = np.random.default_rng(seed).permutation(n)
    n_test = max(1, round(n * config.test_fraction))
    n_val = max(1, round(n * config.validation_fraction))
    return {
        "test": order[:n_test],
        "validation": order[n_test : n_test + n_val],
        "train": order[n_test + n_val :],
    }


def _tensors(records: Records, rows: np.ndarray) -> tuple[torch.Tensor, ...]:
    return tuple(
        torch.as_tensor(records[key][rows], dtype=torch.float32)
        for key in ("start", "subgoal", "final", "success")
    )


def _fit(
    parameters: nn.Module,
    loss_fn: Callable[[np.ndarray], torch.Tensor],
    n_train: int,
    validation_loss: Callable[[], float],
    lr: float,
    config: SkillModelConfig,
    generator: np.random.Generator,
    report: Callable[[int, float, float], None],
) -> int:
    """Adam on ``loss_fn(batch rows)`` with early stopping; restores the best weights and
    returns the number of epochs run."""
    optimiser = torch.optim.Adam(parameters.parameters(), lr=lr)
    best, best_state, stale = float("inf"), copy.deepcopy(parameters.state_dict()), 0
    for epoch in range(config.max_epochs):
        order = generator.permutation(n_train)
        total = 0.0
        for start in range(0, n_train, config.batch_size):
            loss = loss_fn(order[start : start + config.batch_size])
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            total += loss.item() * len(order[start : start + config.batch_size])
        with torch.no_grad():
            val = validation_loss()
        report(epoch, total / n_train, val)
        if val < best - 1e-6:
            best, best_state, stale = val, copy.deepcopy(parameters.state_dict()), 0
        else:
            stale += 1
            if stale >= config.patience:
                break
    parameters.load_state_dict(best_state)
    return epoch + 1


def fit_skill_model(
    records: Records,
    config: SkillModelConfig,
    seed: int,
    report: Callable[[str, int, float, float], None] | None = None,
) -> tuple[SkillModel, dict[str, float]]:
    """Fitted T and u, and their held-out metrics (see :func:`score`)."""
    torch.manual_seed(seed)
    generator = np.random.default_rng(seed)
    splits = split_indices(len(records["success"]), config, seed)
    states, goals, finals, success = _tensors(records, splits["train"])
    v_states, v_goals, v_finals, v_success = _tensors(records, splits["validation"])
    model = SkillModel(states.shape[1], goals.shape[1], config)
    model.set_normalisation(states, goals, finals)
    inputs = model.normalised_inputs(states, goals)
    targets = model.normalised_delta(states, finals)
    v_inputs = model.normalised_inputs(v_states, v_goals)
    v_targets = model.normalised_delta(v_states, v_finals)
    bce = nn.functional.binary_cross_entropy_with_logits
    note = report or (lambda *_: None)
    if config.successor_data == "successes":
        kept, v_kept = success > 0.5, v_success > 0.5
        t_inputs, t_targets = inputs[kept], targets[kept]
        v_t_inputs, v_t_targets = v_inputs[v_kept], v_targets[v_kept]
    else:
        t_inputs, t_targets, v_t_inputs, v_t_targets = inputs, targets, v_inputs, v_targets

    epochs = {
        "successor": _fit(
            model.successor,
            lambda rows: nn.functional.mse_loss(model.successor(t_inputs[rows]), t_targets[rows]),
            len(t_inputs),
            lambda: nn.functional.mse_loss(model.successor(v_t_inputs), v_t_targets).item(),
            config.successor_lr,
            config,
            generator,
            lambda e, t, v: note("successor", e, t, v),
        ),
        "success": _fit(
            model.success,
            lambda rows: bce(model.success_logit(inputs[rows]), success[rows]),
            len(inputs),
            lambda: bce(model.success_logit(v_inputs), v_success).item(),
            config.success_lr,
            config,
            generator,
            lambda e, t, v: note("success", e, t, v),
        ),
    }
    model.eval()
    metrics = score(model, records, splits)
    metrics.update({f"{name}_epochs": float(n) for name, n in epochs.items()})
    return model, metrics


def refine_skill_model(
    model: SkillModel,
    records: Records,
    steps: int,
    batch_size: int,
    lr: float,
    generator: np.random.Generator,
) -> float:
    """``steps`` further Adam steps of T (L2, as when fitted) and u (cross-entropy) on
    ``records`` (a skill's outcomes observed since), the normalisation kept as fitted; returns
    the last step's loss. For correcting a model online in a scene its data never saw."""
    states, goals, finals, success = _tensors(records, np.arange(len(records["success"])))
    inputs = model.normalised_inputs(states, goals)
    targets = model.normalised_delta(states, finals)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    loss = torch.zeros(())
    model.train()
    for _ in range(steps):
        rows = generator.integers(0, len(inputs), min(batch_size, len(inputs)))
        loss = nn.functional.mse_loss(
            model.successor(inputs[rows]), targets[rows]
        ) + nn.functional.binary_cross_entropy_with_logits(
            model.success_logit(inputs[rows]), success[rows]
        )
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
    model.eval()
    return float(loss.item())


def score(model: SkillModel, records: Records, splits: dict[str, np.ndarray]) -> dict[str, float]:
    """On the test split: RMSE (cm) of the predicted object and gripper positions for T, the
    nothing-moves predictor and a linear model; ROC AUC and Brier score of u (and the Brier
    score of always predicting the training success rate)."""
    states, goals, finals, success = _tensors(records, splits["test"])
    predicted, probability = model.predict(states, goals)
    train_states, train_goals, train_finals, train_success = _tensors(records, splits["train"])
    linear = _linear_predictor(train_states, train_goals, train_finals)
    metrics: dict[str, float] = {"test_records": float(len(states))}
    succeeded = success > 0.5
    for name, prediction in (
        ("model", predicted),
        ("nothing_moves", states),
        ("linear", linear(states, goals)),
    ):
        for part, where in (
            ("object", ObservationLayout.OBJECT_POS),
            ("gripper", ObservationLayout.GRIP_POS),
        ):
            squared = (prediction[:, where] - finals[:, where]).square().sum(-1)
            metrics[f"rmse_cm/{part}/{name}"] = 100.0 * float(squared.mean().sqrt())
            if name == "model" and succeeded.any():  # the outcomes a search keeps (u > 0.5)
                rmse = squared[succeeded].mean().sqrt()
                metrics[f"rmse_cm/{part}/model_on_successes"] = 100.0 * float(rmse)
    labels, p = success.numpy(), probability.numpy()
    metrics["success/auc"] = roc_auc(labels, p)
    metrics["success/brier"] = float(np.mean((p - labels) ** 2))
    metrics["success/brier_base_rate"] = float(np.mean((train_success.mean().item() - labels) ** 2))
    metrics["success/rate"] = float(labels.mean())
    return metrics


def _linear_predictor(states: torch.Tensor, goals: torch.Tensor, finals: torch.Tensor):
    """Ridge regression (lambda 1e-3 on standardised inputs) of the change of state: the
    inputs hold exactly collinear columns (object, gripper and their difference), which make
    a plain least-squares solution unstable."""
    inputs = torch.cat([states, goals], dim=-1).double()
    mean, std = inputs.mean(0), inputs.std(0).clamp_min(1e-6)

    def design(s: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        x = (torch.cat([s, g], dim=-1).double() - mean) / std
        return torch.cat([x, torch.ones(len(x), 1, dtype=x.dtype)], dim=-1)

    x = design(states, goals)
    ridge = 1e-3 * len(x) * torch.eye(x.shape[1], dtype=x.dtype)
    weights = torch.linalg.solve(x.T @ x + ridge, x.T @ (finals - states).double())
    return lambda s, g: s + (design(s, g) @ weights).float()


def roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney, ties counted half); NaN with one class only."""
    labels = np.asarray(labels) > 0.5
    positives, negatives = labels.sum(), (~labels).sum()
    if positives == 0 or negatives == 0:
        return float("nan")
    ranks = pd.Series(np.asarray(scores)).rank().to_numpy()
    return float((ranks[labels].sum() - positives * (positives + 1) / 2) / (positives * negatives))
