"""The nodes' closing lines: what the recogniser and the synthesiser log is what the readers get back."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hdb_collab.live.accounting import (
    RECOGNISER_COUNTS,
    SYNTHESISER_COUNTS,
    recogniser_counts,
    recogniser_line,
    synthesiser_counts,
    synthesiser_line,
    unaccounted,
)

counts = st.integers(min_value=0, max_value=10**9)


@given(st.tuples(*[counts] * len(RECOGNISER_COUNTS)), st.tuples(*[counts] * len(SYNTHESISER_COUNTS)))
def test_a_closing_line_reads_back_as_the_counts_it_was_written_from(recogniser, synthesiser):
    log = f"[hdb_recogniser]: {recogniser_line(*recogniser)}\n[hdb_synthesiser]: {synthesiser_line(*synthesiser)}\n"
    assert recogniser_counts(log) == dict(zip(RECOGNISER_COUNTS, recogniser, strict=True))
    assert synthesiser_counts(log) == dict(zip(SYNTHESISER_COUNTS, synthesiser, strict=True))


def test_the_last_closing_line_of_a_log_counts_and_what_is_not_accounted_for_is_lost():
    first, last = recogniser_line(5, 5, 0, 0, 0, 0, 0), recogniser_line(100, 90, 6, 1, 1, 0, 3)
    found = recogniser_counts(f"{first}\nready\n{last}\n")
    assert found["updates"] == 100 and found["overflowed"] == 3
    assert unaccounted(found) == 100 - 90 - 6 - 1 - 1 == 2


def test_a_log_without_a_closing_line_is_refused_with_its_tail():
    with pytest.raises(ValueError, match="no closing line of the synthesiser") as refused:
        synthesiser_counts("[INFO] ready\nkilled mid-run")
    assert str(refused.value).endswith("ready\nkilled mid-run")
    with pytest.raises(ValueError, match="no closing line of the recogniser"):
        recogniser_counts(synthesiser_line(1, 1, 0, 0, 0, 0, 0, 0))
