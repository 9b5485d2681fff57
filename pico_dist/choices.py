"""Choices as ``typing.Literal``: a field's allowed values are read from its type, never listed a second time.

OmegaConf (>= 2.4) validates ``Literal`` fields of structured configs itself; these helpers give the same check to
dataclasses built in code (`check_choices`) and let the config loader name the allowed values (`field_type`,
`literal_values`). They live outside ``data``/``losses``/``train`` so that each of those can use them.
"""

from __future__ import annotations

import dataclasses
import functools
import types
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints


class FieldValueError(ValueError):
    """A dataclass field holds a value it may not hold; ``key`` names the field (dotted below its dataclass)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


def literal_values(tp: Any) -> tuple[Any, ...] | None:
    """The values of ``Literal[...]`` (also inside ``X | None``); None when ``tp`` holds no Literal."""
    if get_origin(tp) is Literal:
        return get_args(tp)
    if get_origin(tp) in (Union, types.UnionType):
        for arg in get_args(tp):
            values = literal_values(arg)
            if values is not None:
                return values
    return None


@functools.cache
def field_types(cls: type) -> dict[str, Any]:
    """{field name: resolved type} of dataclass ``cls`` (string annotations resolved, base classes included)."""
    hints = get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _dataclass_in(tp: Any) -> type | None:
    for candidate in (tp, *get_args(tp)):
        if isinstance(candidate, type) and dataclasses.is_dataclass(candidate):
            return candidate
    return None


def field_type(cls: type, dotted_key: str) -> Any | None:
    """The type of field ``a.b.c`` of dataclass ``cls``, following nested dataclass fields; None if no such field."""
    tp: Any = cls
    for name in dotted_key.split("."):
        owner = _dataclass_in(tp)
        if owner is None or name not in field_types(owner):
            return None
        tp = field_types(owner)[name]
    return tp


def holds_text(cls: type, dotted_key: str) -> bool:
    """Whether field ``a.b.c`` of dataclass ``cls`` holds a string: typed ``str`` (or ``str | None``), or a key of a
    ``dict[str, str]`` field (``tracking.tags.trial_id``)."""
    tp = field_type(cls, dotted_key)
    if tp is None and "." in dotted_key:
        parent = field_type(cls, dotted_key.rsplit(".", 1)[0])
        return get_origin(parent) is dict and get_args(parent)[1:] == (str,)
    return tp is str or (get_origin(tp) in (Union, types.UnionType) and set(get_args(tp)) == {str, type(None)})


def not_one_of(value: Any, allowed: tuple[Any, ...]) -> str:
    """The one wording of a choice error: ``'foo' is not one of ['none', 'cosine', 'step']``."""
    return f"{value!r} is not one of {list(allowed)}"


def check_choices(obj: Any) -> None:
    """Raise `FieldValueError` when a ``Literal``-typed field of dataclass ``obj`` holds a value outside it."""
    cls: type = type(obj)  # as `type`: mypy takes type[Any] for unhashable (it reads __hash__ unbound)
    for name, tp in field_types(cls).items():
        allowed = literal_values(tp)
        value = getattr(obj, name)
        if allowed is not None and value not in allowed and not (value is None and type(None) in get_args(tp)):
            raise FieldValueError(name, not_one_of(value, allowed))
