"""What a few seeds can show: aggregates with stratified bootstrap intervals, by rliable.

rliable (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice") gives the
interquartile mean (IQM) and the mean of per-seed scores with stratified bootstrap intervals,
and the probability of improvement of one method over another. A percentile bootstrap over two
seeds has at most three distinct resampled means and cannot cover 95 %; at 3 seeds the 95 %
interval of a mean is the seeds' range and covers the true mean about 3 times in 4
(``interval_coverage``). Below ``MIN_SEEDS`` no interval is given (NaN), and the report shows
each seed's value, the mean and the range, called a range.

A pairwise claim carries the permutation test's p (``permutation_p``): exact over every split
of the pooled seeds up to about 10 seeds a side, Monte Carlo beyond.

Two methods' seeds are independent samples of different sizes, so a difference or a
probability of improvement is bootstrapped by resampling each side on its own (rliable's
``StratifiedBootstrap`` per side) and taking the statistic of each pair of resamples.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import warnings
from collections.abc import Iterator, Sequence

import numpy as np
from rliable import library as rly
from rliable import metrics
from scipy import stats

MIN_SEEDS = 5
"""The fewest seeds a side needs for an interval (at 5 seeds the nominal 95 % interval covers
about 85 % of the time, at 3 about 75 %: ``interval_coverage``)."""
SIGNIFICANCE = 0.05
"""A pairwise claim holds where its one-sided permutation p is below this."""
LEVEL = 0.95
REPS = 1000
"""Bootstrap resamples (rliable's default is 50,000; with a handful of seeds a 95 % bound of
1,000 resamples is within a few hundredths of its limit, at a report's speed)."""

AGGREGATES = ("iqm", "mean")


@contextlib.contextmanager
def _seeded_bootstrap(seed: int) -> Iterator[np.random.RandomState]:
    """The ``random_state`` for one of rliable's bootstraps, and what makes it repeatable:
    rliable 1.2's ``StratifiedBootstrap.update_indices`` draws its resamples from numpy's
    global generator, not from the ``random_state`` it is given, so the global generator is
    seeded here and restored after (before, a report's intervals moved in the second digit
    between two reports of the same runs). arch deprecates the ``RandomState`` rliable hands
    it with a FutureWarning on every bootstrap: silenced here."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield np.random.RandomState(seed)
    finally:
        np.random.set_state(state)


def _finite(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    return values[~np.isnan(values)]


def _column(values: np.ndarray) -> np.ndarray:
    """Per-seed scores as rliable's (runs x tasks) matrix of one task."""
    return values.reshape(-1, 1)


def _aggregates(scores: np.ndarray) -> np.ndarray:
    return np.array([metrics.aggregate_iqm(scores), metrics.aggregate_mean(scores)])


def aggregates_with_intervals(values: np.ndarray, seed: int = 0) -> dict[str, float]:
    """IQM and mean of the finite ``values`` (``iqm``, ``mean``), each with its 95 %
    stratified bootstrap interval (``iqm_low``, ``iqm_high``, ...: NaN below ``MIN_SEEDS``;
    everything NaN with no value)."""
    values = _finite(values)
    nan = float("nan")
    if not len(values):
        return {f"{a}{end}": nan for a in AGGREGATES for end in ("", "_low", "_high")}
    points = _aggregates(_column(values))
    lows = highs = np.full(len(AGGREGATES), nan)
    if len(values) >= MIN_SEEDS:
        with _seeded_bootstrap(seed) as random_state:
            _, intervals = rly.get_interval_estimates(
                {"scores": _column(values)},
                _aggregates,
                reps=REPS,
                confidence_interval_size=LEVEL,
                random_state=random_state,
            )
        lows, highs = intervals["scores"]
    result: dict[str, float] = {}
    for index, name in enumerate(AGGREGATES):
        result[name] = float(points[index])
        result[f"{name}_low"], result[f"{name}_high"] = float(lows[index]), float(highs[index])
    return result


def _pairwise_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 over every pair of a row of ``x`` and one of ``y``, per
    resample (the last axis): rliable's probability of improvement of one task (its
    Mann-Whitney U over the pairs), vectorised over the resamples."""
    pairs = x[:, None, :] - y[None, :, :]
    return (pairs > 0).mean(axis=(0, 1)) + 0.5 * (pairs == 0).mean(axis=(0, 1))


def _resamples(values: np.ndarray, seed: int) -> np.ndarray:
    """``REPS`` stratified bootstrap resamples of ``values`` (rliable's), as columns."""
    with _seeded_bootstrap(seed) as random_state:
        bootstrap = rly.StratifiedBootstrap(_column(values), random_state=random_state)
        return np.stack([data[0][0][:, 0] for data in bootstrap.bootstrap(REPS)], axis=1)


def _interval(replicates: np.ndarray) -> tuple[float, float]:
    tail = 100 * (1 - LEVEL) / 2
    low, high = np.percentile(replicates, [tail, 100 - tail])
    return float(low), float(high)


def compare(x: np.ndarray, y: np.ndarray, seed: int = 0) -> dict[str, float]:
    """x against y, two independent sets of seeds: ``difference`` (of the means) and
    ``p_improvement`` (rliable's probability of improvement of x over y), each with its 95 %
    percentile interval over resamples of each side on its own (``_low``, ``_high``: NaN
    below ``MIN_SEEDS`` on either side); ``p_ahead`` and ``p_behind``, the one-sided
    permutation p of x above y and of x below y."""
    x, y = _finite(x), _finite(y)
    result = {
        "difference": float(
            metrics.aggregate_mean(_column(x)) - metrics.aggregate_mean(_column(y))
        ),
        "p_improvement": float(metrics.probability_of_improvement(_column(x), _column(y))),
        "p_ahead": permutation_p(x, y, seed=seed),
        "p_behind": permutation_p(y, x, seed=seed),
    }
    nan = (float("nan"), float("nan"))
    difference_interval = improvement_interval = nan
    if min(len(x), len(y)) >= MIN_SEEDS:
        ours, theirs = _resamples(x, seed), _resamples(y, seed + 1)
        difference_interval = _interval(ours.mean(axis=0) - theirs.mean(axis=0))
        improvement_interval = _interval(_pairwise_improvement(ours, theirs))
    result["difference_low"], result["difference_high"] = difference_interval
    result["p_improvement_low"], result["p_improvement_high"] = improvement_interval
    return result


def curve_band(runs: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per epoch of a method's curves (``runs``: seeds x epochs, NaN where a seed has no such
    epoch): the mean over its seeds and the 95 % stratified bootstrap interval of it, the
    epochs as strata (NaN below ``MIN_SEEDS`` seeds)."""
    mean = np.nanmean(runs, axis=0)
    nan = np.full(runs.shape[1], np.nan)
    if len(runs) < MIN_SEEDS or np.isnan(runs).any():
        return mean, nan, nan.copy()
    with _seeded_bootstrap(seed) as random_state:
        _, intervals = rly.get_interval_estimates(
            {"curves": runs},
            lambda scores: scores.mean(axis=0),
            reps=REPS,
            confidence_interval_size=LEVEL,
            random_state=random_state,
        )
    low, high = intervals["curves"]
    return mean, low, high


def seed_values(values: np.ndarray, digits: int = 2) -> str:
    """Each seed's value and, from two seeds, their range, for where no interval is given:
    ``0.82 / 0.35; range 0.35 to 0.82``."""
    values = _finite(values)
    each = " / ".join(f"{value:.{digits}f}" for value in values)
    if len(values) < 2:
        return each
    return f"{each}; range {values.min():.{digits}f} to {values.max():.{digits}f}"


EXACT_SPLITS = 200_000
"""Up to this many splits of the pooled seeds a permutation test enumerates them all (10 seeds
a side: 184,756); beyond, it draws ``PERMUTATION_DRAWS`` of them at random."""
PERMUTATION_DRAWS = 100_000


def permutation_p(
    x: np.ndarray, y: np.ndarray, alternative: str = "greater", seed: int = 0
) -> float:
    """The permutation test's p of the difference of means, x's minus y's: the fraction of
    the splits of the pooled values into groups of x's and y's sizes whose difference is at
    least as extreme as the observed one (``greater``: as large; ``two-sided``: as large in
    size). Exact over every split up to ``EXACT_SPLITS``, else Monte Carlo, (k + 1) / (n + 1).
    With 3 seeds a side every x above every y gives the exact one-sided p of 1/20 = 0.05, the
    smallest such a design can give."""
    if alternative not in ("greater", "two-sided"):
        raise ValueError(f"alternative {alternative!r}: greater or two-sided")
    x, y = _finite(x), _finite(y)
    if not len(x) or not len(y):
        return float("nan")
    pooled = np.concatenate([x, y])
    size, total = len(x), pooled.sum()

    def differences(sums: np.ndarray) -> np.ndarray:
        return sums / size - (total - sums) / len(y)

    observed = float(differences(np.array([x.sum()]))[0])
    exact = math.comb(len(pooled), size) <= EXACT_SPLITS
    if exact:
        chosen = np.array(list(itertools.combinations(range(len(pooled)), size)))
    else:
        rng = np.random.default_rng(seed)
        chosen = np.argsort(rng.random((PERMUTATION_DRAWS, len(pooled))), axis=1)[:, :size]
    splits = differences(pooled[chosen].sum(axis=1))
    tolerance = 1e-12  # the observed split itself, summed in another order
    if alternative == "greater":
        extreme = int((splits >= observed - tolerance).sum())
    else:
        extreme = int((np.abs(splits) >= abs(observed) - tolerance).sum())
    if exact:
        return extreme / len(splits)
    return (extreme + 1) / (len(splits) + 1)  # the observed split counted once


def random_effects(groups: Sequence[np.ndarray]) -> dict[str, float]:
    """The one-way random-effects analysis of variance of ``groups`` (a factor's levels, such
    as skill-library draws, each with its seeds' scores): the mean squares between and within
    the levels (``ms_within`` is the seed's variance), the factor's variance (``between``:
    max(0, (MS between - MS within) / n0), n0 the levels' effective size, their size when all
    are equal), the factor's ``share`` of the two variances, and F with its p
    on (levels - 1, runs - levels) degrees of freedom (``p`` below ``SIGNIFICANCE``: the
    factor is significant). NaN where the levels or their seeds are too few (two levels of
    two seeds at least), or where no score varies at all."""
    groups = [_finite(group) for group in groups]
    groups = [group for group in groups if len(group)]
    sizes = np.array([len(group) for group in groups])
    runs, levels = int(sizes.sum()), len(groups)
    result = {"levels": float(levels), "runs": float(runs)}
    keys = ("ms_between", "ms_within", "between", "share", "f", "p")
    if levels < 2 or runs <= levels:
        return result | {key: float("nan") for key in keys}
    grand = np.concatenate(groups).mean()
    means = np.array([group.mean() for group in groups])
    ms_between = float((sizes * (means - grand) ** 2).sum() / (levels - 1))
    ms_within = float(sum(((g - g.mean()) ** 2).sum() for g in groups) / (runs - levels))
    effective = float((runs - (sizes**2).sum() / runs) / (levels - 1))
    between = max(0.0, (ms_between - ms_within) / effective)
    total = between + ms_within
    with np.errstate(divide="ignore", invalid="ignore"):
        f = float(np.divide(ms_between, ms_within))
    p = float(stats.f.sf(f, levels - 1, runs - levels)) if not math.isnan(f) else math.nan
    return result | {
        "ms_between": ms_between,
        "ms_within": ms_within,
        "between": between,
        "share": between / total if total > 0 else math.nan,
        "f": f,
        "p": p,
    }


def interval_coverage(
    seeds: int, trials: int = 10_000, seed: int = 0, mean: float = 0.5, spread: float = 0.15
) -> float:
    """The fraction of ``trials`` simulated lines of ``seeds`` normal scores (``mean``,
    ``spread``) whose 95 % bootstrap interval of the mean covers the true mean: what "95 %"
    is at that many seeds. The interval is the report's: ``REPS`` resamples of the seeds with
    replacement (rliable's stratified bootstrap of one task has one stratum) and their 2.5th
    and 97.5th percentiles, here drawn for every trial at once."""
    rng = np.random.default_rng(seed)
    scores = rng.normal(mean, spread, (trials, seeds))
    picks = rng.integers(0, seeds, (trials, REPS, seeds))
    means = np.take_along_axis(scores[:, None, :], picks, axis=2).mean(axis=2)
    tail = 100 * (1 - LEVEL) / 2
    low, high = np.percentile(means, [tail, 100 - tail], axis=1)
    return float(((low <= mean) & (mean <= high)).mean())


def across_tasks(scores: dict[str, np.ndarray], seed: int = 0) -> dict[str, dict[str, float]]:
    """Per line, from its (seeds x tasks) matrix of scores: the IQM over every run of every
    task (``iqm``) with its 95 % stratified bootstrap interval, the tasks as strata (rliable's
    aggregate; ``iqm_low``, ``iqm_high``)."""
    with _seeded_bootstrap(seed) as random_state:
        points, intervals = rly.get_interval_estimates(
            scores,
            lambda matrix: np.array([metrics.aggregate_iqm(matrix)]),
            reps=REPS,
            confidence_interval_size=LEVEL,
            random_state=random_state,
        )
    return {
        line: {
            "iqm": float(points[line][0]),
            "iqm_low": float(intervals[line][0, 0]),
            "iqm_high": float(intervals[line][1, 0]),
        }
        for line in scores
    }


def run_profiles(
    scores: dict[str, np.ndarray], thresholds: np.ndarray, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's performance profiles: per line, the fraction of its runs (every seed of every
    task) scoring above each threshold, and its 95 % stratified bootstrap band (2 x
    thresholds)."""
    with _seeded_bootstrap(seed):
        return rly.create_performance_profile(
            scores, thresholds, reps=REPS, confidence_interval_size=LEVEL
        )


def improvement_across_tasks(
    pairs: dict[str, tuple[np.ndarray, np.ndarray]], seed: int = 0
) -> dict[str, dict[str, float]]:
    """Per pair of (seeds x tasks) matrices, X's and Y's: rliable's probability of
    improvement averaged over the tasks (``p_improvement``) with its 95 % stratified
    bootstrap interval (``_low``, ``_high``), each side's seeds resampled within each task."""
    with _seeded_bootstrap(seed) as random_state:
        points, intervals = rly.get_interval_estimates(
            pairs,
            metrics.probability_of_improvement,
            reps=REPS,
            confidence_interval_size=LEVEL,
            random_state=random_state,
        )
    return {
        pair: {
            "p_improvement": float(points[pair]),
            "p_improvement_low": float(intervals[pair][0, 0]),
            "p_improvement_high": float(intervals[pair][1, 0]),
        }
        for pair in pairs
    }
