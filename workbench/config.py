"""Config machinery: profiles, dotted overrides, one-line validation errors, config hashes.

The config models themselves live beside the code they configure (``rl/config.py``, ...);
``pipeline/profile.py`` composes them into the pipeline config.

A profile is a YAML file (``pipelines/*.yaml``; study definitions, ``studies/*.yaml``, alike).
The command line may override any key with ``a.b.c=value``; the value is parsed as YAML, so
``epochs=5``, ``lr=1e-3``, ``seeds=[0,1]`` and ``layer_norm=true`` have the types one expects.
The merged document is validated by a pydantic model whose every field forbids unknown keys;
the first problem becomes a one-line :class:`~workbench.errors.WorkbenchInputError`.
"""

from __future__ import annotations

import hashlib
import json
import re
import types
import typing
import urllib.parse
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, TypeVar

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from workbench.errors import WorkbenchInputError, cut, shown

ModelT = TypeVar("ModelT", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of every config section: unknown keys are errors, values are checked on assignment."""

    # inf and nan are no learning rate, noise or weight: refused like any other bad number
    model_config = ConfigDict(
        extra="forbid", validate_assignment=True, frozen=False, allow_inf_nan=False
    )

    @model_validator(mode="before")
    @classmethod
    def _no_bools_as_numbers(cls, data: Any) -> Any:
        """``batch_size: true`` is a mistake, not 1: a bool is refused where a number goes."""
        if isinstance(data, Mapping):
            for name, value in data.items():
                field = cls.model_fields.get(name) if isinstance(name, str) else None
                if isinstance(value, bool) and field is not None and _numeric(field.annotation):
                    raise ValueError(f"'{name}' takes a number, not {str(value).lower()}")
        return data


MAX_SEED = 1_000_000
"""Seeds go up to here: envs are seeded with seed x 1000 + offsets, which must stay 32-bit."""
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]
MAX_WIDTH = 4096
"""The widest layer a network may have (a 3 x 4096 critic is ~35 M parameters)."""
MAX_NAME_LENGTH = 100
MAX_COUNT = 1_000_000
"""The most of any count of episodes, cycles, records, steps or epochs per stage section."""
MAX_UPDATES = 100_000
"""The most gradient updates of one cycle or refit."""
MAX_ENVS = 256
"""The most environments one process steps together (each is a MuJoCo model and its data)."""
MAX_BATCH = 65_536
"""The largest batch of one gradient step."""
MAX_RATE = 10.0
"""The largest learning rate (Adam's step size); anything above it diverges at once."""
MAX_WEIGHT = 1e6
"""The largest weight, scale or noise level of a loss or a search term."""


def check_experiment_name(name: str) -> str:
    """Pydantic-style check of an MLflow experiment name, which also names a folder under the
    home: 1-100 printable characters, not '.' or '..'."""
    if not 1 <= len(name) <= MAX_NAME_LENGTH:
        raise ValueError(f"an experiment name has 1-{MAX_NAME_LENGTH} characters, not {len(name)}")
    if name in (".", "..") or not name.isprintable():
        raise ValueError(
            f"experiment name {name[:40]!r} is not allowed (printable, not '.' or '..')"
        )
    if len(urllib.parse.quote(name, safe="").encode()) > 255:
        raise ValueError("the experiment name's folder would be over 255 bytes; shorten it")
    return name


ExperimentName = Annotated[str, AfterValidator(check_experiment_name)]


def definitions_dir(folder: str) -> Path:
    """``folder`` (``pipelines`` or ``studies``) of a source checkout, else the copy packaged
    inside the wheel."""
    checkout = Path(__file__).resolve().parent.parent / folder
    if checkout.is_dir():
        return checkout
    return Path(str(resources.files("workbench") / PACKAGED_NAMES[folder]))


# Where the wheel carries each folder of YAML definitions (pyproject's force-include).
PACKAGED_NAMES = {"pipelines": "profiles", "studies": "studies"}


def available_definitions(folder: str = "pipelines") -> list[str]:
    return sorted(p.stem for p in definitions_dir(folder).glob("*.yaml"))


def find_definition(name: str, folder: str = "pipelines", kind: str = "profile") -> Path:
    """A definition by name (``paper``) or by path (``my/profile.yaml``)."""
    as_path = Path(name)
    if as_path.suffix in (".yaml", ".yml") or len(as_path.parts) > 1:
        if as_path.is_dir():
            raise WorkbenchInputError(f"{kind} '{name}' is a folder, not a YAML file")
        if not as_path.is_file():
            raise WorkbenchInputError(f"{kind} file '{name}' does not exist")
        return as_path
    candidate = definitions_dir(folder) / f"{name}.yaml"
    if not candidate.is_file():
        allowed = ", ".join(available_definitions(folder)) or "none installed"
        raise WorkbenchInputError(
            f"unknown {kind} '{name}'; available: {allowed} (or a path to a YAML file)"
        )
    return candidate


MAX_PROFILE_BYTES = 1 << 20
MAX_PROFILE_DEPTH = 32


class _ProfileLoader(yaml.SafeLoader):
    """Safe YAML without aliases: an anchor reused by aliases can expand a few hundred bytes
    into gigabytes (the "billion laughs")."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise WorkbenchInputError(
                f"line {event.start_mark.line + 1}: YAML aliases (*{event.anchor}) are not "
                "allowed in a profile; write the values out"
            )
        return super().compose_node(parent, index)


def _depth(value: Any) -> int:
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    return 0


PLAIN_TYPES = (str, int, float, bool, type(None))


def _check_plain(value: Any, path: Path) -> None:
    """Refuse what JSON cannot hold (YAML's dates, ``!!binary``, ``!!set``): the document is
    copied through JSON before it is validated."""
    if isinstance(value, dict):
        for key, item in value.items():
            _check_plain(key, path)
            _check_plain(item, path)
    elif isinstance(value, list):
        for item in value:
            _check_plain(item, path)
    elif not isinstance(value, PLAIN_TYPES):
        raise WorkbenchInputError(
            f"profile '{path}' holds {value!r} ({type(value).__name__}); allowed are strings, "
            "numbers, booleans, null, lists and mappings (quote a date to make it a string)"
        )


def read_yaml(path: Path) -> dict[str, Any]:
    """A profile's mapping; too large, too deep, aliased, not UTF-8, not YAML or holding a
    value JSON cannot: one line."""
    size = path.stat().st_size
    if size > MAX_PROFILE_BYTES:
        raise WorkbenchInputError(f"profile '{path}' is {size} bytes; the limit is 1 MiB")
    try:
        document = yaml.load(path.read_text(encoding="utf-8"), Loader=_ProfileLoader)
    except WorkbenchInputError as error:
        raise WorkbenchInputError(f"profile '{path}' {error}") from None
    except UnicodeDecodeError as error:
        raise WorkbenchInputError(
            f"profile '{path}' is not UTF-8 text (byte {error.start}); save it as UTF-8"
        ) from None
    except RecursionError:
        raise WorkbenchInputError(
            f"profile '{path}' nests deeper than {MAX_PROFILE_DEPTH} levels"
        ) from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise WorkbenchInputError(f"profile '{path}'{where} is not valid YAML") from None
    if _depth(document) > MAX_PROFILE_DEPTH:
        raise WorkbenchInputError(f"profile '{path}' nests deeper than {MAX_PROFILE_DEPTH} levels")
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise WorkbenchInputError(
            f"profile '{path}' must be a mapping of keys, not {type(document).__name__}"
        )
    _check_plain(document, path)
    return document


_BRACKETED = re.compile(r"\.?\[([^\[\]]+)\]")


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"train.epochs=5"`` -> (``["train", "epochs"]``, ``5``). A key in brackets is one
    part, dots and all: ``space[train.ddpg.actor_lr].high=1e-2`` sets key ``high`` of the
    study space's entry ``train.ddpg.actor_lr``."""
    key, sep, raw = text.partition("=")
    literal = iter(_BRACKETED.findall(key))
    skeleton = _BRACKETED.sub(".\0", key.strip()).lstrip(".")
    parts = [next(literal) if part == "\0" else part for part in skeleton.split(".")]
    if not sep or not all(parts) or any("\0" in part for part in parts):
        raise WorkbenchInputError(
            f"override '{text}' must look like key.subkey=value (or key[dotted.key]=value)"
        )
    too_deep = f"override of '{key.strip()}' nests deeper than {MAX_PROFILE_DEPTH} levels"
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        raise WorkbenchInputError(f"override '{text}': value '{raw}' is not valid YAML") from None
    except RecursionError:
        raise WorkbenchInputError(too_deep) from None
    if _depth(value) > MAX_PROFILE_DEPTH:
        raise WorkbenchInputError(too_deep)
    return parts, value


def apply_overrides(document: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """A copy of ``document`` with each ``key.path=value`` set; unknown keys are left for
    validation to report, so the error can list the allowed ones."""
    return with_values(document, (parse_override(text) for text in overrides))


def with_values(
    document: Mapping[str, Any], values: Iterable[tuple[list[str], Any]]
) -> dict[str, Any]:
    """A copy of ``document`` with each (key path, value) set, creating sections on the way."""
    merged: dict[str, Any] = json.loads(json.dumps(document))
    for parts, value in values:
        node = merged
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                prefix = ".".join(parts[: depth + 1])
                raise WorkbenchInputError(
                    f"'{'.'.join(parts)}': '{prefix}' is a value ({child!r}), not a section"
                )
            node = child
        node[parts[-1]] = value
    return merged


def validate(model: type[ModelT], document: Mapping[str, Any]) -> ModelT:
    """Validate ``document`` against ``model``, raising a one-line error for the first problem."""
    try:
        return model.model_validate(document)
    except ValidationError as error:
        raise WorkbenchInputError(describe_validation_error(model, error)) from None


def speed_keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    """The dotted keys of ``model`` that its dump leaves out (``exclude=True``): settings of
    speed, no part of a run's identity, so each machine may choose its own."""
    keys = []
    for name, field in model.model_fields.items():
        if field.exclude:
            keys.append(f"{prefix}{name}")
        section = section_model(field.annotation)
        if section is not None:
            keys += speed_keys(section, f"{prefix}{name}.")
    return keys


def without_speed_settings(model: type[BaseModel], document: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``document`` (a raw section of ``model``) without ``model``'s speed keys: what
    its dump would hold of them."""
    copy: dict[str, Any] = json.loads(json.dumps(document))
    for key in speed_keys(model):
        *sections, name = key.split(".")
        node: Any = copy
        for section in sections:
            node = node.get(section) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(name, None)
    return copy


def check_speed_settings(model: type[BaseModel], values: Iterable[tuple[list[str], Any]]) -> None:
    """Refuse any key of ``values`` that is part of a run's identity (not a speed key)."""
    allowed = speed_keys(model)
    for parts, _ in values:
        if ".".join(parts) not in allowed:
            raise WorkbenchInputError(
                f"'{'.'.join(parts)}' is part of a run's identity, the same on every machine; "
                f"a machine sets only: {', '.join(allowed)}"
            )


def with_settings(config: ModelT, values: Iterable[tuple[list[str], Any]]) -> ModelT:
    """A validated copy of ``config`` with each (key path, value) set. Unlike validating an
    edited dump, it keeps the fields a dump leaves out."""
    for parts, value in values:
        try:
            config = _with_setting(config, parts, value)
        except WorkbenchInputError as error:
            raise WorkbenchInputError(f"'{'.'.join(parts)}': {error}") from None
    return config


def _with_setting(config: Any, parts: list[str], value: Any) -> Any:
    head, *rest = parts
    if isinstance(config, Mapping):  # a free-form section (env_kwargs): its owner checks it
        entries = dict(config)
        entries[head] = _with_setting(entries.get(head, {}), rest, value) if rest else value
        return entries
    if not isinstance(config, BaseModel):
        raise WorkbenchInputError(f"{config!r} is a value, it has no setting '{head}'")
    fields = {name: getattr(config, name) for name in type(config).model_fields}
    if head not in fields:
        raise WorkbenchInputError(
            f"{type(config).__name__} has no setting '{head}'; allowed: {', '.join(fields)}"
        )
    fields[head] = _with_setting(fields[head], rest, value) if rest else value
    return validate(type(config), fields)


def load_config(
    model: type[ModelT],
    profile: str,
    overrides: Iterable[str] = (),
    folder: str = "pipelines",
    kind: str = "profile",
) -> ModelT:
    """Profile (or study definition) + overrides -> validated config."""
    document = read_definition(profile, folder, kind)
    return validate(model, apply_overrides(document, overrides))


EXTENDS = "extends"
MAX_EXTENDS = 8


def read_definition(name: str, folder: str = "pipelines", kind: str = "profile") -> dict[str, Any]:
    """A definition's mapping, merged over the one it ``extends`` (by name or path; that
    one's own ``extends`` first): mappings merge key by key, any other value replaces."""
    chain: list[Path] = []
    document: dict[str, Any] = {}
    layers = []
    while True:
        path = find_definition(name, folder, kind)
        if path.resolve() in chain:
            raise WorkbenchInputError(f"{kind} '{name}' extends itself ({path})")
        if len(chain) == MAX_EXTENDS:
            raise WorkbenchInputError(f"{kind} '{name}': more than {MAX_EXTENDS} levels of extends")
        chain.append(path.resolve())
        layer = read_yaml(path)
        base = layer.pop(EXTENDS, None)
        layers.append(layer)
        if base is None:
            break
        if not isinstance(base, str) or not base:
            raise WorkbenchInputError(
                f"{kind} '{path}': '{EXTENDS}' takes the name of a {kind}, not {base!r}"
            )
        name = base
    for layer in reversed(layers):
        document = _merged(document, layer)
    return document


def _merged(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in over.items():
        below = merged.get(key)
        if isinstance(below, Mapping) and isinstance(value, Mapping):
            merged[key] = _merged(below, value)
        else:
            merged[key] = value
    return merged


def describe_validation_error(model: type[BaseModel], error: ValidationError) -> str:
    problems = error.errors(include_url=False)
    first = problems[0]
    loc = tuple(first["loc"])
    key = ".".join(str(part) for part in loc)
    kind = first["type"]
    if kind == "extra_forbidden":
        allowed = _allowed_keys(model, loc[:-1])
        message = f"unknown key '{cut(key)}'; allowed: {', '.join(allowed)}"
    elif kind == "missing":
        message = f"missing required key '{key}'"
    else:
        reason = first["msg"].removeprefix("Value error, ")
        reason = reason[0].lower() + reason[1:]
        bad = first["input"]
        if isinstance(bad, dict) and not key:  # a check across keys of the whole config
            message = f"invalid config: {reason}"
        elif isinstance(bad, dict):  # a check across several keys of one section
            message = f"invalid section '{key}': {reason}"
        else:
            message = f"invalid value for '{cut(key)}': {shown(bad)} ({cut(reason, 200)})"
    if len(problems) > 1:
        message += f" [and {len(problems) - 1} more problem(s)]"
    return message


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """Field names of the (nested) model found at ``loc``; list indices and dict keys are
    stepped over."""
    current: Any = model
    for part in loc:
        current = _nested_model(current, part)
        if current is None:
            return []
    return list(current.model_fields) if _is_model(current) else []


def _nested_model(current: Any, part: Any) -> Any:
    if _is_model(current):
        field = current.model_fields.get(part) if isinstance(part, str) else None
        return _unwrap(field.annotation) if field else None
    return current  # inside a list or dict: the element model stays the same


def _unwrap(annotation: Any) -> Any:
    """The model type inside ``X``, ``X | None``, ``list[X]`` or ``dict[str, X]``."""
    if _is_model(annotation):
        return annotation
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType, list, tuple, dict):
        for arg in reversed(typing.get_args(annotation)):
            found = _unwrap(arg)
            if found is not None:
                return found
    return None


def describe_keys(
    model: type[BaseModel], values: Mapping[str, Any] | None, prefix: str = ""
) -> list[dict[str, Any]]:
    """Every key of ``model`` (nested sections included, also those that are off by default)
    with its type, the value in ``values`` (a dumped config), its default and description. A
    key left out of the dump (a speed setting, no part of a run's identity) says so, and has
    no value here to show."""
    rows: list[dict[str, Any]] = []
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        value = values.get(name) if isinstance(values, Mapping) else None
        default = None if field.is_required() else field.get_default(call_default_factory=True)
        if isinstance(default, BaseModel):
            default = default.model_dump(mode="json")
        section = _unwrap(field.annotation)
        rows.append(
            {
                "key": key,
                "type": _type_name(field.annotation),
                "value": None if section is not None and isinstance(value, dict) else value,
                "default": None if section is not None and isinstance(default, dict) else default,
                "description": (field.description or "")
                + (" (not part of a run's identity)" if field.exclude else ""),
            }
        )
        nested = section_model(field.annotation)
        if nested is not None:
            rows += describe_keys(nested, value if isinstance(value, Mapping) else {}, f"{key}.")
    return rows


def section_model(annotation: Any) -> Any:
    """The model whose fields are dotted keys under a field of this type: a section, or an
    optional one; not the items of a list or a dict."""
    if typing.get_origin(annotation) in (list, dict):
        return None
    return _unwrap(annotation)


def _type_name(annotation: Any) -> str:
    """A readable type: constraints and validators dropped, Literal values listed."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _type_name(args[0])
    if origin is typing.Literal:
        return " | ".join(repr(arg) for arg in args)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(arg) for arg in args)
    if origin in (list, dict, tuple):
        return f"{origin.__name__}[{', '.join(_type_name(arg) for arg in args)}]"
    if annotation is type(None):
        return "None"
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def _numeric(annotation: Any) -> bool:
    """Whether a field takes numbers only (int, float, or either or None)."""
    if typing.get_origin(annotation) is typing.Annotated:
        return _numeric(typing.get_args(annotation)[0])
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        kinds = [a for a in typing.get_args(annotation) if a is not type(None)]
        return bool(kinds) and all(_numeric(kind) for kind in kinds)
    return annotation in (int, float)


def _is_model(obj: Any) -> bool:
    return isinstance(obj, type) and issubclass(obj, BaseModel)


def stable_hash(payload: Any, length: int = 16) -> str:
    """Hash of a JSON-serialisable payload that does not depend on key order."""
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]
