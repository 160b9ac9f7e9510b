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
