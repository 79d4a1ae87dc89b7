"""Every row of the refused-inputs catalogue is refused, with its error and a message naming the problem."""

import pytest

from verify.driver.refusals import DOC, ROWS, refusal


@pytest.mark.parametrize("row", ROWS, ids=[r.what for r in ROWS])
def test_refused_with_a_message_that_names_the_problem(row):
    exc = refusal(row)
    assert exc is not None, f"{row.what}: accepted"
    assert type(exc).__name__ == row.error, f"{row.what}: {type(exc).__name__}: {exc}"
    assert row.says in str(exc), f"{row.what}: {exc}"


def test_the_docs_table_lists_every_row():
    text = DOC.read_text(encoding="utf-8")
    for row in ROWS:
        assert f"| {row.what} |" in text, f"docs/REFUSED_INPUTS.md lacks {row.what!r}: run `make docs`"
    assert "ACCEPTED" not in text
