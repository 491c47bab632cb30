"""What the Ray executor costs and what it buys: one profile on a local cluster of N one-CPU
nodes against ``--jobs N`` on the same machine, in one run (the overhead), and the paper grid's
makespan on N nodes of C cores projected from a run's cost and that overhead."""

from __future__ import annotations

import contextlib
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

RAY_PORTS = range(6380, 6480)
"""The head's port: outside Ray's worker ports (10002-19999)."""


def free_port(ports: range) -> int:
    """A TCP port of ``ports`` that no process holds on any address (a bind to it succeeds:
    a raylet may listen on the machine's own address rather than 127.0.0.1)."""
    for port in ports:
        with socket.socket() as probe:
            try:
                probe.bind(("", port))
            except OSError:
                continue
            return port
    raise RuntimeError(f"no free port in {ports.start}-{ports.stop - 1}")


class LocalCluster:
    """A Ray cluster of processes on 127.0.0.1, started and stopped with ``ray start``: a
    head without CPUs (the driver's queue lives there) and worker nodes of one CPU each.
    Its own token authenticates every node and driver (Ray 2.61 refuses a local cluster without
    one); a driver joins with ``auth_env`` in its environment."""

    def __init__(self, temp_dir: Path) -> None:
        self.temp_dir = temp_dir.resolve()
        self.ray = str(Path(sys.executable).parent / "ray")
        self.temp_dir.mkdir(parents=True, exist_ok=True)
        token = self.temp_dir / "auth_token"
        token.write_text(secrets.token_hex(32))  # as `ray get-auth-token --generate` makes one
        token.chmod(0o600)
        self.auth_env = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token)}
        self.env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", **self.auth_env}
        self.port = free_port(RAY_PORTS)
        head = ["--head", "--node-ip-address=127.0.0.1", f"--port={self.port}", "--num-cpus=0"]
        self._ray("start", *head, "--include-dashboard=false", f"--temp-dir={self.temp_dir}")
        self.address = f"127.0.0.1:{self.port}"
        self.nodes: list[int] = []
        """The node manager ports of the worker nodes alive (what names each one's raylet)."""

    def _ray(self, *args: str) -> None:
        done = subprocess.run(
            [self.ray, *args], env=self.env, capture_output=True, text=True, timeout=120
        )
        if done.returncode != 0:
            said = (done.stderr.strip() or done.stdout.strip()).splitlines()[-3:]
            raise RuntimeError(f"ray {' '.join(args)} failed: {' / '.join(said)}")

    def add_node(self) -> int:
        """A worker node of one CPU; returns its node manager's port."""
        port = free_port(range(7000 + 10 * len(self.nodes), 7100))
        node = ["--node-ip-address=127.0.0.1", "--num-cpus=1", f"--node-manager-port={port}"]
        self._ray("start", f"--address={self.address}", *node)
        self.nodes.append(port)
        return port

    def at_least(self, count: int) -> None:
        while len(self.nodes) < count:
            self.add_node()

    def kill_node(self, port: int) -> None:
        """The node lost as a machine is: its raylet and its workers killed at once."""
        subprocess.run(["pkill", "-9", "-f", f"node_manager_port={port}"], check=False)
        self.nodes.remove(port)

    def stop(self) -> None:
        """This cluster's processes ended, and no other's: ``ray stop`` would end every Ray
        process of the machine, a user's own cluster too. Its daemons name its temp dir on
        their command lines; its workers and agents are their children."""
        daemons = [pid for pid, line in _command_lines().items() if str(self.temp_dir) in line]
        ended = _with_descendants(daemons)
        _signal(ended, signal.SIGTERM)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(_alive(pid) for pid in ended):
            time.sleep(0.2)
        _signal([pid for pid in ended if _alive(pid)], signal.SIGKILL)


