"""The dashboard on a real recorded HERLASE run (one short Pick and Move run over the shipped
paper skill library): the replayed scene, the search-tree view, the outcome of the executed
skill, what the browser may name, and the whole app in headless Chromium."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pytest
import viser
from rich.console import Console

from dashboard.app import Dashboard
from dashboard.outcome import GRIP_SITE, OBJECT_SITE, executed_outcome
from dashboard.records import Rollout, RunCatalog, resolve_in_home
from dashboard.scene import SceneReplay, site_position, task_model, visible_geoms
from dashboard.tree_view import TreeDrawing, describe_node, tree_view
from tests.conftest import run_cli
from tests.dashboard_browser import headless_page, require_chromium
from workbench.cli import main
from workbench.config import load_config
from workbench.envs.robot import ObservationLayout
from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline import run_pipeline
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.tracking import Tracker

TASK = "workbench/PickAndMove-v0"
EXPERIMENT = "dashboard"
# the quick profile (whose skill stages the shipped library holds) cut to one run of two epochs
RUN = [
    f"experiment={EXPERIMENT}",
    f"tasks=[{TASK}]",
    "methods=[herlase]",
    "seeds=[0]",
    "timing=null",
    "train.epochs=2",
    "train.episodes_per_epoch=4",
    "train.cycles=4",
    "train.updates_per_cycle=10",
    "train.eval_episodes=4",
]


@pytest.fixture(scope="session")
def recorded(tmp_path_factory) -> tuple[Home, str]:
    """A home holding one short HERLASE run over the shipped paper library: (home, the run id
    holding its rollouts)."""
    home = Home.resolve(tmp_path_factory.mktemp("dashboard") / "home")
    import_bundle = ["--home", str(home.root), "skills", "import", "paper"]
    with pytest.raises(SystemExit) as exit_info:
        main(import_bundle)
    assert exit_info.value.code == 0
    config = load_config(PipelineConfig, "quick", RUN)
    result = run_pipeline(
        build_stages(config),
        home=home,
        experiment=config.experiment,
        config=config.model_dump(mode="json"),
        jobs=1,
        console=Console(quiet=True),
    )
    assert result.ok
    catalog = RunCatalog(home)
    runs = catalog.curves(config.experiment)
    (run_id,) = runs.loc[runs["method"] == "herlase-K1", "run_id"].unique()
    return home, run_id


@pytest.fixture(scope="session")
def train_rollout(recorded) -> Rollout:
    """The last epoch's training episode: it holds the search trees."""
    home, run_id = recorded
    catalog = RunCatalog(home)
    catalog.curves(EXPERIMENT)
    name = [n for n in catalog.rollouts(run_id) if n.endswith("_train.npz")][-1]
    return catalog.load(run_id, name)


@pytest.fixture
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def _planned_tree(rollout: Rollout) -> int:
    """The largest tree whose search chose a path."""
    chosen = [i for i, (_, tree) in enumerate(rollout.trees) if len(tree.path)]
    assert chosen, "the recorded episode planned no path"
    return max(chosen, key=lambda i: len(rollout.trees[i][1]))


@pytest.mark.slow
def test_scene_has_one_node_per_body_and_the_goal_at_the_recorded_poses(server, train_rollout):
    model = task_model(TASK)
    replay = SceneReplay(server.scene, model)
    poses = train_rollout.poses
    assert poses.shape == (train_rollout.steps + 1, model.nbody, 7)
    assert len(replay.bodies) == model.nbody
    for step in (0, train_rollout.steps):
        replay.show(poses[step], train_rollout.goal)
        # viser skips a change within np.allclose of the pose it holds (rtol 1e-5)
        positions, wxyzs = [b.position for b in replay.bodies], [b.wxyz for b in replay.bodies]
        np.testing.assert_allclose(positions, poses[step, :, :3], rtol=2e-5, atol=1e-7)
        np.testing.assert_allclose(wxyzs, poses[step, :, 3:], rtol=2e-5, atol=1e-7)
        np.testing.assert_allclose(replay.goal.position, train_rollout.goal)
    moved = np.abs(poses[0, :, :3] - poses[-1, :, :3]).max(axis=1) > 1e-3
    assert moved.any(), "the episode moved some body"

    # the real geometry: every visible geom under its body, the arm's meshes as meshes
    assert set(replay.geoms) == set(visible_geoms(model))
    for geom, handle in replay.geoms.items():
        assert handle.name.startswith(replay.bodies[model.geom_bodyid[geom]].name + "/")
    meshes = [g for g in replay.geoms if model.geom_type[g] == 7]
    assert len(meshes) > 10
    assert all(isinstance(replay.geoms[g], viser.MeshHandle) for g in meshes)
    for name in ("object0", "table0", "robot0:gripper_link"):
        assert any(model.geom_bodyid[g] == model.body(name).id for g in replay.geoms), name

    with pytest.raises(WorkbenchInputError, match="poses of 3 bodies"):
        replay.show(poses[0, :3], train_rollout.goal)


