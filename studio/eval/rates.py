"""Success and safety rates with their 95% Wilson intervals: what eval, the benchmarks and the
report state for every count of episodes."""

from __future__ import annotations

from typing import Any

from scipy.stats import binomtest


def wilson(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (scipy.stats); (0, 1) for no trials."""
    if trials == 0:
        return (0.0, 1.0)
    interval = binomtest(successes, trials).proportion_ci(confidence, method="wilson")
    return (float(interval.low), float(interval.high))


def rate(episodes: list[dict[str, Any]], key: str) -> dict[str, Any]:
    hits = sum(1 for e in episodes if e[key])
    low, high = wilson(hits, len(episodes))
    return {"rate": hits / len(episodes), "count": hits, "ci95": [low, high]}