def _command_lines() -> dict[int, str]:
    lines = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                lines[int(entry.name)] = (
                    (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                )
    return lines


def _parent(pid: int) -> int | None:
    try:
        stat = (Path("/proc") / str(pid) / "stat").read_text()
    except OSError:
        return None
    return int(stat.rpartition(")")[2].split()[1])  # the field after the state


def _with_descendants(roots: list[int]) -> list[int]:
    parents = {pid: _parent(pid) for pid in _command_lines()}
    found, frontier = set(roots), list(roots)
    while frontier:
        parent = frontier.pop()
        children = [pid for pid, of in parents.items() if of == parent and pid not in found]
        found.update(children)
        frontier.extend(children)
    return sorted(found)


def _alive(pid: int) -> bool:
    state = Path("/proc") / str(pid) / "stat"
    with contextlib.suppress(OSError):
        return state.read_text().rpartition(")")[2].split()[0] != "Z"
    return False


def _signal(pids: list[int], signum: signal.Signals) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signum)


def _timed_pipeline(
    home: Path, profile: str, overrides: list[str], extra: list[str], env: dict[str, str]
) -> float:
    command = [sys.executable, "-m", "workbench", "--home", str(home), "run-pipeline"]
    started = time.perf_counter()
    done = subprocess.run(
        [*command, profile, *overrides, *extra],
        capture_output=True,
        text=True,
        timeout=7200,
        env=env,
    )
    if done.returncode != 0:
        raise RuntimeError(f"run-pipeline {profile} {' '.join(extra)} failed: {done.stderr[-500:]}")
    return time.perf_counter() - started


def bench_cluster(profile: str, overrides: list[str], nodes: int) -> dict[str, Any]:
    """``profile`` in two fresh homes: ``--jobs nodes`` and ``--ray`` on a local cluster of
    ``nodes`` one-CPU nodes; wall-clock seconds of each and their ratio."""
    with tempfile.TemporaryDirectory(prefix="workbench-bench-cluster-") as scratch:
        root = Path(scratch)
        jobs = _timed_pipeline(
            root / "jobs", profile, overrides, ["--jobs", str(nodes)], dict(os.environ)
        )
        cluster = LocalCluster(root / "ray")
        try:
            cluster.at_least(nodes)
            on_ray = _timed_pipeline(
                root / "ray-home", profile, overrides, ["--ray", cluster.address], cluster.env
            )
        finally:
            cluster.stop()
        steps = cluster_steps(root / "ray-home")
    return {
        "profile": profile,
        "overrides": overrides,
        "nodes": nodes,
        "jobs_s": jobs,
        "ray_s": on_ray,
        "ratio": on_ray / jobs,
        "cluster_steps_s": steps,
    }


def cluster_steps(home: Path) -> dict[str, float]:
    """Seconds a stage spent, on average, in each step the cluster adds around it: the
    ``cluster/STEP_s`` metrics of the home's last pipeline run, over its ``cluster/stages``."""
    from mlflow import MlflowClient

    from workbench.home import Home
    from workbench.pipeline.runner import per_stage_cluster_seconds
    from workbench.tracking import KIND_TAG, PIPELINE_KIND

    client = MlflowClient(Home(home).tracking_uri)
    experiments = [experiment.experiment_id for experiment in client.search_experiments()]
    (run,) = client.search_runs(
        experiments,
        f"tags.`{KIND_TAG}` = '{PIPELINE_KIND}'",
        order_by=["attributes.start_time DESC"],
        max_results=1,
    )
    return per_stage_cluster_seconds(run.data.metrics)


def projected_makespan(
    runs: int, run_s: float, overhead_s: float, nodes: int, cores: int
) -> dict[str, float]:
    """A grid of ``runs`` equal runs on ``nodes`` x ``cores`` slots, each run ``run_s``
    seconds plus ``overhead_s`` of the executor's: waves of runs one after another, against
    the ideal (the same waves without the overhead)."""
    slots = nodes * cores
    waves = math.ceil(runs / slots)
    ideal = waves * run_s
    makespan = waves * (run_s + overhead_s)
    return {
        "nodes": nodes,
        "slots": slots,
        "waves": waves,
        "ideal_s": ideal,
        "makespan_s": makespan,
    }
