"""The pipeline on a real local Ray cluster (``ray start`` on 127.0.0.1: a head without CPUs
for the driver's queue, worker nodes of one CPU each, no shared home): the same stage
identities and metrics as ``--jobs``, a node lost in the middle of a stage, Ctrl-C of the
driver and a rerun, a worker whose environment differs from the driver's."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from tests.conftest import TINY_LIBRARY, run_cli
from workbench.bench.cluster import LocalCluster, cluster_steps
from workbench.pipeline.stage import CHECKPOINT_FILE

pytest.importorskip("ray")

pytestmark = pytest.mark.services
TASK_RUN = ["methods=[her]", "experiments={}", "timing=null", "report=false"]
"""The smoke profile narrowed to its one task run that needs no skill library."""


@pytest.fixture(scope="module")
def cluster():
    """One cluster for the module (its start takes 10-20 s); each test adds the nodes it
    needs. Its temp dir is short: Ray's socket paths under it take at most 107 bytes. Its
    token is in this process's environment, as a user's is, for the drivers the tests start."""
    import ray

    with tempfile.TemporaryDirectory(prefix="ray-", dir="/tmp") as short:
        made = LocalCluster(Path(short))
        try:
            with pytest.MonkeyPatch.context() as environment:
                for name, value in made.auth_env.items():
                    environment.setenv(name, value)
                yield made
        finally:
            ray.shutdown()  # a driver in this process (run_cli) joined it
            made.stop()


class Driver:
    """``workbench run-pipeline smoke --ray ADDRESS`` as its own process, a user's driver,
    its output in a file (a pipe nobody reads would stop it once full)."""

    def __init__(self, home: Path, address: str, *overrides: str) -> None:
        command = [sys.executable, "-m", "workbench", "--home", str(home), "run-pipeline"]
        self.log = home.parent / f"{home.name}-driver-{time.monotonic_ns()}.log"
        with open(self.log, "w") as output:
            self.process = subprocess.Popen(
                [*command, "smoke", *overrides, "--ray", address],
                stdout=output,
                stderr=subprocess.STDOUT,
                env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
            )

    def wait(self, seconds: float) -> tuple[int, str]:
        code = self.process.wait(timeout=seconds)
        return code, self.log.read_text()

    def output(self) -> str:
        return self.log.read_text()


def _wait_for(condition, seconds: float, what: str, driver: Driver) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline or driver.process.poll() is not None:
            raise AssertionError(f"waited {seconds:.0f} s for {what}: {driver.output()}")
        time.sleep(0.2)


def _duplicate_points(home: Path) -> list:
    """(run, key, step) logged more than once in the home's MLflow store."""
    with sqlite3.connect(home / "mlflow.db") as connection:
        return connection.execute(
            "SELECT run_uuid, key, step, COUNT(*) FROM metrics GROUP BY run_uuid, key, step "
            "HAVING COUNT(*) > 1"
        ).fetchall()


def _stage_runs(home: Path, identity: str) -> list[tuple[str, str]]:
    """(run id, status) of the active MLflow runs tagged with a stage identity."""
    with sqlite3.connect(home / "mlflow.db") as connection:
        return connection.execute(
            "SELECT runs.run_uuid, runs.status FROM runs JOIN tags ON tags.run_uuid = "
            "runs.run_uuid WHERE tags.key = 'workbench.hash' AND tags.value = ? AND "
            "runs.lifecycle_stage = 'active'",
            (identity,),
        ).fetchall()


def _finished(home: Path) -> dict[str, dict]:
    """Stage identity -> manifest of the home's finished stages."""
    stages = home / "stages"
    return {
        p.name: json.loads((p / "manifest.json").read_text())
        for p in stages.iterdir()
        if (p / "manifest.json").is_file() and not p.name.startswith(".")
    }


def test_the_cluster_runs_the_stages_jobs_runs_with_the_same_identities_and_metrics(
    cluster, tmp_path, capsys
):
    """The smoke profile's HERLASE run with the tiny skill library (nine skill stages, a task
    run that needs them, the report) on two worker nodes and with --jobs 2: the same stages,
    the same final metrics, each cluster-run stage with one MLflow run in the driver's home,
    nested under the pipeline's run."""
    cluster.at_least(2)
    narrowed = ["methods=[herlase]", "experiments={}", "timing=null", *TINY_LIBRARY]
    local, remote = tmp_path / "local", tmp_path / "remote"
    code, _, err = run_cli(
        ["--home", str(local), "run-pipeline", "smoke", *narrowed, "-j", "2"], capsys
    )
    assert code == 0, err
    code, out = Driver(remote, cluster.address, *narrowed).wait(900)
    assert code == 0, out
    assert "on " in out  # the node each stage ran on
    here, there = _finished(local), _finished(remote)
    assert set(here) == set(there) and len(here) == 11
    for identity, manifest in here.items():
        for key, value in manifest["metrics"].items():
            if key.startswith("time/") or key.endswith("_s"):  # clock readings
                continue
            assert there[identity]["metrics"][key] == pytest.approx(value, abs=1e-6, nan_ok=True)
        if manifest["kind"] != "report":
            assert len(_stage_runs(remote, identity)) == 1
    assert _duplicate_points(remote) == []
    assert (remote / "reports" / "smoke" / "report.md").is_file()
    # what the cluster added around its 10 stages (the report ran beside the driver), by step
    assert "the cluster added" in out and "over 10 stage(s)" in out
    steps = cluster_steps(remote)
    assert set(steps) == {
        "check",
        "scratch store",
        "inputs",
        "result",
        "pack inputs",
        "dispatch",
        "import",
    }
    assert all(seconds >= 0 for seconds in steps.values())


