"""A study's problems as the user wrote them: pydantic's errors turned into dotted paths and messages."""
from __future__ import annotations

import difflib
import functools
import typing
from typing import Annotated, Any

from pydantic import BaseModel, Tag, TypeAdapter, ValidationError

from pipeline.config.scenario import Scenario


class StudyError(Exception):
    """All problems of a study file, one line each."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


def locate(loc: tuple, root: type[BaseModel] | None = None) -> tuple[str, type[BaseModel] | None]:
    """A pydantic error location as the user wrote it, and the schema class
    owning its last key: ('trains', 0, 'traction', 'table', 'forse_N') ->
    ('trains[0].traction.forse_N', ForceTable).

    Pydantic puts a tagged union's ``model`` tag in the location, and a
    union told apart by a function its member's Tag (a departure's ``time``
    or ``window``): each selects the union's member and is not a key of the file.
    """
    text, owner, classes, members = "", None, [root or Scenario], {}
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
            continue
        tagged = [c for c in classes if _tag(c) == part]
        if tagged or part in members:
            classes = tagged or members[part]
            members = {}
            continue
        text += f".{part}" if text else str(part)
        owner = classes[0] if len(classes) == 1 else None
        field = owner.model_fields.get(part) if owner else None
        classes = _schema_classes(field.annotation) if field else []
        members = _tagged_members(field.annotation) if field else {}
    return text, owner


def _tag(model: type[BaseModel]) -> str | None:
    field = model.model_fields.get("model")
    return typing.get_args(field.annotation)[0] if field else None


def _tagged_members(annotation: object) -> dict[str, list[type[BaseModel]]]:
    """Tag -> the schema classes of that member, for a union whose members
    carry pydantic Tags, also where the union is Optional (a stop's running
    time: a time, a window or none)."""
    members = {}
    for arg in typing.get_args(annotation):
        tags = [m.tag for m in getattr(arg, "__metadata__", ()) if isinstance(m, Tag)]
        if tags:
            members[tags[0]] = _schema_classes(typing.get_args(arg)[0])
        elif typing.get_origin(arg) is not None:
            members |= _tagged_members(arg)
    return members


def _schema_classes(annotation: object) -> list[type[BaseModel]]:
    """The schema classes inside an annotation (through list, union, Optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [c for arg in typing.get_args(annotation) for c in _schema_classes(arg)]


def describe_errors(error: ValidationError, root: type[BaseModel] | None = None) -> list[str]:
    """One line per problem: dotted path, what is allowed, the value found;
    paths and allowed keys from ``root``, the class validated (a Scenario by default)."""
    lines = []
    for item in error.errors():
        path, owner = locate(item["loc"], root)
        if item["type"] == "extra_forbidden":
            loc = item["loc"]
            known = list(owner.model_fields) if owner else []
            close = difflib.get_close_matches(str(loc[-1]), known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else (f"; allowed: {', '.join(known)}" if known else "")
            lines.append(f"{path}: unknown key{hint}")
            continue
        message = item["msg"].removeprefix("Value error, ")
        # A missing key's input is its parent mapping: nothing worth showing.
        if item["type"] in ("value_error", "missing") or "input" not in item:
            lines.append(f"{path}: {message}" if path else message)
        else:
            lines.append(f"{path}: {message} (got {item['input']!r})")
    return lines


@functools.cache
def _field_adapter(model: type[BaseModel], key: str) -> TypeAdapter:
    field = model.model_fields[key]
    return TypeAdapter(Annotated[field.annotation, field])


def _field_value(model: type[BaseModel], key: str, data: object) -> Any:
    """``data[key]`` as the schema field holds it (its default when absent), or
    None when missing or invalid: pydantic's own report covers those."""
    if not isinstance(data, dict):
        return None
    if key not in data:
        field = model.model_fields[key]
        return None if field.is_required() else field.get_default()
    try:
        return _field_adapter(model, key).validate_python(data[key])
    except ValidationError:
        return None
