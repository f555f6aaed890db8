"""The one check every config's from_dict makes: no field it does not know."""

from __future__ import annotations

import dataclasses
from typing import Any


def check_fields(cls, d: dict[str, Any]) -> None:
    """Raise ValueError naming the fields of `d` that the dataclass `cls` does not have."""
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {unknown}; known fields: {sorted(known)}")
