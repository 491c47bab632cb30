"""Numbers that reach the hardware: every numeric key of a profile has both bounds, a value
beyond either is refused in one line naming the key, and what fields multiply into (a
replay buffer, a look-ahead tree, as many at once as --jobs runs) is checked against the
machine's memory before any stage starts."""

from __future__ import annotations

import math
import types
import typing

import annotated_types
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from tests.conftest import run_cli
from workbench.config import load_config
from workbench.errors import WorkbenchInputError
from workbench.pipeline.profile import PipelineConfig

Bounds = tuple[float | None, bool, float | None, bool]
"""(lower, lower is strict, upper, upper is strict)."""


def _bounds(metadata: list) -> Bounds:
    flat = [m for item in metadata for m in (getattr(item, "metadata", None) or [item])]
    lower = upper = None
    lower_strict = upper_strict = False
    for m in flat:
        if isinstance(m, annotated_types.Ge):
            lower = m.ge
        elif isinstance(m, annotated_types.Gt):
            lower, lower_strict = m.gt, True
        elif isinstance(m, annotated_types.Le):
            upper = m.le
        elif isinstance(m, annotated_types.Lt):
            upper, upper_strict = m.lt, True
    return lower, lower_strict, upper, upper_strict


def numeric_keys(model: type[BaseModel], prefix: str = "") -> list[tuple[str, type, str, Bounds]]:
    """Every numeric key under ``model``: (dotted key, int or float, how an override sets it
    -- ``value``, ``list`` or ``dict`` --, its bounds)."""
    found: list[tuple[str, type, str, Bounds]] = []

    def visit(annotation, metadata, key, shape):
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            inner, *extra = typing.get_args(annotation)
            visit(inner, [*metadata, *extra], key, shape)
        elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
            if shape == "value":
                found.extend(numeric_keys(annotation, f"{key}."))
        elif origin in (typing.Union, types.UnionType):
            for arg in typing.get_args(annotation):
                if arg is not type(None):
                    visit(arg, metadata, key, shape)
        elif origin in (list, tuple):
            for arg in typing.get_args(annotation):
                visit(arg, [], key, "list")
        elif origin is dict:
            visit(typing.get_args(annotation)[1], [], key, "dict")
        elif annotation in (int, float):
            found.append((key, annotation, shape, _bounds(metadata)))

    for name, field in model.model_fields.items():
        visit(field.annotation, list(field.metadata), f"{prefix}{name}", "value")
    return found


KEYS = numeric_keys(PipelineConfig)


def test_the_walk_finds_the_keys_that_matter():
    keys = {key for key, *_ in KEYS}
    assert {
        "train.n_envs",
        "train.updates_per_cycle",
        "train.eval_episodes",
        "lookahead.search.branching_factor",
        "skills.collect.n_envs",
        "skills.models.successor_hidden",
    } <= keys
    assert len(keys) > 60


@pytest.mark.parametrize("key", sorted({key for key, *_ in KEYS}))
def test_every_numeric_key_has_an_upper_and_a_lower_bound(key):
    bounds = next(b for k, _, _, b in KEYS if k == key)
    assert bounds[0] is not None, f"{key} has no lower bound"
    assert bounds[2] is not None, f"{key} has no upper bound: give its Field an le= or lt="


def _beyond(kind: type, bounds: Bounds) -> st.SearchStrategy:
    """Values just beyond and far beyond either bound."""
    lower, lower_strict, upper, upper_strict = bounds
    if kind is int:
        above = st.integers(min_value=int(upper) + (0 if upper_strict else 1))
        below = st.integers(max_value=math.ceil(lower) - (0 if lower_strict else 1))
        return above | below
    above = st.floats(min_value=upper, exclude_min=not upper_strict, allow_infinity=False)
    below = st.floats(max_value=lower, exclude_max=not lower_strict, allow_infinity=False)
    return above | below


SETTABLE = [(k, kind, shape, b) for k, kind, shape, b in KEYS if shape != "dict"]


@given(data=st.data())
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_a_value_beyond_any_numeric_keys_bounds_is_refused_in_one_line_naming_it(data):
    """Every numeric key of the schema, one out-of-range value each per example: a key added
    without bounds fails the test above, one whose bound does not hold fails here."""
    for key, kind, shape, bounds in SETTABLE:
        value = data.draw(_beyond(kind, bounds), label=key)
        text = f"[{value}]" if shape == "list" else repr(value)
        with pytest.raises(WorkbenchInputError) as refused:
            load_config(PipelineConfig, "smoke", [f"{key}={text}"])
        message = str(refused.value)
        assert key.rsplit(".", 1)[-1] in message and "\n" not in message, (key, value, message)
        assert len(message) < 600, message


def test_a_search_the_memory_cannot_hold_is_refused_before_any_work(tmp_path, capsys):
    """B = 1,000 at H = 20: trees of 1e60 nodes; refused by the plan and by the run alike,
    naming both keys, and the home never made."""
    home = tmp_path / "home"
    search = ["lookahead.search.branching_factor=1000", "lookahead.search.max_height=20"]
    for extra in (["--dry-run"], []):
        args = ["--home", str(home), "run-pipeline", "smoke", *search, *extra]
        code, _, err = run_cli(args, capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "lookahead.search.branching_factor=1000" in err and "max_height=20" in err
        assert "1e+60 nodes" in err and "available here" in err
    assert not home.exists()


def test_replay_buffers_of_all_jobs_together_are_checked_against_the_memory(
    tmp_path, capsys, monkeypatch
):
    """20 M transitions each: one run fits in 8 GiB, eight at once (--jobs 8) do not; the
    message names the key, the jobs and the limit."""
    monkeypatch.setattr("workbench.pipeline.preflight.available_memory", lambda: 8 << 30)
    args = ["--home", str(tmp_path / "h"), "run-pipeline", "smoke", "--dry-run"]
    args += ["train.ddpg.buffer_size=20000000", "skills.train.ddpg.buffer_size=20000000"]
    code, _, err = run_cli([*args, "--jobs", "1"], capsys)
    assert code == 0, err
    code, _, err = run_cli([*args, "--jobs", "8"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "train.ddpg.buffer_size=20,000,000: 4.8 GiB" in err
    assert "(--jobs 8) need 38.1 GiB, over the 8.0 GiB available here" in err
