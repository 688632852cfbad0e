"""Declared parameters: every gain, threshold and plant constant is declared once.

Each parameter carries its unit, default, bounds and a one-line reason, in the
style of ros2_controllers' generate_parameter_library. The declarations are
pydantic models: pydantic gives us unknown-key rejection, type coercion, bounds
and an error *location* (the key path) for free, which a hand-written checker
would have to re-implement. Models are frozen, so a parameter set handed to a
pure step function cannot change under it.
"""

from __future__ import annotations

from types import UnionType
from typing import Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

#: The longest run a scenario may describe (``Scenario.duration_s``): every time in a
#: scenario (segments, fault starts and durations, windows) is bounded by it.
MAX_RUN_S = 3600.0
#: The shortest duration worth declaring: the clocks count integer nanoseconds, and a
#: step shorter than this is never sampled (the shortest control period is 250 µs).
MIN_DURATION_S = 1e-6


class Declared(BaseModel):
    """Base for every declared parameter set: strict keys, frozen, validated defaults.

    No float is NaN or infinite (``allow_inf_nan=False``): YAML's ``.nan``/``.inf``
    would pass every ``gt``/``le`` bound check and break the run far from the file.

    A model's validator is built when it first validates (``defer_build``), not when its
    module is imported: a run validates one ``Scenario``, whose validator holds every
    section's, so the other models' own validators are never built. A section therefore
    defaults to the empty mapping (``section``): an instance default would build its
    model at import.
    """

    model_config = ConfigDict(
        extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False, defer_build=True
    )


def param(
    default: Any,
    *,
    unit: str,
    doc: str,
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
) -> Any:
    """Declare one parameter: default, unit, bounds and a one-line source or reason."""
    return Field(
        default,
        ge=ge,
        le=le,
        gt=gt,
        lt=lt,
        description=doc,
        json_schema_extra={"unit": unit},
    )


def section(*, doc: str) -> Any:
    """Declare a nested parameter set whose default is the set's own defaults.

    The default is the empty mapping, validated (``validate_default``) by the enclosing
    model's validator: a factory such as ``Gains`` would build ``Gains``' own validator
    on first use, and an instance would build it at import.
    """
    return Field(default={}, description=doc, json_schema_extra={"unit": ""})


def form_tag(value: Any, forms: tuple[tuple[str, str | None, type[BaseModel]], ...]) -> str | None:
    """The tag of one member of a tagged union of declared forms ``(tag, marker key, model)``.

    A mapping is told by the first form whose marker key it has (``None`` matches any
    mapping, so it goes last); a built model by its class.
    """
    if isinstance(value, dict):
        return next((tag for tag, key, _ in forms if key is None or key in value), None)
    return next((tag for tag, _, model in forms if isinstance(value, model)), None)


def _model_of(ann: Any) -> type[BaseModel] | None:
    """The declared model behind ``Model`` or ``Model | None``, else None."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    if get_origin(ann) in (Union, UnionType):
        models = [a for a in get_args(ann) if a is not type(None)]
        if len(models) == 1:
            return _model_of(models[0])
    return None


def _default_text(field: FieldInfo) -> Any:
    if field.default_factory is not None:
        return field.default_factory()  # type: ignore[call-arg]
    if field.default is PydanticUndefined:
        return "required"
    return field.default


def describe(model: type[BaseModel], prefix: str = "") -> list[dict[str, Any]]:
    """Flatten a declared model into rows (key, unit, default, bounds, doc) for docs and the CLI.

    Optional sections (``expect.switch``, ``bus``) are listed with their keys;
    ``choices`` lists the values of a ``Literal`` key.
    """
    rows: list[dict[str, Any]] = []
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        sub = _model_of(field.annotation)
        if sub is not None:
            rows.extend(describe(sub, key + "."))
            continue
        extra = field.json_schema_extra if isinstance(field.json_schema_extra, dict) else {}
        bounds = {}
        for meta in field.metadata:
            for attr in ("ge", "le", "gt", "lt"):
                value = getattr(meta, attr, None)
                if value is not None:
                    bounds[attr] = value
        ann = field.annotation
        choices = list(get_args(ann)) if get_origin(ann) is Literal else []
        rows.append(
            {
                "key": key,
                "unit": extra.get("unit", ""),
                "default": _default_text(field),
                "bounds": bounds,
                "choices": choices,
                "doc": field.description or "",
            }
        )
    return rows
