"""Profiles, dotted overrides, and the one-line errors every bad input gets."""

from __future__ import annotations

import re

import pytest

from tests.conftest import run_cli
from workbench.config import apply_overrides, load_config
from workbench.errors import WorkbenchInputError
from workbench.pipeline.identity import identity_values
from workbench.pipeline.profile import PipelineConfig, build_stages, run_budget


def test_profile_and_overrides_resolve_to_the_expected_config():
    config = load_config(
        PipelineConfig,
        "her-fetch",
        ["tasks=[FetchReach-v4]", "train.epochs=7", "train.ddpg.actor_lr=3e-4", "seeds=[1, 2]"],
    )
    assert config.experiment == "her-fetch"
    assert config.tasks == ["FetchReach-v4"]
    assert config.seeds == [1, 2]
    assert config.train.epochs == 7
    assert config.train.ddpg.actor_lr == pytest.approx(3e-4)
    assert config.train.her.replay_k == 4, "a key the override does not touch keeps its value"
    assert config.train.ddpg.gamma == 0.98, "a key the profile does not set takes the default"
    stages = build_stages(config)
    assert [s.name for s in stages] == [
        "train/FetchReach-v4/her/seed1",
        "train/FetchReach-v4/her/seed2",
        "report",
    ]
    assert stages[-1].needs == tuple(s.name for s in stages[:2]), "the report needs every run"
    assert stages[0].tags == {"task": "FetchReach-v4", "method": "her", "seed": "1"}


def test_overrides_do_not_change_the_profile_document():
    document = {"train": {"epochs": 3}}
    merged = apply_overrides(document, ["train.epochs=4", "train.cycles=5"])
    assert document == {"train": {"epochs": 3}}
    assert merged == {"train": {"epochs": 4, "cycles": 5}}


def test_a_bracketed_override_key_keeps_its_dots():
    document = {"space": {"train.ddpg.actor_lr": {"low": 1e-4, "high": 1e-3}}}
    merged = apply_overrides(document, ["space[train.ddpg.actor_lr].high=1.0e-2"])
    assert merged == {"space": {"train.ddpg.actor_lr": {"low": 1e-4, "high": 1e-2}}}


def test_identity_follows_the_config():
    base = build_stages(load_config(PipelineConfig, "her-fetch"))[0]
    same = build_stages(load_config(PipelineConfig, "her-fetch"))[0]
    other = build_stages(load_config(PipelineConfig, "her-fetch", ["train.epochs=4"]))[0]
    assert base.identity({}) == same.identity({})
    assert base.identity({}) != other.identity({})


def test_further_grids_add_their_runs_once_and_a_figure_each():
    one_seed = [
        "seeds=[0]",
        "experiments.skill_sets.seeds=[0]",
        "experiments.model_error.seeds=[0]",
    ]
    config = load_config(PipelineConfig, "paper", one_seed)
    stages = {stage.name: stage for stage in build_stages(config)}
    figures = stages["report"].config.figures
    assert set(figures) == {"main", "skill_sets", "model_error"}
    assert len(figures["main"]) == 28, "4 tasks x (5 methods + HER and HERLASE, policy's grip)"
    assert len(figures["skill_sets"]) == 8, "HER and 3 sets"
    shared = "train/workbench/PutAInsideB-v0/herlase-K1/seed0"
    assert shared in figures["main"] and shared in figures["skill_sets"]
    assert shared in figures["model_error"]
    runs = [name for name in stages if name.startswith("train/")]
    assert len(runs) == 28 + 4 + 2, "main, then K2 and K3 on two tasks, then the high wall"
    assert set(stages["timing"].needs) == set(stages[shared].needs), "the library"


def test_a_variant_runs_its_method_with_its_keys_under_its_own_name():
    config = load_config(PipelineConfig, "paper", ["seeds=[0]", "tasks=[workbench/PickAndMove-v0]"])
    stages = {stage.name: stage for stage in build_stages(config)}
    her = stages["train/workbench/PickAndMove-v0/her/seed0"]
    variant = stages["train/workbench/PickAndMove-v0/her-grip-policy/seed0"]
    assert variant.config.method == "her" and variant.config.train.noise.grip == "policy"
    assert her.config.train.noise.grip == "noisy"
    assert variant.tags == {**her.tags, "variant": "her-grip-policy"}
    assert variant.config.train.ddpg.compile, "a speed key of the profile survives the variant"
    assert variant.identity({}) != her.identity({})
    assert variant.name in stages["report"].config.figures["main"]


