"""Reading floor plans from JSON text, dicts, files and the samples shipped in ``floorplans/plans``."""

from __future__ import annotations

import difflib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from floorplans.errors import FloorPlanError, Issue
from floorplans.limits import excerpt
from floorplans.model import FloorPlan

PLANS_DIR = Path(__file__).resolve().parent / "plans"


def parse_plan(data: Mapping[str, Any] | str, *, source: str | None = None) -> FloorPlan:
    """Validate a plan given as a dict or as JSON text; every problem is reported in one FloorPlanError."""
    if isinstance(data, str):
        data = _decode_json(data, source)
    try:
        return FloorPlan.model_validate(data)
    except ValidationError as error:
        raise FloorPlanError(_issues_from_validation(error), source=source) from None


def load_plan(path_or_name: str | Path) -> FloorPlan:
    """Load a plan from a JSON file, or a shipped sample by name (``care_home``, ``paper_example_1``...).

    An existing file wins over a sample of the same name, so a local copy can shadow a sample.
    """
    path = Path(path_or_name)
    if not path.is_file():
        sample = _sample_path_or_none(str(path_or_name))
        if sample is None:
            raise FloorPlanError(
                f"no floor plan file {str(path_or_name)!r} and no shipped sample of that name; "
                f"samples: {', '.join(sample_plan_names())}"
            )
        path = sample
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise FloorPlanError(f"cannot read floor plan {str(path)!r}: {error}") from error
    return parse_plan(text, source=str(path))


def sample_plan_names() -> list[str]:
    """Names of the plans shipped with the package, e.g. ['care_home', 'paper_example_1', ...]."""
    return sorted(path.stem for path in PLANS_DIR.glob("*.json"))


def sample_plan_path(name: str) -> Path:
    """Path of a shipped sample plan (``name`` with or without ``.json``)."""
    path = _sample_path_or_none(name)
    if path is None:
        raise FloorPlanError(f"unknown sample plan {name!r}; samples: {', '.join(sample_plan_names())}")
    return path


def _sample_path_or_none(name: str) -> Path | None:
    stem = name.strip().removesuffix(".json")
    # Only bare names: a path such as "../x" must never be resolved against the package directory.
    if stem not in sample_plan_names():
        return None
    return PLANS_DIR / f"{stem}.json"


# ----- JSON ---------------------------------------------------------------------------------------


def _decode_json(text: str, source: str | None) -> Any:
    try:
        return json.loads(text, object_pairs_hook=_reject_duplicate_keys)
    except json.JSONDecodeError as error:
        raise FloorPlanError(
            [("", f"invalid JSON at line {error.lineno}, column {error.colno}: {error.msg}")], source=source
        ) from None
    except _DuplicateKeyError as error:
        raise FloorPlanError([("", str(error))], source=source) from None


class _DuplicateKeyError(ValueError):
    pass


def _reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    # json.loads keeps the last of two equal keys without a word; in a hand-edited plan that hides edits.
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise _DuplicateKeyError(f"invalid JSON: key {key!r} appears twice in the same object")
        result[key] = value
    return result


# ----- pydantic errors -> (field path, message) -----------------------------------------------------


def field_path(loc: tuple[int | str, ...]) -> str:
    """('obstacles', 3, 'radius') -> 'obstacles[3].radius'."""
    text = ""
    for part in loc:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def _issues_from_validation(error: ValidationError) -> list[Issue]:
    issues: list[Issue] = []
    for detail in error.errors(include_url=False):
        loc = tuple(detail["loc"])
        cause = (detail.get("ctx") or {}).get("error")
        if isinstance(cause, FloorPlanError):
            # Cross-field checks raise FloorPlanError with paths relative to the model they ran on.
            prefix = field_path(loc)
            for path, message in cause.issues:
                joined = f"{prefix}.{path}" if prefix and path else (prefix or path)
                issues.append((joined, message))
            continue
        issues.append((field_path(loc), _message(detail, loc)))
    return issues


def _message(detail: Any, loc: tuple[int | str, ...]) -> str:
    kind = detail["type"]
    ctx = detail.get("ctx") or {}
    value = detail.get("input")
    if kind == "greater_than":
        return f"must be > {ctx['gt']:g}, got {value!r}"
    if kind == "greater_than_equal":
        return f"must be >= {ctx['ge']:g}, got {value!r}"
    if kind == "less_than_equal":
        return f"must be <= {ctx['le']:g}, got {value!r}"
    if kind == "less_than":
        return f"must be < {ctx['lt']:g}, got {value!r}"
    if kind == "string_too_long":
        length = len(value) if isinstance(value, str) else "?"
        return f"must be at most {ctx.get('max_length')} characters, got {length}"
    if kind == "too_long":
        return f"may have at most {ctx.get('max_length')} entries, got {ctx.get('actual_length', '?')}"
    if kind == "finite_number":
        return f"must be a finite number, got {value!r}"
    if kind in {"float_type", "float_parsing", "int_type"}:
        return f"must be a number, got {_json_type(value)} {excerpt(value)}"
    if kind == "string_type":
        return f"must be a string, got {_json_type(value)} {excerpt(value)}"
    if kind == "string_too_short":
        return "must not be empty"
    if kind == "missing":
        return "required field is missing"
    if kind == "literal_error":
        return f"must be one of {ctx['expected']}, got {excerpt(value)}"
    if kind in {"model_type", "dict_type", "model_attributes_type"}:
        what = "a floor plan" if not loc else "this entry"
        return f"{what} must be a JSON object, got {_json_type(value)}"
    if kind == "list_type":
        return f"must be a JSON array, got {_json_type(value)}"
    if kind == "too_short" and loc == ("destinations",):
        return "a plan needs at least one destination"
    if kind == "too_short":
        return f"needs at least {ctx.get('min_length')} entries"
    if kind == "extra_forbidden":
        return _unknown_field_message(loc)
    return str(detail["msg"])


def _unknown_field_message(loc: tuple[int | str, ...]) -> str:
    model = _model_at(loc[:-1])
    name = str(loc[-1])
    if model is None:
        return "unknown field"
    allowed = list(model.model_fields)
    guess = difflib.get_close_matches(name, allowed, n=1)
    hint = f"did you mean {guess[0]!r}? " if guess else ""
    return f"unknown field {name!r} ({hint}allowed: {', '.join(allowed)})"


def _model_at(loc: tuple[int | str, ...]) -> type[BaseModel] | None:
    """The model class that validates the object at ``loc`` (for listing its allowed fields)."""
    model: type[BaseModel] = FloorPlan
    for part in loc:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return None
        found = _model_in_annotation(field.annotation)
        if found is None:
            return None
        model = found
    return model


def _model_in_annotation(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for argument in getattr(annotation, "__args__", ()):
        found = _model_in_annotation(argument)
        if found is not None:
            return found
    return None


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, Mapping):
        return "object"
    return type(value).__name__
