"""CSV cells that a spreadsheet would run as a formula, quoted as spreadsheets expect (and read back).

A text cell that starts with ``=``, ``+``, ``-``, ``@``, a tab or a carriage
return is a formula to Excel, LibreOffice and Google Sheets (CSV injection,
OWASP); ``formula_safe`` prefixes it with a single quote, which those
programs show as text and do not evaluate. Numbers stay as they are (``-0.5``,
a float cell or a text cell that parses as a number, evaluates to itself).
The quoting is reversible: ``unquote_formula`` removes exactly the quote
``formula_safe`` added, so ``cgb build --queries samples.csv`` reads the
utterances as written. Only the CSV writers use it, not JSON Lines or Parquet.
"""

from __future__ import annotations

import re
from typing import Any

FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _is_number(text: str) -> bool:
    """A decimal number a spreadsheet reads as one (``-0.5``, ``+3``, ``1e-3``; not ``-inf`` or ``nan``)."""
    return _NUMBER.fullmatch(text) is not None


def _formula_like(text: str) -> bool:
    """``text``, after any leading single quotes, starts a formula (and is no number)."""
    rest = text.lstrip("'")
    return rest.startswith(FORMULA_STARTS) and not _is_number(rest)


def formula_safe(value: Any) -> Any:
    """A CSV cell value that no spreadsheet evaluates: formula-like text gets a leading ``'``.

    Text that already starts with quotes before a formula start gets one more,
    so that ``unquote_formula`` can tell the added quote from the text's own.
    """
    if isinstance(value, str) and _formula_like(value):
        return "'" + value
    return value


def unquote_formula(text: str) -> str:
    """The inverse of ``formula_safe`` for a cell read back from one of our CSV files."""
    return text[1:] if text.startswith("'") and _formula_like(text) else text


def safe_row(row: dict[str, Any]) -> dict[str, Any]:
    """``formula_safe`` of every value of a ``csv.DictWriter`` row."""
    return {k: formula_safe(v) for k, v in row.items()}


def unquoted_row(row: dict[str, Any]) -> dict[str, Any]:
    """``unquote_formula`` of every text value of a ``csv.DictReader`` row (the inverse of ``safe_row``)."""
    return {k: unquote_formula(v) if isinstance(v, str) else v for k, v in row.items()}
