"""The stage functions of the workbench's pipelines: each adapts one library entry point to the
engine (config in, artifacts out, metrics and checkpoints through the stage context)."""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.config import stable_hash
from workbench.methods import train
from workbench.models.fit import fit_skill_model
from workbench.models.skill_model import MODEL_FILE, save_skill_model
from workbench.pipeline.artifacts import MANIFEST, StageFolder, read_json, write_json
from workbench.pipeline.stage import StageContext
from workbench.rl.policy_file import BEST_POLICY_FILE, POLICY_FILE, load_agent, save_policy
from workbench.rl.trainer import evaluate
from workbench.rl.vec_env import LockstepGoalEnvs
from workbench.run_config import TaskRunConfig
from workbench.skills.collect import collect_outcomes, summarize_records
from workbench.skills.library import SKILLS
from workbench.skills.loaded import SkillLibrary
from workbench.skills.skill import Skill

RECORDS_FILE = "records.npz"
RECORDS_MANIFEST = "records.json"
MODEL_METRICS = "metrics.json"
SKILL_FINAL_EVAL_SEED = 200_000
TASK_RUN_KIND = "task.train"
"""The stage kind of one task run (what its manifest names)."""


def train_task(ctx: StageContext) -> dict[str, float]:
    """Train a policy (``TaskRunConfig``) on a task or a skill's scene; outputs ``policy.pt``
    (see ``workbench.rl.policy_file``): the last epoch's agent and the test-success history; and
    ``best_policy.pt``, the agent of its best epoch."""
    skills = SkillLibrary.from_stage_outputs(ctx.inputs) if ctx.inputs else None
    return _train(ctx, ctx.config, skills)


def _train(
    ctx: StageContext, run: TaskRunConfig, skills: SkillLibrary | None = None
) -> dict[str, float]:
    trained = train(run, ctx, skills)
    save_policy(ctx.output / POLICY_FILE, run.env, trained.dims, run.train, trained.policy_state())
    if trained.best is not None:
        save_policy(ctx.output / BEST_POLICY_FILE, run.env, trained.dims, run.train, trained.best)
    return trained.summary


def train_skill(ctx: StageContext) -> dict[str, float]:
    """Train one skill (``SkillTrainRun``) on its scene, then score its deterministic policy on
    ``final_eval_episodes`` fresh test episodes (``final/test_success_eval``)."""
    config = ctx.config
    run = TaskRunConfig(env=SKILLS[config.skill].env_id, seed=config.seed, train=config.train)
    summary = _train(ctx, run)
    agent, _ = load_agent(ctx.output / POLICY_FILE)  # as the library will load it
    envs = LockstepGoalEnvs(
        run.env, run.train.n_envs, config.seed * 1000 + SKILL_FINAL_EVAL_SEED, variant="test"
    )
    summary["final/test_success_eval"] = evaluate(agent, envs, config.final_eval_episodes)[0]
    summary["final/eval_episodes"] = float(config.final_eval_episodes)
    envs.close()
    return summary


def collect_skill(ctx: StageContext) -> dict[str, float]:
    """Record outcomes of one skill (``SkillCollectRun``); outputs ``records.npz`` and the
    manifest ``records.json`` (counts, success fraction, the collection config's hash)."""

    config = ctx.config
    library = [
        Skill.load(name.split("/")[1], folder / POLICY_FILE)
        for name, folder in sorted(ctx.inputs.items())
    ]
    (skill,) = [s for s in library if s.name == config.skill]
    records = collect_outcomes(
        skill,
        library,
        config.collect,
        config.seed,
        checkpoint=ctx.load_checkpoint(),
        save=ctx.save_checkpoint,
        progress=lambda done: ctx.progress(records=done, total=config.collect.records),
    )
    arrays: dict[str, Any] = records  # numpy's stub takes ** for its allow_pickle flag
    np.savez_compressed(ctx.output / RECORDS_FILE, **arrays)
    manifest = {
        "skill": config.skill,
        "config_hash": stable_hash(config.model_dump(mode="json")),
        "fields": list(records),
        **summarize_records(records, list(config.collect.start_envs)),
    }
    write_json(ctx.output / RECORDS_MANIFEST, manifest)
    ctx.tracker.log_dict(ctx.run_id, manifest, RECORDS_MANIFEST)
    return {
        "collect/records": float(manifest["records"]),
        "collect/success_fraction": manifest["success_fraction"],
        "collect/mean_steps": manifest["mean_steps"],
    }


def fit_skill(ctx: StageContext) -> dict[str, float]:
    """Fit one skill's T and u (``SkillFitRun``) on its records; outputs ``skill_model.pt`` and
    the held-out metrics ``metrics.json``."""

    config = ctx.config
    (folder,) = ctx.inputs.values()
    with np.load(folder / RECORDS_FILE) as data:
        records = {key: data[key] for key in data.files}
    steps = {"successor": 0, "success": 0}

    def report(model: str, epoch: int, train_loss: float, val_loss: float) -> None:
        metrics = {f"fit/{model}/train_loss": train_loss, f"fit/{model}/val_loss": val_loss}
        ctx.log_metrics(metrics, step=steps[model])
        steps[model] += 1

    model, metrics = fit_skill_model(records, config.models, config.seed, report)
    save_skill_model(ctx.output / MODEL_FILE, config.skill, model)
    write_json(ctx.output / MODEL_METRICS, {"skill": config.skill, **metrics})
    return {f"model/{key}": value for key, value in metrics.items()}


def time_search(ctx: StageContext) -> dict[str, float]:
    """The branching-factor timing table (``TimingRun``) on the fitted skill library; outputs
    ``timing.json`` (with the machine) and returns ``timing/B<b>/<field>`` metrics."""
    from workbench.machine import machine_info
    from workbench.report.tables import timing_metrics
    from workbench.search_timing import bench_search

    config = ctx.config
    library = SkillLibrary.from_stage_outputs(ctx.inputs)
    timing = config.timing
    result = bench_search(
        library, timing.task, timing.branching_factors, config.search, timing.episodes
    )
    write_json(ctx.output / "timing.json", {"machine": machine_info(), **result})
    return timing_metrics(result["branching"])


def report_runs(ctx: StageContext) -> dict[str, float]:
    """The report (``ReportRun``) of exactly the task runs this stage needs, written into
    its output: figures, tables, curves (``workbench.report.build``)."""
    # imported here: matplotlib, pandas and scipy would cost every command's start-up
    from workbench.pipeline.stage_runs import tracked_run_id
    from workbench.report.build import write_report
    from workbench.report.curves import run_curves

    config = ctx.config
    manifests = {name: read_json(folder / MANIFEST) for name, folder in ctx.inputs.items()}

    def run_of(name: str) -> tuple[str, dict[str, str]]:
        run = TaskRunConfig.model_validate(manifests[name]["config"])
        folder = ctx.inputs[name]
        # an imported stage's run is the one its import made (a cluster worker's, say)
        run_id = tracked_run_id(StageFolder(folder.parent, folder.name), ctx.tracker)
        return run_id or manifests[name]["run_id"], run.tags()

    figures = {
        name: run_curves(ctx.tracker, [run_of(stage) for stage in stages])
        for name, stages in config.figures.items()
    }
    timing = manifests["timing"]["metrics"] if config.timing else None
    write_report(ctx.output, config.experiment, figures, timing)
    return {}
