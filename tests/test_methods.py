"""The method table: every entry has all its parts and trains one tiny epoch, so a new method
without its explorer, trainer or config section fails here rather than in a run."""

from __future__ import annotations

from typing import get_args

import pytest
import torch

from tests.conftest import tiny_library
from workbench.methods import METHODS, Method, sections
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.report.figures import line_look
from workbench.rl.config import TrainConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.run_config import TaskRunConfig

TINY = TrainConfig(
    epochs=1,
    episodes_per_epoch=2,
    cycles=2,
    updates_per_cycle=2,
    eval_episodes=2,
    save_buffer=False,
)


def test_the_method_names_are_the_tables():
    assert get_args(Method) == tuple(METHODS)


def test_every_owned_section_is_a_task_run_field_and_a_profile_section_of_its_model():
    for spec in METHODS.values():
        for section, owned in spec.sections.items():
            assert TaskRunConfig.model_fields[section].annotation == owned.model | None
            assert PipelineConfig.model_fields[section].annotation is owned.model


@pytest.mark.parametrize("method", list(METHODS))
def test_a_profiles_section_reaches_its_methods_runs(method):
    config = PipelineConfig(experiment="e", tasks=["workbench/PickAndMove-v0"], methods=[method])
    for section, owned in METHODS[method].sections.items():
        profiles = owned.model()
        object.__setattr__(config, section, profiles)
        assert getattr(config.task_run("workbench/PickAndMove-v0", method), section) is profiles


@pytest.mark.parametrize("method", list(METHODS))
def test_every_method_trains_one_tiny_epoch(method):
    spec = METHODS[method]
    run = TaskRunConfig(env="workbench/PickAndMove-v0", method=method, train=TINY)
    assert {s for s in sections() if getattr(run, s) is not None} == set(spec.sections)
    assert (run.skill_set is not None) == spec.uses_skills
    assert run.train.network.layer_norm == spec.layer_norm
    library = tiny_library()
    ctx = InMemoryContext()
    trained = spec.train(run.method_run(library if spec.uses_skills else None), ctx)
    assert 0.0 <= trained.summary["final/test_success_rate"] <= 1.0
    assert list(ctx.metrics) == [1] and "test/success_rate" in ctx.metrics[1]
    checkpoint = ctx.load_checkpoint()
    assert checkpoint["epoch"] == 1 and "buffer" not in checkpoint  # train.save_buffer=false
    # the frame's promises to every method: the replay records, the agent returned
    assert sorted(ctx.arrays) == ["rollouts/epoch0001_test.npz", "rollouts/epoch0001_train.npz"]
    train_record = ctx.arrays["rollouts/epoch0001_train.npz"]
    assert len(train_record["actions"]) == len(train_record["labels"]) == 50
    returned = trained.agent.state_dict()["actor"]
    for key, value in checkpoint["agent"]["actor"].items():
        assert torch.equal(returned[key], value)
    assert line_look(run.label).name == spec.label


@pytest.mark.parametrize("method", [m for m, spec in METHODS.items() if spec.uses_skills])
def test_a_skill_based_method_needs_the_library_stages(method):
    config = PipelineConfig(experiment="e", tasks=["workbench/PickAndMove-v0"], methods=[method])
    (run,) = [stage for stage in build_stages(config) if stage.name.startswith("train/")]
    assert run.needs and all(need.startswith("skills/") for need in run.needs)
    assert run.name == f"train/workbench/PickAndMove-v0/{method}-K1/seed0"
