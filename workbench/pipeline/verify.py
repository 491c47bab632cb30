"""Whether a task run's policy can have produced what its run says it did.

Import checks that a bundle is whole and that its stage is the one its config names; it cannot
check that the curve in its MLflow record was logged by the policy beside it: a forger writes
both. ``verify`` re-scores the final policy and sets the result against the run's claims, each
as a count of successes out of its episodes:

- the last point of its logged test curve (``train.eval_episodes`` test episodes), against
  ``episodes`` fresh test episodes of the same variant;
- each success rate it carries from the report's seeded starts (``report --by-start``),
  against the same seeded starts evaluated again: the same episodes, so on one machine the
  same count, across CPUs the same up to rounding.

A claim the re-scored policy makes implausible (Fisher's exact test, two-sided p below
``IMPLAUSIBLE_P``) marks the run as one whose curve its policy cannot reproduce.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from scipy.stats import fisher_exact

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.bundle import unpacked_bundle
from workbench.pipeline.by_start import OWN_STARTS, STARTS, metric_prefix, splits_starts
from workbench.pipeline.evaluate import evaluate_policy, find_policy
from workbench.pipeline.run_bundle import read_run_record, run_bundle_index
from workbench.pipeline.stage_runs import tracked_run_id
from workbench.pipeline.stages import TASK_RUN_KIND
from workbench.rl.policy_file import POLICY_FILE
from workbench.run_config import TaskRunConfig
from workbench.tracking import Tracker

IMPLAUSIBLE_P = 1e-3
"""Below this two-sided p a claim is taken as one the policy did not produce: with 100
re-scored episodes, a logged 20-episode success of 1.0 against a policy that solves 0.5."""
TEST_CURVE = "test/success_rate"


@dataclass(frozen=True)
class Claim:
    """One figure a run states (``successes`` of ``episodes``), and the policy's own."""

    run: str
    claim: str
    successes: int
    episodes: int
    rescored: int
    rescored_episodes: int

    @property
    def p(self) -> float:
        table = [
            [self.successes, self.episodes - self.successes],
            [self.rescored, self.rescored_episodes - self.rescored],
        ]
        return float(fisher_exact(table).pvalue)

    @property
    def reproduced(self) -> bool:
        return self.p >= IMPLAUSIBLE_P


@dataclass(frozen=True)
class RunToVerify:
    name: str
    policy: Path
    config: TaskRunConfig
    metrics: Mapping[str, list[tuple[int, float]]]


def verify_runs(home: Home, target: str, episodes: int = 100, seed: int = 0) -> list[Claim]:
    """The claims of the runs of ``target`` (a bundle of task runs, a stage identity or an
    MLflow run id of this home), each against its policy re-scored."""
    if episodes < 1 or episodes > 100_000:
        raise WorkbenchInputError(f"--episodes {episodes}: give 1 to 100,000")
    with _runs_of(home, target) as runs:
        return [claim for run in runs for claim in _claims(run, episodes, seed)]


@contextlib.contextmanager
def _runs_of(home: Home, target: str) -> Iterator[list[RunToVerify]]:
    path = Path(target)
    if target.endswith(".tar.gz"):
        run_bundle_index(path)
        configs = {TASK_RUN_KIND: TaskRunConfig}
        with tempfile.TemporaryDirectory() as scratch:
            library = home.stages if home.stages.is_dir() else None
            with unpacked_bundle(path, Path(scratch), configs) as bundle:
                runs = []
                for stage in bundle.stages:
                    _link_inputs(stage.folder, stage.manifest.inputs.values(), library)
                    record = read_run_record(path, stage)
                    assert isinstance(stage.config, TaskRunConfig)
                    runs.append(
                        RunToVerify(
                            stage.name, stage.folder / POLICY_FILE, stage.config, record.metrics
                        )
                    )
                yield runs
        return
    policy = find_policy(home, target)
    folder = StageFolder(home.stages, policy.parent.name)
    if policy.parent.parent != home.stages or not folder.is_finished():
        raise WorkbenchInputError(
            f"'{target}' is no finished task run of {home.root}: give a stage identity, an "
            "MLflow run id or a bundle (.tar.gz)"
        )
    manifest = folder.manifest()
    if manifest.get("kind") != TASK_RUN_KIND:
        raise WorkbenchInputError(f"'{target}' is a stage of kind {manifest.get('kind')!r}")
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    run_id = tracked_run_id(folder, tracker)
    if run_id is None:
        raise WorkbenchInputError(f"stage {folder.identity} has no MLflow run in this home")
    logged = tracker.client.get_run(run_id).data.metrics
    histories = {key: tracker.metric_history(run_id, key) for key in logged}
    config = TaskRunConfig.model_validate(manifest["config"])
    yield [RunToVerify(manifest["stage"], policy, config, histories)]


def _link_inputs(folder: Path, inputs: Iterable[str], library: Path | None) -> None:
    """A PAS policy's skill library is looked up beside its stage folder: the home's stages
    that the unpacked stage names as its inputs are linked there."""
    if library is None:
        return
    for identity in (PurePosixPath(p).name for p in inputs):
        source = library / identity
        if source.is_dir() and not (folder.parent / identity).exists():
            (folder.parent / identity).symlink_to(source)


def _claims(run: RunToVerify, episodes: int, seed: int) -> list[Claim]:
    claims = []
    curve = run.metrics.get(TEST_CURVE) or []
    if curve:
        step, value = max(curve)
        logged = run.config.train.eval_episodes
        result = evaluate_policy(run.policy, episodes, seed, "test", {})
        claims.append(
            Claim(
                run.name,
                f"test success at epoch {step}",
                round(value * logged),
                logged,
                int(result["successes"]),
                episodes,
            )
        )
    # the paper's claim is about the table starts: those, or the task's own
    if splits_starts(run.config.env):
        start, kwargs = "from the table", {"in_hand_probability": STARTS["from the table"]}
    else:
        start, kwargs = OWN_STARTS, {}
    for prefix_episodes, starts_seed in _by_start_results(run.metrics):
        prefix = metric_prefix(prefix_episodes, starts_seed, start)
        if f"{prefix}success" in run.metrics:
            value = run.metrics[f"{prefix}success"][-1][1]
            result = evaluate_policy(
                run.policy, prefix_episodes, starts_seed, "train", kwargs, starts_seed=starts_seed
            )
            claims.append(
                Claim(
                    run.name,
                    f"{start}, {prefix_episodes} seeded starts (seed {starts_seed})",
                    round(value * prefix_episodes),
                    prefix_episodes,
                    int(result["successes"]),
                    prefix_episodes,
                )
            )
    return claims


def _by_start_results(metrics: Mapping[str, object]) -> list[tuple[int, int]]:
    """(episodes, starts seed) of every by-start result among a run's metrics."""
    found = set()
    for key in metrics:
        parts = key.split("/")
        if len(parts) == 4 and parts[0] == "by_start" and parts[3] == "success":
            episodes, _, starts_seed = parts[1].partition("-episodes-seed-")
            if episodes.isdigit() and starts_seed.isdigit():
                found.add((int(episodes), int(starts_seed)))
    return sorted(found)
