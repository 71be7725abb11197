"""Where every window update and every robot path went: the nodes' closing lines, written and read back.

The recogniser and the synthesiser each log one line as they shut down. The demos, the node tests
and the reliability suite read the counts back from the logs, so the format is defined here once.
A window update is answered (a path published), superseded by a newer one while the recogniser was
busy (newest wins), withheld (low confidence), failed, or caught unsent by the shutdown; any other
is lost. A path is published, superseded, rejected, without a known start, too old, malformed or
caught unsent by the shutdown, each in exactly one of them.
"""

from __future__ import annotations

import re
import string


class _ClosingLine:
    """One node's closing line: written from its counts and read back by the same template."""

    def __init__(self, template: str) -> None:
        parts = [(text, name) for text, name, _, _ in string.Formatter().parse(template)]
        self.template = template
        self.names = tuple(name for _, name in parts if name)
        self.pattern = re.compile("".join(re.escape(text) + (r"(\d+)" if name else "") for text, name in parts))

    def write(self, *counts: int) -> str:
        """The line for ``counts``, in the order of ``names``."""
        return self.template.format(**dict(zip(self.names, counts, strict=True)))


_RECOGNISER = _ClosingLine(
    "{updates} window updates, {published} paths published, {superseded} superseded (newest wins), "
    "{withheld} withheld (low confidence), {failed} failed, {unsent} unsent (shutting down); "
    "{overflowed} poses overflowed"
)
_SYNTHESISER = _ClosingLine(
    "{received} paths received: {published} trajectories published, {rejected} rejected, "
    "{superseded} superseded (newest wins), {no_start} without a known start, {too_old} paths too old, "
    "{malformed} malformed, {unsent} unsent (shutting down)"
)
RECOGNISER_COUNTS = _RECOGNISER.names
SYNTHESISER_COUNTS = _SYNTHESISER.names


def recogniser_line(
    updates: int, published: int, superseded: int, withheld: int, failed: int, unsent: int, overflowed: int
) -> str:
    """The recogniser's closing line."""
    return _RECOGNISER.write(updates, published, superseded, withheld, failed, unsent, overflowed)


def synthesiser_line(
    received: int,
    published: int,
    rejected: int,
    superseded: int,
    no_start: int,
    too_old: int,
    malformed: int,
    unsent: int,
) -> str:
    """The synthesiser's closing line (``too_old``: paths stamped longer ago than ``max_path_age``;
    ``unsent``: publish refused at shutdown, or left in the slot by the stopped worker)."""
    return _SYNTHESISER.write(received, published, rejected, superseded, no_start, too_old, malformed, unsent)


def recogniser_counts(log: str) -> dict[str, int]:
    """The counts of the last recogniser closing line in ``log``; ``ValueError`` if it has none."""
    return _last(_RECOGNISER, log, "recogniser")


def synthesiser_counts(log: str) -> dict[str, int]:
    """The counts of the last synthesiser closing line in ``log``; ``ValueError`` if it has none."""
    return _last(_SYNTHESISER, log, "synthesiser")


def unaccounted(counts: dict[str, int]) -> int:
    """Window updates neither answered, superseded, withheld, failed nor caught by the shutdown: lost."""
    return counts["updates"] - sum(counts[k] for k in ("published", "superseded", "withheld", "failed", "unsent"))


def _last(line: _ClosingLine, log: str, node: str) -> dict[str, int]:
    found = line.pattern.findall(log)
    if not found:
        raise ValueError(f"no closing line of the {node} in its log (did it shut down cleanly?):\n{log[-2000:]}")
    return dict(zip(line.names, map(int, found[-1]), strict=True))
