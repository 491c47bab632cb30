"""A look-ahead search tree as 3D points and segments, and drawn in viser.

Every node is drawn twice, at its predicted gripper position (spheres) and at its predicted
object position (cubes): a transit edge moves only the gripper, a transfer edge both. Edges are
coloured by the skill of their child, pruned nodes and edges are dimmed, node size grows with
the success probability u, and the chosen path is drawn over the tree, thicker and gold. The
root is the real state the search started from. A pruned node has no predicted state (T is not
asked about it): it is drawn where its skill was sent, the sub-goal in place of its parent's
gripper (transit) or object and gripper (grasp, transfer).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from workbench.envs.robot import ObservationLayout
from workbench.search.tree import SearchTree

SKILL_COLORS = {"transit": (0, 80, 220), "grasp": (230, 110, 0), "transfer": (0, 140, 40)}
OTHER_SKILL = (120, 120, 120)
NODE_COLOR = (70, 80, 100)
ROOT_COLOR = (30, 30, 30)
PATH_COLOR = (255, 190, 0)
DIM = 0.3  # a pruned node or edge keeps this much of its colour (the rest is white)
NODE_SIZE = (0.005, 0.013)  # radius at u = 0 and u = 1
EDGE_THICKNESS, PATH_THICKNESS = 0.004, 0.008


def _dimmed(color: np.ndarray) -> np.ndarray:
    return np.round(255 - DIM * (255 - color.astype(float))).astype(np.uint8)


@dataclass(frozen=True)
class TreeView:
    """Arrays to draw one tree: per node (``N``) positions, colour, size and opacity; per edge
    (``E = N - 1``, child ``i + 1`` of ``parent[i + 1]``) segment colours; the chosen path as
    node ids from the root to its leaf."""

    gripper: np.ndarray  # [N, 3]
    object: np.ndarray  # [N, 3]
    edges: np.ndarray  # [E, 2] (parent, child)
    node_colors: np.ndarray  # [N, 3] uint8
    node_sizes: np.ndarray  # [N]
    node_opacities: np.ndarray  # [N]
    edge_colors: np.ndarray  # [E, 2, 3] uint8
    path: np.ndarray  # node ids, root first; just the root when no path was chosen

    def segments(self, points: np.ndarray) -> np.ndarray:
        """``[E, 2, 3]`` edge segments between ``points`` (``gripper`` or ``object``)."""
        return points[self.edges]

    def path_segments(self, points: np.ndarray) -> np.ndarray:
        return np.stack([points[self.path[:-1]], points[self.path[1:]]], axis=1)

    @property
    def on_path(self) -> np.ndarray:
        marked = np.zeros(len(self.gripper), bool)
        marked[self.path] = True
        return marked


def drawn_states(tree: SearchTree) -> np.ndarray:
    """Each node's state as drawn: predicted, or for a node without one (pruned) its parent's
    with the sub-goal where the skill would have put it."""
    state = np.array(tree.state, dtype=np.float32)
    missing = np.flatnonzero(np.isnan(state).any(axis=1))  # pruned: their parents are kept
    state[missing] = state[tree.parent[missing]]
    state[missing, ObservationLayout.GRIP_POS] = tree.subgoal[missing]
    carries = [tree.skill_names[tree.skill[node]] != "transit" for node in missing]
    state[missing[carries], ObservationLayout.OBJECT_POS] = tree.subgoal[missing[carries]]
    return state


def tree_view(tree: SearchTree) -> TreeView:
    state = drawn_states(tree)
    edges = tree.edges()
    children = edges[:, 1]
    skill_colors = np.array(
        [SKILL_COLORS.get(tree.skill_names[s], OTHER_SKILL) for s in tree.skill[children]],
        dtype=np.uint8,
    ).reshape(-1, 3)
    pruned = np.asarray(tree.pruned, bool)
    skill_colors[pruned[children]] = _dimmed(skill_colors[pruned[children]])
    path = np.concatenate([[0], np.asarray(tree.path, dtype=int)]).astype(int)
    node_colors = np.tile(np.array(NODE_COLOR, np.uint8), (len(tree), 1))
    node_colors[pruned] = _dimmed(node_colors[pruned])
    node_colors[path] = PATH_COLOR
    node_colors[0] = ROOT_COLOR
    u = np.clip(np.asarray(tree.success_prob, dtype=float), 0.0, 1.0)
    return TreeView(
        gripper=state[:, ObservationLayout.GRIP_POS],
        object=state[:, ObservationLayout.OBJECT_POS],
        edges=edges,
        node_colors=node_colors,
        node_sizes=NODE_SIZE[0] + (NODE_SIZE[1] - NODE_SIZE[0]) * u,
        node_opacities=np.where(pruned, 0.35, 1.0),
        edge_colors=np.repeat(skill_colors[:, None, :], 2, axis=1),
        path=path,
    )


def describe_node(tree: SearchTree, node: int) -> str:
    """Markdown: the node's skill, sub-goal, u, Q, value and utility."""
    if node == 0:
        return "**root**: the real state the search started from"
    subgoal = ", ".join(f"{v:.3f}" for v in tree.subgoal[node])
    utility = tree.utility[node]
    lines = [
        f"**node {node}** (depth {tree.depth[node]}, parent {tree.parent[node]})",
        f"- skill: **{tree.skill_names[tree.skill[node]]}**",
        f"- sub-goal: ({subgoal})",
        f"- u (success probability): {tree.success_prob[node]:.3f}",
        f"- Q: {tree.q[node]:.3f}, value: {tree.value[node]:.3f}"
        if not tree.pruned[node]
        else "- pruned by u: T and Q not evaluated (drawn at its sub-goal)",
        f"- utility: {'- (not a leaf)' if np.isnan(utility) else f'{utility:.3f}'}",
        f"- {'pruned' if tree.pruned[node] else 'expanded'}"
        f"{', on the chosen path' if node in tree.path else ''}",
    ]
    return "\n".join(lines)


