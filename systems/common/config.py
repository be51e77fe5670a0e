"""Typed configuration dataclasses, loaded from YAML with strict checking.

Every closerange system takes a dataclass config. Configs are loaded with
Drake's ``yaml_load_typed`` (unknown keys are an error that names the key) and
then validated: each dataclass may define ``validate(self)`` that raises
:class:`ConfigError` through :func:`require`, naming the field and its value.
Validation recurses into nested dataclasses and lists of them, and checks
every string option declared with :func:`choice` (Drake's YAML loader has no
``typing.Literal``, so the allowed values live in the field's metadata).

Every system calls :func:`validate_config` on its config in its constructor,
so a config built in Python is checked as strictly as one loaded from YAML.
"""

import dataclasses
import math
import reprlib

import yaml
from pydrake.common.yaml import yaml_load_typed


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range."""


class _ShortRepr(reprlib.Repr):
    """Values quoted in messages, abbreviated: an error names the value, it
    does not dump a list of nested configs (one camera list was 1247
    characters); a nested config shows as ``DepthCameraConfig(...)``."""

    def repr_instance(self, obj, level):
        if dataclasses.is_dataclass(obj):
            return f"{type(obj).__name__}(...)"
        return super().repr_instance(obj, level)


_short = _ShortRepr(maxstring=60, maxother=60, maxlist=4, maxdict=4)


def short_message(text, limit=200):
    """The first line of ``text``, cut to ``limit`` characters."""
    lines = str(text).strip().splitlines() or [""]
    line = lines[0]
    return line if len(line) <= limit else line[: limit - 3] + "..."


def yaml_syntax_message(source, error):
    """``file:line:column: YAML syntax error: ...`` for a PyYAML error."""
    mark = getattr(error, "problem_mark", None)
    where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
    problem = getattr(error, "problem", None) or short_message(error)
    context = getattr(error, "context", None)
    return f"{where}: YAML syntax error: {problem}" + (
        f" ({context})" if context else ""
    )


def short_repr(value):
    """``repr(value)`` abbreviated to about 80 characters."""
    text = _short.repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def choice(default, *others):
    """A string option field: ``mode: str = choice("a", "b")`` (default
    ``"a"``). :func:`validate_config` rejects any other value, naming the
    field, the value and the allowed ones."""
    return dataclasses.field(
        default=default, metadata={"choices": (default, *others)}
    )


def require(condition, config, field_name, why):
    """Raises ConfigError naming ``type(config).field_name`` and its value
    unless ``condition`` holds. ``why`` says what the value must be."""
    if not condition:
        value = getattr(config, field_name, "<missing>")
        raise ConfigError(
            f"{type(config).__name__}.{field_name} = {short_repr(value)}: "
            f"{why}"
        )


def require_positive(config, *field_names):
    """Requires each named field to be a finite number > 0."""
    for name in field_names:
        value = getattr(config, name)
        require(
            _is_finite_number(value) and value > 0,
            config,
            name,
            "must be a finite number > 0",
        )


def require_non_negative(config, *field_names):
    """Requires each named field to be a finite number >= 0."""
    for name in field_names:
        value = getattr(config, name)
        require(
            _is_finite_number(value) and value >= 0,
            config,
            name,
            "must be a finite number >= 0",
        )


def _is_finite_number(value):
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
    )


def validate_config(config):
    """Calls ``validate()`` on ``config`` and on every nested dataclass
    (fields, lists and dict values). Returns ``config``. An error in a
    nested config says where it sits (``(at Scenario.cameras[1])``)."""
    try:
        _validate_dataclass(config)
    except ConfigError as error:
        path = getattr(error, "config_path", "")
        if path:
            raise ConfigError(
                f"{error} (at {type(config).__name__}{path})"
            ) from error
        raise
    return config


def _validate_dataclass(config):
    if not dataclasses.is_dataclass(config):
        return
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        choices = field.metadata.get("choices")
        if choices is not None:
            require(
                isinstance(value, str) and value in choices,
                config,
                field.name,
                "must be one of " + ", ".join(map(repr, choices)),
            )
        _validate_value(value, f".{field.name}")
    validate = getattr(config, "validate", None)
    if callable(validate):
        validate()


def _validate_value(value, where):
    """Validates a nested value; an error gets ``where`` prepended to its
    ``config_path``."""
    try:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            _validate_dataclass(value)
        elif isinstance(value, (list, tuple)):
            for i, item in enumerate(value):
                _validate_value(item, f"[{i}]")
        elif isinstance(value, dict):
            for key, item in value.items():
                _validate_value(item, f"[{key!r}]")
        else:
            return
    except ConfigError as error:
        error.config_path = where + getattr(error, "config_path", "")
        raise


def load_config(
    schema,
    *,
    filename=None,
    data=None,
    child_name=None,
    defaults=None,
    validate=True,
):
    """Loads a ``schema`` dataclass from a YAML file or string and validates
    it. Keys not in the schema raise ConfigError naming the key; fields left
    out keep their defaults (``defaults``, else ``schema()``): nested
    dataclasses and mappings merge key by key, lists are replaced.
    ``validate=False`` skips validation (a layer of a larger config)."""
    if defaults is None:
        defaults = schema()
    try:
        config = yaml_load_typed(
            schema=schema,
            filename=filename,
            data=data,
            child_name=child_name,
            defaults=defaults,
        )
    except yaml.YAMLError as e:
        source = filename or "<yaml string>"
        raise ConfigError(yaml_syntax_message(source, e)) from e
    except (RuntimeError, ValueError, TypeError, KeyError) as e:
        source = filename or "<yaml string>"
        field = _failing_field(schema, filename, data, child_name)
        where = f".{field}" if field else ""
        raise ConfigError(
            f"{schema.__name__}{where} from {source}: {short_message(e)}"
        ) from e
    return validate_config(config) if validate else config


def _failing_field(schema, filename, data, child_name):
    """The top-level key whose value alone fails to load, to name it in the
    error (Drake's message names the value but not always the field)."""
    from pydrake.common.yaml import yaml_dump, yaml_load

    try:
        raw = yaml_load(filename=filename, data=data)
        if child_name:
            raw = raw[child_name]
    except Exception:
        return None
    if not isinstance(raw, dict):
        return None
    for key, value in raw.items():
        try:
            yaml_load_typed(
                schema=schema, data=yaml_dump({key: value}), defaults=schema()
            )
        except Exception:
            return key
    return None
