"""A stage's identity: what its result depends on, hashed so that a refactor leaves it alone.

The identity hashes a stable stage kind (``task.train``, not a function's module path), the
kind's schema version, the inputs' identities, and of the config only the values set away from
their defaults. So moving a stage function, renaming a module or adding a config field with a
default that keeps the old behaviour changes no identity, and a cached result stays valid.

What does change results must change the identity: a new default, or code that computes
something else, bumps the kind's ``schema``. ``tests/test_identities.py`` holds each kind's
defaults as pinned at its schema and fails when one changes without the bump.

Settings of speed (``Field(exclude=True)``, e.g. ``train.env_stepping``) are no part of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel
from pydantic_core import PydanticUndefined, to_jsonable_python

from workbench.config import section_model, stable_hash


def identity_values(model: BaseModel) -> dict[str, Any]:
    """``model``'s values that differ from their defaults (JSON types), nested sections
    likewise; settings of speed are left out. A section that differs from its default only
    in settings of speed is left out whole."""
    values: dict[str, Any] = {}
    for name, field in type(model).model_fields.items():
        if field.exclude:
            continue
        value = getattr(model, name)
        default = field.get_default(call_default_factory=True)
        if isinstance(value, BaseModel):
            own = identity_values(value)
            same_type = isinstance(default, BaseModel) and type(default) is type(value)
            if same_type and own == identity_values(default):
                continue
            values[name] = own
            continue
        dumped = model.model_dump(mode="json", include={name})[name]
        if default is not PydanticUndefined and dumped == to_jsonable_python(default):
            continue
        values[name] = dumped
    return values


def stage_identity(
    kind: str, schema: int, values: Mapping[str, Any], inputs: Mapping[str, str]
) -> str:
    """Hash of a stage's kind, its schema version, its config's identity values and the
    identities of the stages it needs (by name)."""
    return stable_hash(
        {"kind": kind, "schema": schema, "config": dict(values), "inputs": dict(inputs)}
    )


def config_defaults(model: type[BaseModel], prefix: str = "") -> dict[str, Any]:
    """Every defaulted key of ``model`` (dotted, JSON values), into sections: a section that
    defaults to None is entered through its model type, whose defaults apply once it is set."""
    defaults: dict[str, Any] = {}
    for name, field in model.model_fields.items():
        if field.exclude:
            continue
        key = f"{prefix}{name}"
        default = field.get_default(call_default_factory=True)
        section = section_model(field.annotation)
        if isinstance(default, BaseModel):
            defaults.update(_instance_defaults(default, f"{key}."))
        elif section is not None:
            defaults.update(config_defaults(section, f"{key}."))
        elif default is not PydanticUndefined:
            defaults[key] = to_jsonable_python(default)
    return defaults


def _instance_defaults(section: BaseModel, prefix: str) -> dict[str, Any]:
    """The keys of a section's default instance, which may set its fields away from their
    own defaults."""
    values: dict[str, Any] = {}
    for name, field in type(section).model_fields.items():
        if field.exclude:
            continue
        value = getattr(section, name)
        if isinstance(value, BaseModel):
            values.update(_instance_defaults(value, f"{prefix}{name}."))
        else:
            values[f"{prefix}{name}"] = to_jsonable_python(value)
    return values
