"""Hypothesis example budgets: the whole suite runs each property's full count, the inner
loop (``pytest -m "not slow"``) a tenth of it, so no property leaves the inner loop."""

from __future__ import annotations

import pytest


def examples(full: int) -> pytest.MarkDecorator:
    """Run the test with ``max_examples=full`` (marked ``slow``) and with a tenth of it."""
    quick = max(5, full // 10)
    return pytest.mark.parametrize(
        "max_examples",
        [
            pytest.param(full, marks=pytest.mark.slow, id=f"{full}-examples"),
            pytest.param(quick, id=f"{quick}-examples"),
        ],
    )