@pytest.mark.slow
def test_tree_view_has_a_point_per_node_a_segment_per_edge_and_marks_the_path(
    server, train_rollout
):
    step, tree = train_rollout.trees[_planned_tree(train_rollout)]
    view = tree_view(tree)
    count = len(tree)
    assert view.gripper.shape == view.object.shape == (count, 3)
    kept = ~tree.pruned
    np.testing.assert_allclose(view.gripper[kept], tree.state[kept, ObservationLayout.GRIP_POS])
    np.testing.assert_allclose(view.object[kept], tree.state[kept, ObservationLayout.OBJECT_POS])
    # a pruned node has no predicted state: it is drawn at its sub-goal
    assert np.isnan(tree.state[~kept]).all() and np.isfinite(view.gripper).all()
    np.testing.assert_allclose(view.gripper[~kept], tree.subgoal[~kept])
    segments = view.segments(view.gripper)
    assert segments.shape == (count - 1, 2, 3)
    for (parent, child), segment in zip(tree.edges(), segments, strict=True):
        np.testing.assert_allclose(segment, view.gripper[[parent, child]])
    assert set(np.flatnonzero(view.on_path)) == {0, *tree.path.tolist()}
    assert len(view.path_segments(view.object)) == len(tree.path)
    # u sets the size; pruned nodes are drawn fainter
    order = np.argsort(tree.success_prob[1:]) + 1
    assert np.all(np.diff(view.node_sizes[order]) >= 0)
    pruned = np.flatnonzero(tree.pruned)
    assert np.all(view.node_opacities[pruned] < view.node_opacities[0])

    # the root is the real state: the grip site of the recorded pose at the planning step
    model = task_model(TASK)
    np.testing.assert_allclose(
        view.gripper[0], site_position(model, train_rollout.poses[step], GRIP_SITE), atol=1e-4
    )

    clicked = []
    drawing = TreeDrawing(server.scene, "/tree", view, on_click=clicked.append)
    for layer in ("gripper", "object"):
        assert drawing.nodes[layer].batched_positions.shape == (count, 3)
        assert drawing.edges[layer].points.shape == (count - 1, 2, 3)
    leaf = int(tree.path[-1])
    text = describe_node(tree, leaf)
    assert tree.skill_names[tree.skill[leaf]] in text and "on the chosen path" in text
    assert f"{tree.success_prob[leaf]:.3f}" in text and f"{tree.q[leaf]:.3f}" in text


@pytest.mark.slow
def test_outcome_compares_the_prediction_with_where_the_skill_stopped(train_rollout):
    model = task_model(TASK)
    index = _planned_tree(train_rollout)
    start, tree = train_rollout.trees[index]
    outcome = executed_outcome(train_rollout, index, model)
    skill, _, predicted = tree.first_step
    assert outcome.skill == skill and outcome.start == start and outcome.end > start
    assert set(train_rollout.labels[start : outcome.end]) == {skill}
    stopped = train_rollout.poses[outcome.end]
    np.testing.assert_allclose(outcome.actual_object, site_position(model, stopped, OBJECT_SITE))
    np.testing.assert_allclose(outcome.predicted_gripper, predicted[:3])
    expected = np.linalg.norm(predicted[3:6] - outcome.actual_object)
    assert outcome.object_error == pytest.approx(expected)


@pytest.mark.slow
def test_paths_and_runs_the_browser_names_are_checked(recorded, tmp_path):
    home, run_id = recorded
    for outside in ("../elsewhere", "/etc/passwd", "stages/../../x"):
        with pytest.raises(WorkbenchInputError, match="outside the home"):
            resolve_in_home(home, outside)
    (home.root / "escape").symlink_to(tmp_path)
    with pytest.raises(WorkbenchInputError, match="outside the home"):
        resolve_in_home(home, "escape/file.npz")
    assert resolve_in_home(home, "stages/x").is_relative_to(home.root)

    catalog = RunCatalog(home)
    catalog.curves(EXPERIMENT)
    with pytest.raises(WorkbenchInputError, match="unknown run id"):
        catalog.rollouts("0123456789abcdef")
    for name in ("../../../../etc/passwd", "/etc/passwd", "epoch9999_train.npz"):
        with pytest.raises(WorkbenchInputError, match="has no rollout"):
            catalog.rollout_path(run_id, name)
    with pytest.raises(WorkbenchInputError, match="unknown experiment"):
        catalog.curves(f"../{EXPERIMENT}")
    path = catalog.rollout_path(run_id, catalog.rollouts(run_id)[0])
    assert path.is_file() and path.is_relative_to(home.root)


