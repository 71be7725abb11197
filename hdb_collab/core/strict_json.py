"""JSON that strict parsers read: what the evaluation and the benchmarks write for people and tools.

Strict JSON (RFC 8259, JavaScript's ``JSON.parse``) has no infinite or NaN numbers, and
``json.dumps`` wrote them as bare tokens (``Infinity``: ``hdb_track``'s default ``task_beam``),
which a strict parser refuses. Here they are the strings of the same spelling, which Python's
``float()`` and JavaScript's ``Number()`` read as those numbers again; ``loads`` turns them back,
and reads older files' bare tokens as well.
"""

from __future__ import annotations

import json
import math

NON_FINITE: dict[str, float] = {"Infinity": math.inf, "-Infinity": -math.inf, "NaN": math.nan}


def encoded(value: object) -> object:
    """``value`` (dicts, lists, tuples, scalars) with its non-finite floats as the strings of ``NON_FINITE``."""
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else "Infinity" if value > 0 else "-Infinity"
    if isinstance(value, dict):
        return {key: encoded(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [encoded(item) for item in value]
    return value


def decoded(value: object) -> object:
    """``encoded`` undone: the strings of ``NON_FINITE`` as floats again, wherever they are (no name in
    the documents written here can be one)."""
    if isinstance(value, str):
        return NON_FINITE.get(value, value)
    if isinstance(value, dict):
        return {key: decoded(item) for key, item in value.items()}
    if isinstance(value, list):
        return [decoded(item) for item in value]
    return value


def dumps(value: object, indent: int | None = None) -> str:
    """``value`` as strict JSON text, with a final newline."""
    return json.dumps(encoded(value), indent=indent, allow_nan=False) + "\n"


def loads(text: str) -> object:
    """A document ``dumps`` wrote (or an older one with bare non-finite tokens), non-finite numbers as floats."""
    return decoded(json.loads(text))
