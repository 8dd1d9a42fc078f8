"""Prices of OpenAI chat models, USD per 1M tokens, and the cost of one call.

Dated snapshots ("gpt-4.1-2025-04-14") are priced as their family (the
longest matching prefix wins, so "gpt-4.1-mini" is not priced as "gpt-4.1").
Self-hosted or unknown models cost 0 and the caller gets a note saying so.
"""

from __future__ import annotations

PRICES_PER_M: dict[str, tuple[float, float]] = {
    "gpt-4.1": (2.00, 8.00),
    "gpt-4.1-mini": (0.40, 1.60),
    "gpt-4o": (2.50, 10.00),
    "gpt-4o-mini": (0.15, 0.60),
}
"""Model family -> (input, output) USD per 1M tokens."""


def price_of(model: str) -> tuple[float, float] | None:
    """(input, output) USD per 1M tokens of ``model``'s family, or None if unknown."""
    name = model.strip().lower().split("/")[-1]  # "openai/gpt-4.1" as some proxies spell it
    best: str | None = None
    for family in PRICES_PER_M:
        if (name == family or name.startswith(family + "-")) and (best is None or len(family) > len(best)):
            best = family
    return None if best is None else PRICES_PER_M[best]


def call_cost(model: str, prompt_tokens: int, completion_tokens: int) -> tuple[float, str | None]:
    """(USD, note) for one call; the note is set when the model has no known price (cost 0)."""
    price = price_of(model)
    if price is None:
        return 0.0, f"no price known for model {model!r}; cost counted as 0"
    return (prompt_tokens * price[0] + completion_tokens * price[1]) / 1e6, None
