"""Records that cross from the library to the API: one pydantic model per concept.

A check or a search result (the camera check, the floor check, the confidence gate, the
as-built wall, the IRM search's counts) is defined once, in the library module that makes
it, as a :class:`Record`; the API's result models (:mod:`server.task.models`) hold that
same class, so its OpenAPI schema is generated from it and a field added in the library
reaches the API (and the run log) without a second copy to keep in step. Records are
frozen and refuse unknown fields; a derived value is a computed field (serialized, and
recomputed rather than read back when a record is validated from its own dump).
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, WithJsonSchema, model_validator


def n_array(n: int, item: str = "number") -> WithJsonSchema:
    """An n-tuple's JSON schema as an array of n items: pydantic's ``prefixItems`` form is
    valid OpenAPI 3.1, but schema tools (schemathesis) read it as the 3.0 tuple form and
    refuse the whole schema; Python still gets (and checks) the tuple."""
    return WithJsonSchema({"type": "array", "items": {"type": item}, "minItems": n, "maxItems": n})


Finite = Annotated[float, Field(allow_inf_nan=False)]


def rounded(digits: int) -> PlainSerializer:
    """Serialize a float to ``digits`` decimals (what a report needs; the record keeps the
    full value for the code that acts on it). NaN stays NaN."""
    return PlainSerializer(lambda v: round(float(v), digits), return_type=float)


def rounded_or_none(digits: int) -> PlainSerializer:
    """:func:`rounded` for an optional float: None stays None."""
    return PlainSerializer(lambda v: None if v is None else round(v, digits))


def rounded_all(digits: int) -> PlainSerializer:
    """:func:`rounded` for each item of a tuple of floats."""
    return PlainSerializer(lambda v: tuple(round(float(x), digits) for x in v), return_type=tuple[float, ...])


def _matrix(v: Any) -> tuple[tuple[float, ...], ...]:
    a = np.asarray(v, float)
    if a.shape != (4, 4):
        raise ValueError(f"a 4 x 4 matrix is needed, got shape {a.shape}")
    return tuple(tuple(float(x) for x in row) for row in a)


# a 4 x 4 homogeneous transform: nested tuples in Python (``np.array(m)`` gives the matrix),
# an array of four 4-arrays in JSON, to 8 decimals
Matrix4 = Annotated[
    tuple[tuple[float, ...], ...], BeforeValidator(_matrix),
    PlainSerializer(lambda m: tuple(tuple(round(x, 8) for x in row) for row in m),
                    return_type=tuple[tuple[float, ...], ...]),
    WithJsonSchema({"type": "array", "minItems": 4, "maxItems": 4,
                    "items": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4}}),
]


def _vector3(v: Any) -> tuple[float, float, float]:
    a = np.asarray(v, float)
    if a.shape != (3,):
        raise ValueError(f"a 3-vector is needed, got shape {a.shape}")
    return float(a[0]), float(a[1]), float(a[2])


# a 3-vector: a tuple in Python (any array-like is taken), an array of three in JSON
Vector3Of = Annotated[tuple[float, float, float], BeforeValidator(_vector3), n_array(3)]


class Record(BaseModel):
    """A library result that is also its API record: immutable, no unknown fields. Computed
    fields are derived: a record validated from its own dump recomputes them (and a dump
    is never refused for carrying them)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _derived_fields_are_recomputed(cls, data: Any) -> Any:
        names = cls.__pydantic_computed_fields__
        if names and isinstance(data, dict) and any(k in data for k in names):
            return {k: v for k, v in data.items() if k not in names}
        return data
