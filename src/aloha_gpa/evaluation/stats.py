"""Confidence intervals for success rates measured over a handful of episodes."""

from __future__ import annotations

import math
from typing import Any


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (95% for ``z=1.96``).

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0/n or n/n, which
    matters for the 20..50 episodes a policy is evaluated on.
    """
    if n <= 0:
        raise ValueError(f"n: expected at least one episode, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes: expected 0..{n}, got {successes}")
    p = successes / n
    denominator = 1 + z * z / n
    center = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # the bounds hold the rate itself: rounding left 0/n a low bound of 1e-17 and n/n a high one short of 1
    return min(p, max(0.0, center - half)), max(p, min(1.0, center + half))


def success_rate(successes: int, n: int) -> dict[str, Any]:
    """``successes`` of ``n`` episodes as a JSON-ready record with its 95% Wilson interval."""
    low, high = wilson_interval(successes, n)
    return {"successes": successes, "episodes": n, "rate": successes / n, "ci95": [low, high]}


def difference_interval(
    a_successes: int, a_n: int, b_successes: int, b_n: int, z: float = 1.96
) -> tuple[float, float]:
    """95% interval of the rate difference ``a - b`` of two independent samples.

    Newcombe's hybrid score interval (his method 10), built from each rate's Wilson interval: it
    keeps Wilson's behaviour at 0/n and n/n, where the normal approximation's interval collapses.
    Zero outside it separates the two rates; two Wilson intervals that overlap a little may still.
    """
    a, b = a_successes / a_n, b_successes / b_n
    a_low, a_high = wilson_interval(a_successes, a_n, z)
    b_low, b_high = wilson_interval(b_successes, b_n, z)
    low = a - b - math.hypot(a - a_low, b_high - b)
    high = a - b + math.hypot(a_high - a, b - b_low)
    return max(-1.0, low), min(1.0, high)


def ordering(claim: str, a: tuple[int, int], b: tuple[int, int]) -> dict[str, Any]:
    """Whether ``a``'s rate (successes, episodes) is above ``b``'s, as ``claim`` says.

    ``verdict`` is ``supported`` when the difference's interval lies above zero, ``contradicted``
    when it lies below, else ``not separated``.
    """
    low, high = difference_interval(*a, *b)
    verdict = "supported" if low > 0 else "contradicted" if high < 0 else "not separated"
    return {
        "claim": claim,
        "a": success_rate(*a),
        "b": success_rate(*b),
        "difference": a[0] / a[1] - b[0] / b[1],
        "ci95": [low, high],
        "verdict": verdict,
    }
