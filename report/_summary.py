"""summary.json: every number of the report, in the schema of ``docs/summary-schema.md``.

The summary is built section by section alongside the HTML (the page shows numbers read from
it), made JSON-safe here (NaN and inf become ``null``, numpy scalars become Python numbers) and
checked against the schema's required structure before it is written.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from taqs.errors import ConfigError

__all__ = ["SCHEMA_NAME", "SCHEMA_VERSION", "SECTIONS", "dumps", "json_safe", "validate_summary"]

SCHEMA_NAME = "taqs.report.summary"
SCHEMA_VERSION = 1

#: top-level sections, each an object with at least ``status`` ("ok" | "partial" | "missing")
SECTIONS: tuple[str, ...] = ("flight", "data_quality", "ekf", "identification", "replay",
                             "claims")


def json_safe(x: Any) -> Any:
    """A copy of ``x`` that ``json.dumps(..., allow_nan=False)`` accepts."""
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return [json_safe(v) for v in x.tolist()]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    if x is None or isinstance(x, str):
        return x
    return str(x)


def dumps(summary: Mapping[str, Any]) -> str:
    """The summary as indented JSON text (valid JSON: no NaN)."""
    return json.dumps(json_safe(summary), indent=2, allow_nan=False, sort_keys=False) + "\n"


def _need(d: Mapping[str, Any], key: str, typ: type | tuple[type, ...], where: str) -> Any:
    if key not in d:
        raise ConfigError(f"summary: {where} has no key {key!r}")
    v = d[key]
    if not isinstance(v, typ):
        raise ConfigError(f"summary: {where}.{key} is {type(v).__name__}, expected "
                          f"{typ.__name__ if isinstance(typ, type) else typ}")
    return v


def validate_summary(summary: Mapping[str, Any]) -> None:
    """Check the required structure of a summary (``docs/summary-schema.md``).

    Raises
    ------
    ConfigError
        Naming the first key that is missing or of the wrong type.
    """
    if _need(summary, "schema", str, "summary") != SCHEMA_NAME:
        raise ConfigError(f"summary: schema is {summary['schema']!r}, expected {SCHEMA_NAME!r}")
    if _need(summary, "schema_version", int, "summary") != SCHEMA_VERSION:
        raise ConfigError(f"summary: schema_version {summary['schema_version']} is not "
                          f"{SCHEMA_VERSION}")
    _need(summary, "generated_by", dict, "summary")
    log = _need(summary, "log", dict, "summary")
    _need(log, "topics", dict, "log")
    _need(log, "metadata", dict, "log")
    for name in SECTIONS:
        sec = _need(summary, name, dict, "summary")
        st = _need(sec, "status", str, name)
        if st not in ("ok", "partial", "missing"):
            raise ConfigError(f"summary: {name}.status is {st!r}")
    claims = summary["claims"]
    rows = _need(claims, "items", list, "claims")
    for i, row in enumerate(rows):
        for key in ("id", "band", "unit", "measured", "applicable", "passed"):
            if key not in row:
                raise ConfigError(f"summary: claims.items[{i}] has no key {key!r}")
    dq = summary["data_quality"]
    _need(dq, "counts", dict, "data_quality")
    _need(dq, "findings", list, "data_quality")