def test_a_variant_sets_an_env_argument_beside_the_profile_s_own():
    variant = "variants.loose={method: herlase, set: [env_kwargs.xy_threshold=0.065]}"
    grid = ["seeds=[0]", "tasks=[workbench/PutAInsideB-v0]", "methods=[herlase, loose]"]
    config = load_config(PipelineConfig, "paper", [*grid, variant])
    stages = {stage.name: stage for stage in build_stages(config)}
    herlase = stages["train/workbench/PutAInsideB-v0/herlase-K1/seed0"].config
    assert herlase.env_kwargs == {"xy_threshold": 0.05}, "the profile's own"
    run = stages["train/workbench/PutAInsideB-v0/loose-K1/seed0"].config
    assert run.env_kwargs == {"xy_threshold": 0.065}
    config = load_config(
        PipelineConfig, "paper", [*grid, variant, "tasks=[workbench/StackAOnB-v0]"]
    )
    with pytest.raises(WorkbenchInputError, match="StackAOnB-v0 takes no argument 'xy_threshold'"):
        build_stages(config)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["methods=[her, hre]"], "'hre' is neither a method (her, "),
        (["variants.her={method: her, set: [train.noise.grip=policy]}"], "variant name 'her'"),
        (["variants.v={method: her, set: [train.noise.grip=tight]}", "methods=[v]"], "variant 'v'"),
        (["variants.v={method: her, set: [train.noise.grip]}"], "must look like key.subkey=value"),
        (
            ["variants.v={method: her, set: [train.epoks=3]}", "methods=[v]"],
            "TrainConfig has no setting 'epoks'",
        ),
        (
            ["variants.v={method: her, set: [train.epochs.x=1]}", "methods=[v]"],
            "is a value, it has no setting 'x'",
        ),
    ],
)
def test_a_bad_variant_is_named_before_any_work(overrides, message):
    with pytest.raises(WorkbenchInputError, match=re.escape(message)):
        build_stages(load_config(PipelineConfig, "smoke", overrides))


