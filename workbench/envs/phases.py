"""How far an episode of a task got: reached the object, held it, lifted it, solved the task.

Read off the task observations of ``ObservationLayout`` alone, so that a policy's failures can
be placed (``workbench evaluate`` reports the fraction of episodes that got to each phase):
a policy that never reaches the object from the table fails at the approach, one that holds
it and never lifts it at the grasp.
"""

from __future__ import annotations

import numpy as np

from workbench.envs.robot import ObservationLayout

PHASES = ("reached", "held", "lifted", "solved_once", "solved")
HELD_OBJECT_DISTANCE = 0.04
"""In hand: the object's centre this close to the grip site (measured on in-hand starts:
0.3-3.4 cm, the block is held off-centre) ..."""
HELD_FINGERS = (0.015, 0.035)
"""... and both fingers closed on it, each this far open (5 cm is fully open, as around an
object not yet grasped, for the 2.5 cm half-width block)."""
LIFTED_HEIGHT = 0.03
"""The object this far above where it started: lifted."""
REACHED_DISTANCE = HELD_OBJECT_DISTANCE
"""The grip site this close to the object's centre: reached (as close as a held one may be)."""
APPROACH_STEPS = 10
"""The first steps of an episode, over which ``heading`` reads where the gripper goes."""


def held(observations: np.ndarray) -> np.ndarray:
    """Whether the object is between the closed fingers, per observation [..., 25]."""
    near = np.linalg.norm(observations[..., ObservationLayout.OBJECT_REL], axis=-1)
    fingers = observations[..., ObservationLayout.FINGERS]
    closed_on_it = ((fingers > HELD_FINGERS[0]) & (fingers < HELD_FINGERS[1])).all(-1)
    return (near < HELD_OBJECT_DISTANCE) & closed_on_it


def episode_phases(observations: np.ndarray, solved: np.ndarray) -> dict[str, np.ndarray]:
    """Per episode (``observations`` [episodes, steps + 1, 25], ``solved`` [episodes, steps]:
    the task's test after each step): whether it reached, held and lifted the object at some
    step, whether the test held at some step (``solved_once``: the paper's and its code's
    episode ends on success, so it counts as solved there) and whether it held at the last
    step (``solved``: the workbench's test, as the HER baselines score)."""
    solved = np.asarray(solved, bool)
    return {
        "reached": closest_approach(observations) < REACHED_DISTANCE,
        "held": np.asarray(held(observations).any(-1)),
        "lifted": lifted(observations),
        "solved_once": np.asarray(solved.any(-1)),
        "solved": solved[:, -1],
    }


def lifted(observations: np.ndarray) -> np.ndarray:
    """Whether the object rose ``LIFTED_HEIGHT`` above where it started, per episode."""
    height = observations[..., ObservationLayout.OBJECT_POS][..., 2]
    return height.max(-1) - height[:, 0] > LIFTED_HEIGHT


def closest_approach(observations: np.ndarray) -> np.ndarray:
    """The least distance between grip site and object over each episode [episodes]."""
    return np.linalg.norm(observations[..., ObservationLayout.OBJECT_REL], axis=-1).min(-1)


def distance_to_goal(observations: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The object's distance to the goal at each step [episodes, steps + 1] (``goals`` as
    ``observations``: the desired goal of each step). An episode that brings the object
    near the goal and still fails does so at the task's test beyond the distance (contact
    with B for stacking), one that never brings it near, in the carry."""
    return np.linalg.norm(observations[..., ObservationLayout.OBJECT_POS] - goals, axis=-1)


def height_above_goal(observations: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The object's height above the goal at each step [episodes, steps + 1] (below it < 0):
    where a near miss in the air lies."""
    return observations[..., ObservationLayout.OBJECT_POS][..., 2] - goals[..., 2]


def heading(observations: np.ndarray, goals: np.ndarray) -> dict[str, np.ndarray]:
    """Where the gripper goes over the first ``APPROACH_STEPS`` steps of each episode: the
    cosine between its displacement and the direction to the object (``to_object``), and to
    the task's goal (``to_goal``), from where it started [episodes each]. A policy that
    carries an empty hand to the goal heads to the goal; one that fetches the object first,
    to the object."""
    grip = observations[..., ObservationLayout.GRIP_POS]
    moved = grip[:, APPROACH_STEPS] - grip[:, 0]
    to_object = observations[:, 0, ObservationLayout.OBJECT_REL]
    to_goal = goals[:, 0] - grip[:, 0]
    return {"to_object": _cosine(moved, to_object), "to_goal": _cosine(moved, to_goal)}


def _cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)
    return (a * b).sum(-1) / np.maximum(norms, 1e-9)