def test_a_node_lost_mid_stage_costs_one_checkpoint_and_logs_each_step_once(cluster, tmp_path):
    """The task run's node is killed after its first epoch's checkpoint reached the driver:
    the task is sent to a second node, resumes there from that checkpoint, and the pipeline
    finishes with one run whose every (key, step) is logged once."""
    cluster.at_least(1)
    running = list(cluster.nodes)  # the task's node is among them
    home = tmp_path / "home"
    driver = Driver(home, cluster.address, *TASK_RUN, "train.epochs=6")
    _wait_for(
        lambda: any((home / "stages").glob(f"*.partial/checkpoint/{CHECKPOINT_FILE}")),
        300,
        "the first checkpoint in the driver's home",
        driver,
    )
    cluster.add_node()
    for port in running:
        cluster.kill_node(port)
    code, out = driver.wait(600)
    assert code == 0, out
    assert "its node was lost; sent again from its last checkpoint" in out, out
    assert "resuming from checkpoint" in out, out
    ((identity, manifest),) = _finished(home).items()
    runs = _stage_runs(home, identity)
    assert len(runs) == 1 and runs[0][1] == "FINISHED"
    assert _duplicate_points(home) == []
    with sqlite3.connect(home / "mlflow.db") as connection:
        steps = connection.execute(
            "SELECT step FROM metrics WHERE run_uuid = ? AND key = 'test/success_rate' "
            "ORDER BY step",
            (runs[0][0],),
        ).fetchall()
    assert [s for (s,) in steps] == [1, 2, 3, 4, 5, 6]
    assert manifest["metrics"]["final/env_steps"] > 0


def test_ctrl_c_of_the_driver_cancels_its_tasks_and_a_rerun_runs_each_stage_once(cluster, tmp_path):
    cluster.at_least(1)
    home = tmp_path / "home"
    overrides = [*TASK_RUN, "train.epochs=6"]
    driver = Driver(home, cluster.address, *overrides)
    _wait_for(
        lambda: any((home / "stages").glob(f"*.partial/checkpoint/{CHECKPOINT_FILE}")),
        300,
        "the first checkpoint in the driver's home",
        driver,
    )
    driver.process.send_signal(signal.SIGINT)
    code, out = driver.wait(300)
    assert code == 130, out
    assert "resumes from its last checkpoint" in out, out
    code, out = Driver(home, cluster.address, *overrides).wait(600)
    assert code == 0, out
    assert "resuming from checkpoint" in out
    ((identity, _),) = _finished(home).items()
    assert len(_stage_runs(home, identity)) == 1
    assert _duplicate_points(home) == []


def test_a_worker_whose_environment_differs_is_refused_before_it_trains(
    cluster, tmp_path, capsys, monkeypatch
):
    """The driver says it has torch 0.0.0: the worker's real torch differs, and the stage is
    refused in one line naming both."""
    import torch

    from workbench.pipeline import ray_executor

    cluster.at_least(1)
    real = ray_executor.environment()
    monkeypatch.setattr(ray_executor, "environment", lambda: {**real, "torch": "0.0.0"})
    args = ["--home", str(tmp_path / "h"), "run-pipeline", "smoke", *TASK_RUN]
    code, _, err = run_cli([*args, "--ray", cluster.address], capsys)
    assert code == 1
    line = next(line for line in err.splitlines() if "the driver has" in line)
    assert f"has torch {torch.__version__}; the driver has torch 0.0.0" in line, err
    assert not any(p.name.endswith(".partial") for p in (tmp_path / "h" / "stages").iterdir())


def test_a_driver_without_the_clusters_token_is_refused_in_one_line(cluster, tmp_path):
    """Another token than the cluster's: the driver stops at ``--ray``, as bad input, with one
    line that says where the token goes, and the home holds no stage."""
    other = tmp_path / "other_token"
    other.write_text("0" * 64)
    home = tmp_path / "h"
    command = [sys.executable, "-m", "workbench", "--home", str(home), "run-pipeline", "smoke"]
    done = subprocess.run(
        [*command, *TASK_RUN, "--ray", cluster.address],
        capture_output=True,
        text=True,
        timeout=300,
        env={**cluster.env, "RAY_AUTH_TOKEN_PATH": str(other)},
    )
    assert done.returncode == 2, done.stderr  # bad input (Ray's own client logs a line first)
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith(f"workbench: error: --ray {cluster.address}: the cluster there "
                           "refused this driver's token"), done.stderr  # fmt: skip
    assert not (home / "stages").exists() or not any((home / "stages").iterdir())


def test_stopping_a_local_cluster_leaves_the_other_clusters_of_the_machine_running(cluster):
    """``bench cluster`` and these tests stop their own cluster's processes: a user's
    cluster on the same machine (here the module's) goes on serving."""
    with tempfile.TemporaryDirectory(prefix="ray-", dir="/tmp") as short:
        other = LocalCluster(Path(short))
        try:
            other.add_node()
        finally:
            other.stop()
        left = subprocess.run(["pgrep", "-f", short], capture_output=True, text=True)
    assert left.stdout == ""
    status = subprocess.run(
        [cluster.ray, "status", f"--address={cluster.address}"],
        capture_output=True,
        text=True,
        env=cluster.env,
    )
    assert status.returncode == 0, status.stderr