def _sphere(rings: int = 8, segments: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A unit UV sphere (vertices, outward-facing triangles) for the batched node meshes."""
    theta = np.linspace(0.0, np.pi, rings + 1)[:, None]
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)[None, :]
    vertices = np.stack(
        np.broadcast_arrays(
            np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)
        ),
        axis=-1,
    ).reshape(-1, 3)
    ring, segment = np.meshgrid(np.arange(rings), np.arange(segments), indexing="ij")
    a = ring * segments + segment
    b = ring * segments + (segment + 1) % segments
    c, d = a + segments, b + segments
    faces = np.concatenate([np.stack([a, c, b], -1), np.stack([b, c, d], -1)]).reshape(-1, 3)
    return vertices.astype(np.float32), faces.astype(np.uint32)


CUBE_VERTICES = (
    np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float32) * 0.8
)  # a cube of "radius" ~ 1 so that sizes read alike
CUBE_FACES = np.array(
    [
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
    ],
    np.uint32,
)  # fmt: skip
SPHERE = _sphere()

NodeClick = Callable[[int], None]


class TreeDrawing:
    """One tree in the scene under ``name``: both node layers (clickable), their edges, the
    chosen path; hidden until shown. ``on_click`` gets the clicked node's id."""

    def __init__(
        self, scene: viser.SceneApi, name: str, view: TreeView, on_click: NodeClick
    ) -> None:
        self.name = name
        self.view = view
        self.root = scene.add_frame(name, show_axes=False, visible=False)
        self.layers: dict[str, viser.FrameHandle] = {}
        self.nodes: dict[str, viser.BatchedMeshHandle] = {}
        self.edges: dict[str, viser.LineSegmentsHandle] = {}
        count = len(view.gripper)
        identity = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (count, 1))
        for layer, points, (vertices, faces) in (
            ("gripper", view.gripper, SPHERE),
            ("object", view.object, (CUBE_VERTICES, CUBE_FACES)),
        ):
            self.layers[layer] = scene.add_frame(f"{name}/{layer}", show_axes=False)
            nodes = scene.add_batched_meshes_simple(
                f"{name}/{layer}/nodes",
                vertices=vertices,
                faces=faces,
                batched_wxyzs=identity,
                batched_positions=points,
                batched_scales=view.node_sizes.astype(np.float32),
                batched_colors=view.node_colors,
                batched_opacities=view.node_opacities.astype(np.float32),
                lod="off",
                cast_shadow=False,
            )
            nodes.on_click(lambda event: on_click(int(event.instance_index or 0)))
            self.nodes[layer] = nodes
            if len(view.edges):
                self.edges[layer] = scene.add_line_segments(
                    f"{name}/{layer}/edges",
                    points=view.segments(points),
                    colors=view.edge_colors,
                    thickness=EDGE_THICKNESS,
                )
            if len(view.path) > 1:
                scene.add_line_segments(
                    f"{name}/{layer}/path",
                    points=view.path_segments(points),
                    colors=PATH_COLOR,
                    thickness=PATH_THICKNESS,
                )

    def show(self, visible: bool) -> None:
        self.root.visible = visible

    def show_layer(self, layer: str, visible: bool) -> None:
        self.layers[layer].visible = visible
