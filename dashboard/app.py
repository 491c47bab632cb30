"""The dashboard's viser server: run browser, replay, search trees, success curves.

One GUI shared by every connected browser (a local tool for one person). GUI callbacks run on
viser's thread pool and the playback loop on its own thread; one lock orders them.
"""

from __future__ import annotations

import functools
import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import pandas as pd
import viser

from dashboard.curves import success_chart
from dashboard.guard import guarded
from dashboard.outcome import Outcome, executed_outcome
from dashboard.records import Rollout, RunCatalog, TaskRun
from dashboard.scene import SceneReplay, task_model
from dashboard.tree_view import TreeDrawing, describe_node, tree_view
from workbench.errors import WorkbenchInputError
from workbench.home import Home

NONE = "(none)"
KINDS = {"train (exploration, search trees)": "train", "test (greedy policy)": "test"}
OUTCOME_COLOR = (220, 0, 220)
# the table, the arm and the search tree, from the side, 1.5 m off
CAMERA = {"position": (2.3, 0.0, 1.35), "look_at": (1.3, 0.75, 0.45)}
PANEL_WIDTH = 380
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


@dataclass
class _Loaded:
    """The rollout on screen and what was built for it."""

    run: TaskRun
    name: str
    rollout: Rollout
    model: mujoco.MjModel
    replay: SceneReplay
    trees: list[TreeDrawing]
    outcomes: list[Outcome | None]