@pytest.mark.slow
def test_artifacts_kept_outside_the_home_are_downloaded_into_it(recorded, tmp_path):
    """As with a tracking server's artifact store: the file is fetched through MLflow into
    HOME/dashboard/<run id>/, never read where the store keeps it."""
    home, run_id = recorded

    class ElsewhereTracker(Tracker):
        def artifact_uri(self, run_id: str) -> str:
            return (tmp_path / "store" / run_id).as_uri()

    catalog = RunCatalog(home, ElsewhereTracker(home.tracking_uri))
    catalog.curves(EXPERIMENT)
    name = catalog.rollouts(run_id)[0]
    path = catalog.rollout_path(run_id, name)
    assert path == home.root / "dashboard" / run_id / name
    assert catalog.load(run_id, name).steps > 0


@pytest.mark.slow
def test_dashboard_selects_from_mlflow_replays_and_refuses_bad_input(recorded):
    home, run_id = recorded
    dashboard = Dashboard(home, port=0)
    try:
        assert dashboard.experiment.options == (EXPERIMENT,)
        assert dashboard.task.value == TASK and dashboard.method.value == "herlase-K1"
        assert dashboard.run_id.options == (run_id,)
        assert dashboard.epoch.options == ("1", "2")
        dashboard.epoch.value = "2"
        loaded = dashboard.loaded
        assert loaded.run.run_id == run_id and loaded.name == "epoch0002_train.npz"
        assert len(loaded.trees) == len(loaded.rollout.trees) > 0
        assert dashboard.step.max == loaded.rollout.steps

        index = _planned_tree(loaded.rollout)
        planned = loaded.rollout.trees[index][0]
        dashboard.step.value = 0
        dashboard._jump_plan(1)
        assert dashboard.step.value == min(s for s, _ in loaded.rollout.trees if s > 0)
        dashboard.step.value = planned
        assert [t.root.visible for t in loaded.trees] == [
            i == index for i in range(len(loaded.trees))
        ]
        assert f"plan at step {planned}" in dashboard.tree_info.content
        assert f"executed: {loaded.outcomes[index].skill}" in dashboard.outcome_info.content
        assert f"acting: **{loaded.rollout.labels[planned]}**" in dashboard.step_info.content
        dashboard._clicked(index, int(loaded.rollout.trees[index][1].path[0]))
        assert "on the chosen path" in dashboard.node_info.content
        dashboard._move(1)
        assert dashboard.step.value == planned + 1
        dashboard._move(-1)
        assert dashboard.step.value == planned

        dashboard.speed.value = 30
        dashboard._toggle_play()
        assert dashboard.play.label == "Pause"
        _wait_for(lambda: dashboard.step.value > planned, "playback to advance")
        dashboard._toggle_play()
        assert dashboard.play.label == "Play"
        dashboard.step.value = loaded.rollout.steps  # the last pose: the episode's end
        assert "episode over" in dashboard.step_info.content

        with pytest.raises(WorkbenchInputError, match="unknown run id"):
            dashboard.open("not-a-run", "epoch0000_train.npz")
        with pytest.raises(WorkbenchInputError, match="has no rollout"):
            dashboard.open(run_id, "../../mlflow.db")
        # values the GUI never offered, as a crafted message would set them
        for dropdown, value in (
            (dashboard.run_id, "0123456789abcdef"),
            (dashboard.seed, "7"),
            (dashboard.epoch, "../../mlflow.db"),
            (dashboard.experiment, "Default"),
        ):
            offered, shown = dropdown.value, dashboard.loaded
            dropdown.value = value
            assert dashboard.status.content == (
                f"**refused:** '{value}' is not one of the {dropdown.label} choices"
            )
            assert dashboard.loaded is shown, "nothing else was loaded"
            dropdown.value = offered
    finally:
        dashboard.stop()


