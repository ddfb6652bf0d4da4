"""``--seeds``: the mean and the 95 % interval over seeds, per window, metric and joint."""

from __future__ import annotations

import pytest

from hilctl.campaign.reproduce import _ci95, _mean


def test_numbers_over_seeds_are_means_with_a_95_percent_interval() -> None:
    per_seed = [{"all": {"J": 1.0, "e": [1.0, 10.0]}}, {"all": {"J": 3.0, "e": [3.0, 10.0]}}]
    mean = _mean(per_seed)
    assert mean["all"]["J"] == 2.0 and mean["all"]["e"] == [2.0, 10.0]
    ci = _ci95(per_seed)
    half = 1.96 * 2**0.5 / 2**0.5  # sd of (1, 3) is sqrt 2; n = 2
    assert ci["all"]["J"] == pytest.approx([2.0 - half, 2.0 + half])
    assert ci["all"]["e"] == [pytest.approx([2.0 - half, 10.0]), pytest.approx([2.0 + half, 10.0])]


def test_a_value_missing_in_one_seed_gives_no_mean() -> None:
    assert _mean([{"all": {"J": 1.0}}, {"all": {"J": None}}])["all"]["J"] is None