class Dashboard:
    """The server and its GUI; ``loaded`` is the rollout on screen (None before one is)."""

    def __init__(self, home: Home, host: str = "127.0.0.1", port: int = 8080) -> None:
        self.catalog = RunCatalog(home)
        with guarded():  # Host and Origin checked before viser answers (dashboard/guard.py)
            self.server = viser.ViserServer(host=host, port=port, label="workbench", verbose=False)
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = CAMERA["position"]
        self.server.initial_camera.look_at = CAMERA["look_at"]
        self.loaded: _Loaded | None = None
        self.curves = pd.DataFrame()
        self.playing = False
        self._lock = threading.RLock()
        self._syncing = False
        self._models: dict[str, mujoco.MjModel] = {}
        self._chart: viser.GuiUplotHandle | viser.GuiMarkdownHandle | None = None
        self._build_gui()
        self._stop = threading.Event()
        self._player = threading.Thread(target=self._play_loop, daemon=True)
        self._player.start()
        self._sync("refresh")

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def stop(self) -> None:
        self._stop.set()
        self._player.join(timeout=5)
        self.server.stop()

    # -- GUI -------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Runs"):
            self.experiment = gui.add_dropdown("experiment", (NONE,))
            self.task = gui.add_dropdown("task", (NONE,))
            self.method = gui.add_dropdown("method", (NONE,))
            self.seed = gui.add_dropdown("seed", (NONE,))
            self.run_id = gui.add_dropdown(
                "run", (NONE,), hint="MLflow run id; several where configs share a method label"
            )
            self.epoch = gui.add_dropdown("epoch", (NONE,))
            self.kind = gui.add_dropdown("rollout", tuple(KINDS))
            refresh = gui.add_button("Refresh from MLflow")
            self.status = gui.add_markdown("")
        levels = ("experiment", "task", "method", "seed", "run", "epoch", "epoch")
        self._dropdowns = (
            self.experiment, self.task, self.method, self.seed, self.run_id, self.epoch, self.kind
        )  # fmt: skip
        for level, dropdown in zip(levels, self._dropdowns, strict=True):
            dropdown.on_update(functools.partial(self._on_dropdown, level))
        refresh.on_click(lambda _: self._sync("refresh"))

        with gui.add_folder("Replay"):
            self.step = gui.add_slider("step", min=0, max=1, step=1, initial_value=0)
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            back = gui.add_button("Step back", icon=viser.Icon.CHEVRON_LEFT)
            forward = gui.add_button("Step forward", icon=viser.Icon.CHEVRON_RIGHT)
            self.speed = gui.add_slider("steps / s", min=1, max=30, step=1, initial_value=5)
            previous_plan = gui.add_button("Previous plan", icon=viser.Icon.PLAYER_SKIP_BACK)
            next_plan = gui.add_button("Next plan", icon=viser.Icon.PLAYER_SKIP_FORWARD)
            self.step_info = gui.add_markdown("")
        self.step.on_update(lambda _: self._show_step(int(self.step.value)))
        self.play.on_click(lambda _: self._toggle_play())
        back.on_click(lambda _: self._move(-1))
        forward.on_click(lambda _: self._move(1))
        previous_plan.on_click(lambda _: self._jump_plan(-1))
        next_plan.on_click(lambda _: self._jump_plan(1))

        tree_panel = gui.add_panel()
        tree_panel.dock_left()
        tree_panel.set_width(PANEL_WIDTH)
        with tree_panel.add_tab("Search tree", icon=viser.Icon.BINARY_TREE):
            self.show_gripper = gui.add_checkbox("nodes at predicted gripper", True)
            self.show_object = gui.add_checkbox("nodes at predicted object", True)
            self.tree_info = gui.add_markdown("")
            self.node_info = gui.add_markdown("click a node for its skill, sub-goal, u, Q")
            self.outcome_info = gui.add_markdown("")
        for box in (self.show_gripper, self.show_object):
            box.on_update(lambda _: self._show_step(int(self.step.value)))

        curves_panel = gui.add_panel()
        curves_panel.dock_below(tree_panel)
        self.curves_tab = curves_panel.add_tab("Success curves", icon=viser.Icon.CHART_LINE)

    def _set_step(self, step: int) -> None:
        """Move the step slider (its callback shows that step)."""
        self.step.value = step  # type: ignore[misc]  # viser's setter is apart from its getter

    def _on_dropdown(self, level: str, _event: object) -> None:
        self._sync(level)

    # -- selection -------------------------------------------------------------------------
    def _sync(self, level: str) -> None:
        """Re-derive the choices below ``level`` from MLflow, then load the chosen rollout.
        Assigning options fires the dropdowns' callbacks; ``_syncing`` makes those no-ops."""
        with self._lock:
            if self._syncing:
                return
            self._syncing = True
            try:
                self.status.content = self._cascade(level)
            except WorkbenchInputError as error:
                self.status.content = f"**refused:** {error}"
            finally:
                self._syncing = False

    def _cascade(self, level: str) -> str:
        """Returns what the status line should say."""
        levels = ("refresh", "experiment", "task", "method", "seed", "run", "epoch")
        below = levels[levels.index(level) :]
        for dropdown in self._dropdowns:
            # the browser may send any value; only what was offered is taken
            if dropdown.value not in dropdown.options:
                raise WorkbenchInputError(
                    f"'{dropdown.value}' is not one of the {dropdown.label} choices"
                )
        if "refresh" in below:
            _set_options(self.experiment, self.catalog.experiments())
        if "experiment" in below:
            experiment = self.experiment.value
            self.curves = pd.DataFrame() if experiment == NONE else self.catalog.curves(experiment)
            _set_options(self.task, self._column("task"))
        if "task" in below:
            _set_options(self.method, self._column("method", task=self.task.value))
            self._show_curves()
        if "method" in below:
            seeds = self._column("seed", task=self.task.value, method=self.method.value)
            _set_options(self.seed, [str(s) for s in seeds])
        if "seed" in below:
            chosen = {"task": self.task.value, "method": self.method.value, "seed": self.seed.value}
            _set_options(self.run_id, self._column("run_id", **chosen))
        run = None if self.run_id.value == NONE else self.catalog.run(self.run_id.value)
        if "run" in below:
            epochs = self.catalog.epochs(run.run_id) if run else []
            _set_options(self.epoch, [str(e) for e in epochs])
        if run is None or self.epoch.value == NONE:
            return "no rollouts recorded here yet"
        name = self.catalog.epoch_rollout(run.run_id, int(self.epoch.value), KINDS[self.kind.value])
        self._load(run, name)
        return f"run `{run.run_id}`, {name}"

    def _column(self, column: str, **equal: str) -> list:
        rows = self.curves
        for key, value in equal.items():
            rows = rows[rows[key].astype(str) == value] if len(rows) else rows
        return sorted(rows[column].unique()) if len(rows) else []

    def _show_curves(self) -> None:
        if self._chart is not None:
            self._chart.remove()
        with self.curves_tab:
            if self.task.value == NONE:
                self._chart = self.server.gui.add_markdown("no finished task runs")
            else:
                self._chart = success_chart(self.server.gui, self.curves, self.task.value)

    # -- loading ---------------------------------------------------------------------------
    def open(self, run_id: str, name: str) -> None:
        """Show rollout ``name`` of run ``run_id`` (both checked against MLflow's lists)."""
        with self._lock:
            self._load(self.catalog.run(run_id), name)

    def _load(self, run: TaskRun, name: str) -> None:
        rollout = self.catalog.load(run.run_id, name)
        if rollout.poses is None:
            raise WorkbenchInputError(f"{name} of {run.task} holds no body poses to replay")
        if run.task not in self._models:
            self._models[run.task] = task_model(run.task)
        model = self._models[run.task]
        scene = self.server.scene
        if self.loaded is not None:
            for tree in self.loaded.trees:
                tree.root.remove()
        if self.loaded is None or self.loaded.model is not model:
            if self.loaded is not None:
                self.loaded.replay.frame.remove()
            replay = SceneReplay(scene, model)
        else:
            replay = self.loaded.replay
        outcomes = [executed_outcome(rollout, index, model) for index in range(len(rollout.trees))]
        trees = [self._draw_tree(index, rollout, outcomes[index]) for index in range(len(outcomes))]
        self.loaded = _Loaded(run, name, rollout, model, replay, trees, outcomes)
        self.node_info.content = "click a node for its skill, sub-goal, u, Q"
        self.step.max = rollout.steps
        if self.step.value == 0:
            self._show_step(0)
        else:
            self._set_step(0)  # its callback shows step 0

    def _draw_tree(self, index: int, rollout: Rollout, outcome: Outcome | None) -> TreeDrawing:
        """Tree ``index`` with its outcome: lines from the predicted gripper and object
        positions of the executed skill to the ones it reached."""
        _, tree = rollout.trees[index]
        drawing = TreeDrawing(
            self.server.scene,
            f"/trees/tree{index}",
            tree_view(tree),
            on_click=lambda node: self._clicked(index, node),
        )
        if outcome is not None:
            segments = np.array(
                [
                    [outcome.predicted_gripper, outcome.actual_gripper],
                    [outcome.predicted_object, outcome.actual_object],
                ]
            )
            self.server.scene.add_line_segments(
                f"{drawing.name}/outcome", segments, OUTCOME_COLOR, thickness=0.003
            )
        return drawing

    def _clicked(self, tree_index: int, node: int) -> None:
        with self._lock:
            if self.loaded is not None and tree_index < len(self.loaded.rollout.trees):
                tree = self.loaded.rollout.trees[tree_index][1]
                self.node_info.content = describe_node(tree, node)

    # -- playback --------------------------------------------------------------------------
    def _show_step(self, step: int) -> None:
        with self._lock:
            if self.loaded is None:
                return
            loaded, rollout = self.loaded, self.loaded.rollout
            step = min(max(step, 0), rollout.steps)
            current = self._tree_on_screen(step)
            assert rollout.poses is not None, "a loaded rollout has its poses"
            with self.server.atomic():
                loaded.replay.show(rollout.poses[step], rollout.goal)
                for index, drawing in enumerate(loaded.trees):
                    drawing.show(index == current)
                    drawing.show_layer("gripper", self.show_gripper.value)
                    drawing.show_layer("object", self.show_object.value)
            self.step_info.content = _step_text(rollout, step)
            self._describe_tree(current)

    def _tree_on_screen(self, step: int) -> int | None:
        """The tree planned at ``step``, or the one whose skill acts or just stopped (where
        prediction and outcome meet)."""
        assert self.loaded is not None
        index = self.loaded.rollout.tree_at(step)
        if index is None:
            return None
        planned, _ = self.loaded.rollout.trees[index]
        outcome = self.loaded.outcomes[index]
        return index if step == planned or (outcome and step <= outcome.end) else None

    def _describe_tree(self, index: int | None) -> None:
        assert self.loaded is not None
        if index is None:
            self.tree_info.content = "no search tree at this step"
            self.outcome_info.content = ""
            return
        planned, tree = self.loaded.rollout.trees[index]
        path = " → ".join(tree.skill_names[tree.skill[n]] for n in tree.path) or "none"
        self.tree_info.content = (
            f"**plan at step {planned}** ({index + 1} of {len(self.loaded.rollout.trees)}): "
            f"{len(tree) - 1} nodes, {int(tree.pruned.sum())} pruned; chosen path: {path}"
        )
        outcome = self.loaded.outcomes[index]
        self.outcome_info.content = (
            outcome.describe()
            if outcome
            else "every child of the root was pruned: the policy acts on"
        )

    def _move(self, delta: int) -> None:
        with self._lock:
            if self.loaded is not None:
                self._set_step(min(max(int(self.step.value) + delta, 0), int(self.step.max)))

    def _jump_plan(self, direction: int) -> None:
        with self._lock:
            if self.loaded is None:
                return
            steps = [step for step, _ in self.loaded.rollout.trees]
            now = int(self.step.value)
            later = [s for s in steps if s > now] if direction > 0 else []
            earlier = [s for s in steps if s < now] if direction < 0 else []
            if later or earlier:
                self._set_step(later[0] if later else earlier[-1])

    def _toggle_play(self) -> None:
        with self._lock:
            self.playing = not self.playing
            if self.playing and int(self.step.value) >= int(self.step.max):
                self._set_step(0)
            self.play.label = "Pause" if self.playing else "Play"
            self.play.icon = viser.Icon.PLAYER_PAUSE if self.playing else viser.Icon.PLAYER_PLAY

    def _play_loop(self) -> None:
        while not self._stop.wait(1.0 / float(self.speed.value)):
            with self._lock:
                if not self.playing or self.loaded is None:
                    continue
                if int(self.step.value) < int(self.step.max):
                    self._set_step(int(self.step.value) + 1)
                else:
                    self._toggle_play()


