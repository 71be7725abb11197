"""Where every window update and every robot path went: the nodes' closing lines, written and read back.

The recogniser and the synthesiser each log one line as they shut down. The demos, the node tests
and the reliability suite read the counts back from the logs, so the format is defined here once.
A window update is answered (a path published), superseded by a newer one while the recogniser was
busy (newest wins), withheld (low confidence), failed, or caught unsent by the shutdown; any other
is lost.
"""

from __future__ import annotations

import re

RECOGNISER_COUNTS = ("updates", "published", "superseded", "withheld", "failed", "unsent", "overflowed")
SYNTHESISER_COUNTS = ("received", "published", "rejected", "superseded", "no_start", "too_old", "malformed")

_RECOGNISER = re.compile(
    r"(\d+) window updates, (\d+) paths published, (\d+) superseded \(newest wins\), "
    r"(\d+) withheld \(low confidence\), (\d+) failed, (\d+) unsent \(shutting down\); "
    r"(\d+) poses overflowed"
)
_SYNTHESISER = re.compile(
    r"(\d+) paths received: (\d+) trajectories published, (\d+) rejected, (\d+) superseded \(newest wins\), "
    r"(\d+) without a known start, (\d+) paths too old, (\d+) malformed"
)


def recogniser_line(
    updates: int, published: int, superseded: int, withheld: int, failed: int, unsent: int, overflowed: int
) -> str:
    """The recogniser's closing line."""
    return (
        f"{updates} window updates, {published} paths published, {superseded} superseded (newest wins), "
        f"{withheld} withheld (low confidence), {failed} failed, {unsent} unsent (shutting down); "
        f"{overflowed} poses overflowed"
    )


def synthesiser_line(
    received: int, published: int, rejected: int, superseded: int, no_start: int, too_old: int, malformed: int
) -> str:
    """The synthesiser's closing line (``too_old``: paths stamped longer ago than ``max_path_age``)."""
    return (
        f"{received} paths received: {published} trajectories published, {rejected} rejected, "
        f"{superseded} superseded (newest wins), {no_start} without a known start, {too_old} paths too old, "
        f"{malformed} malformed"
    )


def recogniser_counts(log: str) -> dict[str, int]:
    """The counts of the last recogniser closing line in ``log``; ``ValueError`` if it has none."""
    return _last(_RECOGNISER, RECOGNISER_COUNTS, log, "recogniser")


def synthesiser_counts(log: str) -> dict[str, int]:
    """The counts of the last synthesiser closing line in ``log``; ``ValueError`` if it has none."""
    return _last(_SYNTHESISER, SYNTHESISER_COUNTS, log, "synthesiser")


def unaccounted(counts: dict[str, int]) -> int:
    """Window updates neither answered, superseded, withheld, failed nor caught by the shutdown: lost."""
    return counts["updates"] - sum(counts[k] for k in ("published", "superseded", "withheld", "failed", "unsent"))


def _last(pattern: re.Pattern, names: tuple[str, ...], log: str, node: str) -> dict[str, int]:
    found = pattern.findall(log)
    if not found:
        raise ValueError(f"no closing line of the {node} in its log (did it shut down cleanly?):\n{log[-2000:]}")
    return dict(zip(names, map(int, found[-1]), strict=True))