def _wait_for(condition: Callable[[], object], what: str, timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.services
def test_dashboard_in_headless_chromium(recorded, tmp_path):
    require_chromium()
    home, run_id = recorded
    dashboard = Dashboard(home, port=0)
    try:
        dashboard.epoch.value = "2"
        loaded = dashboard.loaded
        index = _planned_tree(loaded.rollout)
        dashboard.step.value = loaded.rollout.trees[index][0]
        with headless_page(dashboard.url, tmp_path / "chromium") as page:
            _wait_for(dashboard.server.get_clients, "the browser to connect")
            (client,) = dashboard.server.get_clients().values()
            # the browser renders the scene it was sent (viser's render request)
            render = client.get_render(240, 320, timeout=60)
            assert render.shape == (240, 320, 3) and render.std() > 10

            def text() -> str:
                reply = page.call("Runtime.evaluate", expression="document.body.innerText")
                return reply["result"]["value"]

            _wait_for(lambda: "plan at step" in text(), "the GUI")
            shown = text()
            assert run_id in shown and dashboard.step_info.content.split("**")[1] in shown
            shot = page.screenshot(tmp_path / "dashboard.png")
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 50_000
        assert len(loaded.replay.bodies) == loaded.model.nbody
        assert loaded.trees[index].root.visible
        assert [t.root.visible for t in loaded.trees].count(True) == 1
    finally:
        dashboard.stop()


@pytest.mark.slow
def test_the_command_listens_on_localhost_unless_told(recorded, monkeypatch, capsys):
    home, _ = recorded
    calls = []
    monkeypatch.setattr("dashboard.app.serve", lambda *args: calls.append(args))
    assert run_cli(["--home", str(home.root), "dashboard"], capsys)[0] == 0
    assert run_cli(["--home", str(home.root), "dashboard", "--host", "0.0.0.0"], capsys)[0] == 0
    assert calls == [(home, "127.0.0.1", 8080), (home, "0.0.0.0", 8080)]
    dashboard = Dashboard(home, port=0)
    try:
        assert dashboard.server.get_host() == "127.0.0.1"
    finally:
        dashboard.stop()


@pytest.mark.slow
def test_only_pages_of_its_own_address_reach_the_server(recorded, capsys):
    """A websocket from another site's page (its Origin) is refused, as is any request under
    a name that is not this server's (DNS rebinding); the dashboard's own page connects."""
    import http.client

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    home, _ = recorded
    dashboard = Dashboard(home, port=0)
    port = dashboard.server.get_port()
    own = f"127.0.0.1:{port}"

    def page(*hosts: str) -> int:
        connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        connection.putrequest("GET", "/", skip_host=True)
        for host in hosts:
            connection.putheader("Host", host)
        connection.endheaders()
        return connection.getresponse().status

    try:
        assert page(own) == 200 and page(f"localhost:{port}") == 200
        assert page(f"rebound.example.com:{port}") == 403
        assert page(own, f"rebound.example.com:{port}") == 403  # which one counts is unknown
        assert page(own, own) == 403
        with connect(f"ws://{own}", origin=f"http://{own}", open_timeout=10):
            pass
        for origin in ("http://evil.example.com", f"http://evil.example.com:{port}", "null"):
            with pytest.raises(InvalidStatus, match="403"):
                connect(f"ws://{own}", origin=origin, open_timeout=10)
    finally:
        dashboard.stop()
    code, _, err = run_cli(["--home", str(home.root), "dashboard", "--host", ""], capsys)
    assert code == 2 and "every interface" in err


def test_a_header_given_twice_is_refused_not_a_server_error():
    """Two Hosts, or a websocket upgrade with two Origins: 403, never viser's 500."""
    from websockets import Headers
    from websockets.http11 import Request

    from dashboard.guard import refusal

    own = "127.0.0.1:8080"
    assert refusal(Request("/", Headers([("Host", own)]))) is None
    assert "is not this server's" in refusal(Request("/", Headers([("Host", own)] * 2)))
    upgrade = [("Host", own), ("Upgrade", "websocket")]
    origins = [("Origin", f"http://{own}")] * 2
    assert refusal(Request("/", Headers([*upgrade, origins[0]]))) is None
    assert refusal(Request("/", Headers([*upgrade, *origins]))) == "more than one Origin header"


def test_rollout_files_are_found_by_epoch_counted_from_1_in_runs_old_and_new():
    """Runs name epoch N's files epochNNNN; those made before 2026-12-22 named epoch 1's
    epoch0000: both are offered as epochs 1, 2, ..."""
    from workbench.rl.rollouts import rollout_epochs, rollout_name

    new = [rollout_name(epoch, kind) for epoch in (1, 3) for kind in ("train", "test")]
    old = ["epoch0000_train.npz", "epoch0002_test.npz", "epoch0002_train.npz", "notes.txt"]
    assert new[0] == "epoch0001_train.npz"
    assert rollout_epochs(new) == {1: 1, 3: 3}
    assert rollout_epochs(old) == {1: 0, 3: 2}
    assert rollout_epochs([]) == {}