def _set_options(dropdown: viser.GuiDropdownHandle, options: list) -> None:
    dropdown.options = [str(option) for option in options] or [NONE]


def _step_text(rollout: Rollout, step: int) -> str:
    """Markdown for one step: who acts next, and the reward and success the step reached."""
    lines = [f"**step {step} of {rollout.steps}**"]
    if step < rollout.steps:
        lines.append(f"- acting: **{rollout.labels[step]}**")
    else:
        lines.append("- episode over")
    if step > 0:
        reward, success = rollout.reward[step - 1], rollout.success[step - 1]
        lines.append(f"- reward of step {step - 1}: {reward:.0f}, success: {success:.0f}")
    return "\n".join(lines)


def serve(home: Home, host: str = "127.0.0.1", port: int = 8080) -> None:
    """Run the dashboard until interrupted."""
    if not home.root.is_dir():
        raise WorkbenchInputError(f"no workbench home at {home.root}; run a pipeline first")
    dashboard = Dashboard(home, host, port)
    print(f"workbench dashboard on {dashboard.url} (home {home.root}); Ctrl-C stops it")
    if host not in LOCAL_HOSTS:
        where = "all interfaces" if host in ("0.0.0.0", "::") else host
        print(f"listening on {where}: whoever reaches this address sees the home's runs")
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        dashboard.stop()