def test_a_profile_extends_another_key_by_key(tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text("experiment: b\ntasks: [FetchReach-v4]\ntrain: {epochs: 3, cycles: 4}\n")
    child = tmp_path / "child.yaml"
    child.write_text(f"extends: {base}\nexperiment: c\ntrain: {{epochs: 5}}\n")
    config = load_config(PipelineConfig, str(child))
    assert (config.experiment, config.tasks) == ("c", ["FetchReach-v4"])
    assert (config.train.epochs, config.train.cycles) == (5, 4)
    base.write_text(f"extends: {child}\nexperiment: b\n")
    with pytest.raises(WorkbenchInputError, match="extends itself"):
        load_config(PipelineConfig, str(child))


def test_the_paper_profile_runs_the_code_s_learner_at_one_update_per_env_step():
    config = load_config(PipelineConfig, "paper")
    authors = load_config(PipelineConfig, "authors-code")
    run = config.task_run("workbench/PutAInsideB-v0", "herlase")
    assert run_budget(run) == (160_000, 160_000)
    assert run.env_kwargs == {"xy_threshold": 0.05}, "the paper's task"
    # the authors' search, its calls' steps counted since they began (the paper's reading)
    assert run.lookahead == authors.lookahead.model_copy(update={"call_steps": "since_start"})
    assert run.lookahead.handover == "per_step" and authors.lookahead.call_steps == "skill_acted"
    assert config.train.model_copy(update={"cycles": 20}) == authors.train
    assert config.seeds == [0, 1, 2, 3, 4]


def test_skill_based_runs_need_the_skill_library():
    config = load_config(PipelineConfig, "smoke", ["skill_sets=[K1, K3]"])
    stages = {stage.name: stage for stage in build_stages(config)}
    assert stages["train/workbench/PickAndMove-v0/her/seed0"].needs == ()
    for skill_set in ("K1", "K3"):
        run = stages[f"train/workbench/PickAndMove-v0/herlase-{skill_set}/seed0"]
        assert run.tags["skill_set"] == skill_set
        assert set(run.needs) == {
            f"skills/{skill}/{step}"
            for skill in ("transit", "grasp", "transfer")
            for step in ("train", "fit")
        }
        assert set(run.needs) <= set(stages)
    her = stages["train/workbench/PickAndMove-v0/her/seed0"].config
    assert her.lookahead is None and her.skill_set is None, "her's identity ignores the search"


def test_the_meta_controller_section_belongs_to_pas_and_her_pas_alone():
    config = load_config(
        PipelineConfig, "smoke", ["methods=[her, pas, her_pas]", "macro.choice=scores"]
    )
    stages = {stage.name: stage for stage in build_stages(config)}
    her = stages["train/workbench/PickAndMove-v0/her/seed0"]
    assert her.config.macro is None
    assert "macro" not in identity_values(her.config), "no section of PAS in her's identity"
    for method in ("pas", "her_pas"):
        run = stages[f"train/workbench/PickAndMove-v0/{method}-K1/seed0"].config
        assert run.macro.choice == "scores" and run.lookahead is None


BAD_INPUTS = [
    (["run-pipeline", "smoke", "train.network.hidden=[100000000]"], "less than or equal to 4096"),
    (["run-pipeline", "smoke", "train.network.hidden=[-1]"], "greater than or equal to 1"),
    (["train", "--env", "FetchReach-v4", "--seed", "9" * 23], "less than or equal to 1000000"),
    (["run-pipeline", "smoke", "seeds=[0, 10000000]"], "less than or equal to 1000000"),
    (["run-pipeline", "smoke", f"experiment={'é' * 60}"], "folder would be over 255 bytes"),
    (["run-pipeline", "smoke", f"experiment={'x' * 120_000}"], "1-100 characters, not 120000"),
    (["train", "--env", "FetchReach-v4", "--experiment", ".."], "'..' is not allowed"),
    (["run-pipeline", "smoke", "bogus=1"], "unknown key 'bogus'; allowed: experiment, tasks"),
    (
        ["run-pipeline", "smoke", "train.ddpg.lr=1"],
        "unknown key 'train.ddpg.lr'; allowed: actor_lr",
    ),
    (["run-pipeline", "smoke", "train.epochs=abc"], "'train.epochs': 'abc'"),
    (["run-pipeline", "smoke", "train.epochs=0"], "'train.epochs': 0 (input should be greater"),
    (["run-pipeline", "smoke", "tasks=[FetchFly-v9]"], "'FetchFly-v9' (unknown env id; allowed: "),
    (
        ["run-pipeline", "smoke", "methods=[sac]"],
        "'methods': 'sac' is neither a method (her, her_paramnoise, pas, her_pas, herlase)",
    ),
    (["run-pipeline", "smoke", "train.her.strategy=past"], "'past' (input should be 'final'"),
    (
        ["run-pipeline", "smoke", "macro.choice=argmax"],
        "invalid value for 'macro.choice': 'argmax' (input should be 'gumbel_softmax' or 'scores')",
    ),
    (["run-pipeline", "smoke", "macro.commit=0"], "'macro.commit': 0 (input should be greater"),
    (["run-pipeline", "smoke", "seeds=[0, 0]"], "listed more than once: 0"),
    (["run-pipeline", "smoke", "seeds=[-1]"], "'seeds.0': -1"),
    (["run-pipeline", "smoke", "train.n_envs=3"], "must be a multiple of n_envs (3)"),
    (["run-pipeline", "smoke", "train.epochs"], "override 'train.epochs' must look like"),
    (["run-pipeline", "smoke", "experiment.name=x"], "'experiment' is a value"),
    (
        ["run-pipeline", "nope"],
        "unknown profile 'nope'; available: authors-code, headline, her-fetch, paper",
    ),
    (
        ["run-pipeline", "smoke", "skill_sets=[K4]"],
        "unknown skill set 'K4'; allowed: K1 = {transit, grasp, transfer}, K2 = {grasp, "
        "transfer}, K3 = {transit, transfer}",
    ),
    (
        ["skills", "fit", "smoke", "skills.collect.start_envs={workbench/Transit-v0: 1}"],
        "has no object state; allowed: workbench/Grasp-v0",
    ),
    (["skills", "report", "smoke"], "skill stages not finished for this config: skills/transit"),
    (
        ["run-pipeline", "smoke", "tasks=[FetchReach-v4]", "methods=[herlase]"],
        "invalid config: 'methods': method 'herlase' explores with the skills, which need one "
        "of the paper's tasks, not 'FetchReach-v4'",
    ),
    (["train", "--env", "FetchPush-v4", "--method", "herlase"], "not 'FetchPush-v4'; allowed"),
    (["run-pipeline", "missing.yaml"], "profile file 'missing.yaml' does not exist"),
    (["run-pipeline", "smoke", "--jobs", "0"], "'--jobs'"),
    (["run-pipeline", "smoke", "--frobnicate"], "No such option: --frobnicate"),
    (["train", "--env", "Nope-v0"], "'env': 'Nope-v0' (unknown env id"),
    (["train", "--env", "FetchReach-v4", "ddpg.gamma=1.5"], "'train.ddpg.gamma': 1.5"),
    (["train", "--env", "FetchReach-v4", "train.ddpg.gamma=1.5"], "'train.ddpg.gamma': 1.5"),
    (
        [
            "train",
            "--env",
            "workbench/PickAndMove-v0",
            "--method",
            "herlase",
            "lookahead.search.branching_factor=0",
        ],
        "'lookahead.search.branching_factor': 0 (input should be greater",
    ),
    (["config", "smoke", "train.epochs=0"], "'train.epochs': 0 (input should be greater"),
    (["config", "nope"], "unknown profile 'nope'"),
    (["skills", "import", "nope"], "unknown skill library 'nope'; shipped: paper"),
    (["skills", "import", "missing.tar.gz"], "bundle 'missing.tar.gz' is not a file"),
    (["bench", "train", "--env", "Nope-v0"], "invalid value for '--env': 'Nope-v0'"),
    (
        ["bench", "train", "--stepping", "serial"],
        "invalid value for '--stepping': 'serial' (allowed: threads, processes)",
    ),
    (
        ["train", "--env", "workbench/PickAndMove-v0", "--env-kwarg", "in_hand=1"],
        "env_kwargs: workbench/PickAndMove-v0 takes no argument 'in_hand'; allowed: "
        "distance_threshold, in_hand_probability",
    ),
    (
        ["train", "--env", "workbench/PickAndMove-v0", "--env-kwarg", "in_hand_probability=2"],
        "in_hand_probability must be in [0, 1], got 2",
    ),
    (
        ["run-pipeline", "smoke", "env_kwargs={workbench/StackAOnB-v0: {in_hand: 1}}"],
        "env_kwargs: workbench/StackAOnB-v0 takes no argument 'in_hand'",
    ),
    (["bench", "learn", "--env", "FetchPush-v4", "her.k=3"], "unknown key 'train.her.k'"),
    (
        ["bench", "pas", "--method", "her"],
        "Invalid value for '--method': Value error, 'her' is not one of 'pas'",
    ),
    (["bench", "clone", "--env", "FetchReach-v4"], "invalid value for '--env': 'FetchReach-v4'"),
    (["bench", "clone", "train.network.hidden=[]"], "'train.network.hidden'"),
    (["bench", "pas", "macro.commit=0"], "'macro.commit': 0 (input should be greater"),
    (["study", "run", "branching_factor", "space[a.b]c=1"], "override 'space[a.b]c=1' must"),
    (
        ["run-pipeline", "smoke", "experiments={walls: {tasks: [FetchReach-v4]}}"],
        "'experiments.walls.methods': method 'herlase' explores with the skills",
    ),
    (
        ["run-pipeline", "smoke", "experiments={main: {tasks: [workbench/PickAndMove-v0]}}"],
        "'main' names the main grid",
    ),
    (["run-pipeline", "smoke", "timing.branching_factors=[0]"], "'timing.branching_factors.0'"),
    (["study", "run", "nope"], "unknown study 'nope'; available: branching_factor, model_error"),
    (
        ["study", "run", "skill_sets", "objective.metric=success_at"],
        "'epoch' is required by metric 'success_at' and only by it",
    ),
    (["study", "run", "skill_sets", "--storage", "redis://x"], "storage 'redis://x' is not a"),
    (
        ["study", "run", "skill_sets", "--storage", "postgresql://u:secret@127.0.0.1:1/none"],
        "cannot open storage 'postgresql+psycopg://u:***@127.0.0.1:1/none'",
    ),
    (["study", "show", "nope"], "no study 'nope' in the journal file; existing: none"),
    (["worker", "--study", "nope"], "no study 'nope' in the journal file"),
]


@pytest.mark.parametrize(("args", "expected"), BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_input_gives_one_line_and_exit_2(args, expected, tmp_path, capsys):
    home = tmp_path / "home"
    code, out, err = run_cli(["--home", str(home), *args], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("workbench: error: ")
    assert expected in lines[0]
    assert "Traceback" not in err + out
    assert not (home / "mlflow.db").exists(), "nothing may be tracked before input is valid"
    assert not (home / "optuna").exists(), "no study storage either"


def test_bad_profile_files(tmp_path, capsys):
    not_yaml = tmp_path / "broken.yaml"
    not_yaml.write_text("tasks: [FetchReach-v4\n")
    code, _, err = run_cli(["--home", str(tmp_path / "h"), "run-pipeline", str(not_yaml)], capsys)
    assert code == 2 and "is not valid YAML" in err and len(err.strip().splitlines()) == 1

    a_list = tmp_path / "list.yaml"
    a_list.write_text("- 1\n- 2\n")
    code, _, err = run_cli(["--home", str(tmp_path / "h"), "run-pipeline", str(a_list)], capsys)
    assert code == 2 and "must be a mapping of keys, not list" in err


def test_missing_required_key(tmp_path):
    profile = tmp_path / "p.yaml"
    profile.write_text("experiment: x\n")
    with pytest.raises(WorkbenchInputError, match="missing required key 'tasks'"):
        load_config(PipelineConfig, str(profile))


def test_help_lists_the_commands(capsys):
    code, out, _ = run_cli(["--help"], capsys)
    assert code == 0
    assert "run-pipeline" in out and "train" in out


@pytest.mark.parametrize("command", [["runs", "list"], ["study", "run"], ["evaluate"]])
def test_each_commands_help_names_the_home_it_takes_after_its_name(command, capsys):
    """``workbench runs list --home H`` works: its help says so (the root takes the option).
    Its flags show no type: they take no value (typer would write ``<bool>``)."""
    code, out, _ = run_cli([*command, "--help"], capsys)
    assert code == 0
    assert "Every command takes --home H (before or after its name" in " ".join(out.split())
    assert "--help" in out and "<bool>" not in out


def test_config_prints_the_resolved_profile_and_its_keys(capsys):
    import yaml

    code, out, _ = run_cli(["config", "quick", "train.epochs=3"], capsys)
    assert code == 0 and yaml.safe_load(out)["train"]["epochs"] == 3
    code, out, _ = run_cli(["config", "quick", "--keys"], capsys)
    lines = {line.split(":")[0]: line for line in out.splitlines()}
    assert "train.epochs: int = 15  (default 50)  # epochs of training" in lines["train.epochs"]
    assert lines["lookahead.refit.every_calls"].startswith("lookahead.refit.every_calls: int")
    assert "'uniform' | 'state_biased'" in lines["lookahead.search.goal_sampling"]
    for speed in ("lookahead.search.device", "train.env_stepping"):  # not in the dump
        assert lines[speed].endswith("(not part of a run's identity)"), speed


def test_train_takes_run_pipelines_namespace_and_dry_runs(tmp_path, capsys):
    import yaml

    home = str(tmp_path / "home")
    args = ["--home", home, "train", "--env", "workbench/PickAndMove-v0", "--method", "herlase"]
    overrides = ["lookahead.search.branching_factor=3", "train.her.strategy=future"]
    code, out, err = run_cli([*args, *overrides, "her.replay_k=4", "--dry-run"], capsys)
    assert code == 0, err
    assert "10 stage(s)" in out and "lookahead:" not in out, "the plan alone, no YAML"
    shown = [*args, *overrides, "her.replay_k=4", "--dry-run", "--show-config"]
    code, out, err = run_cli(shown, capsys)
    assert code == 0, err
    resolved = yaml.safe_load(out.split("\n\n")[0])
    assert resolved["lookahead"]["search"]["branching_factor"] == 3
    assert (
        resolved["train"]["her"] | {"strategy": "future", "replay_k": 4} == resolved["train"]["her"]
    )
    assert "train/workbench/PickAndMove-v0/herlase-K1/seed0" in out
    assert not (tmp_path / "home" / "stages").exists(), "a dry run writes nothing"


def test_skill_epochs_given_in_skills_train_are_refused_not_ignored(tmp_path, capsys):
    home = tmp_path / "home"
    args = ["--home", str(home), "run-pipeline", "smoke", "skills.train.epochs=3", "--dry-run"]
    code, _, err = run_cli(args, capsys)
    assert code == 2
    assert "skills.train.epochs=3 would be ignored" in err
    assert "skills.epochs.transit" in err and len(err.strip().splitlines()) == 1
    assert not home.exists()


def test_version_and_a_home_given_after_the_subcommand(tmp_path, capsys):
    from workbench import __version__

    code, out, _ = run_cli(["--version"], capsys)
    assert code == 0 and out.strip() == f"workbench {__version__}"
    home = tmp_path / "after"
    for args in (["report", "smoke", "--home", str(home)], ["report", f"--home={home}", "smoke"]):
        code, _, err = run_cli(args, capsys)
        assert code == 2 and str(home) in err, err


def test_table_cells_keep_their_digits_and_a_piped_table_keeps_each_row_on_one_line(capsys):
    from rich.table import Table

    from workbench.terminal import cell_text, table_console

    assert [cell_text(v) for v in (4.43e-4, 2000.0, 0.925, 7, None)] == [
        "0.000443",
        "2000",
        "0.925",
        "7",
        "",
    ]
    headers = [f"train.ddpg.parameter_with_a_long_name_{i}" for i in range(8)]
    table = Table(*headers)
    table.add_row(*(cell_text(1e-4 * (i + 1)) for i in range(8)))
    table_console().print(table)  # captured: not a terminal
    lines = capsys.readouterr().out.splitlines()
    assert any(all(h in line for h in headers) for line in lines), "no header cut or wrapped"
    assert any("0.0001" in line and "0.0008" in line for line in lines), "the row on one line"


def test_method_choices_are_in_the_help_and_a_wrong_one_is_refused_naming_them(capsys):
    from typing import get_args

    from workbench.method_names import Method

    code, out, _ = run_cli(["train", "--help"], capsys)
    assert code == 0 and "<her|her_paramnoise|pas" in " ".join(out.split())
    code, _, err = run_cli(["train", "--env", "FetchReach-v4", "--method", "hre"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "'hre' is not one of" in err and all(f"'{name}'" in err for name in get_args(Method))


def test_runs_list_names_each_finished_task_run_as_mlflow_and_evaluate_do(tmp_path, capsys):
    """Two tiny task runs, then ``runs list``: a row per run with its experiment, MLflow run
    name, line, seed and final success, and the identity ``evaluate`` takes; an empty home
    lists none."""
    import json

    home = str(tmp_path / "home")
    tiny = ["--epochs", "1", "episodes_per_epoch=2", "cycles=1", "updates_per_cycle=1"]
    tiny += ["eval_episodes=2"]
    for seed in ("1", "0"):
        args = ["--home", home, "train", "--env", "FetchReach-v4", "--seed", seed, *tiny]
        code, _, err = run_cli(args, capsys)
        assert code == 0, err
    code, out, err = run_cli(["--home", home, "runs", "list", "--json"], capsys)
    assert code == 0, err
    rows = [json.loads(line) for line in out.splitlines()]
    assert [(r["method"], r["seed"]) for r in rows] == [("her", 0), ("her", 1)], "in order"
    assert {r["task"] for r in rows} == {"FetchReach-v4"}
    assert all(r["run"] and r["run id"] and 0.0 <= r["final success"] <= 1.0 for r in rows)
    code, out, err = run_cli(
        ["--home", home, "evaluate", rows[0]["identity"], "--episodes", "2"], capsys
    )
    assert code == 0, err
    assert rows[1]["run"] == "her s1 FetchReach", "the line and seed lead the name"
    code, out, err = run_cli(
        ["--home", home, "evaluate", rows[1]["run"], "--episodes", "2", "--json"], capsys
    )
    assert code == 0, err
    assert rows[1]["identity"] in json.loads(out)["policy"], "the run of that name"
    code, _, err = run_cli(["--home", home, "evaluate", "her s7 FetchReach"], capsys)
    assert code == 2 and "no finished task run named 'her s7 FetchReach'" in err
    code, out, _ = run_cli(["--home", str(tmp_path / "empty"), "runs", "list"], capsys)
    assert code == 0 and "0 task run(s)" in out
