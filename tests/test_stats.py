"""The report's success statistics: Wilson intervals and the bootstrap of a difference."""

import numpy as np
import pytest

from gap_rl.grid.stats import bootstrap_difference, wilson_interval


def test_wilson_interval_matches_hand_computed_values():
    # 13 of 20: centre (0.65 + 1.96^2 / 40) / (1 + 1.96^2 / 20), half-width from the score formula
    lo, hi = wilson_interval(13, 20)
    assert lo == pytest.approx(0.4329, abs=1e-4) and hi == pytest.approx(0.8188, abs=1e-4)
    assert wilson_interval(0, 40)[0] == 0.0 and 0.08 < wilson_interval(0, 40)[1] < 0.09
    assert wilson_interval(40, 40)[1] == 1.0
    with pytest.raises(ValueError, match="n=0"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="outside"):
        wilson_interval(5, 4)


def _runs(rng, rates, episodes):
    return [list(rng.random(episodes) < r) for r in rates]


def test_difference_interval_covers_the_truth_and_shrinks_with_episodes():
    rng = np.random.default_rng(1)
    small = bootstrap_difference(_runs(rng, [0.7] * 3, 20), _runs(rng, [0.5] * 3, 20), draws=4000)
    large = bootstrap_difference(_runs(rng, [0.7] * 3, 400), _runs(rng, [0.5] * 3, 400), draws=4000)
    for d in (small, large):
        assert d["low"] < d["difference"] < d["high"] and not d["paired"]
    assert large["low"] < 0.2 < large["high"]
    assert (large["high"] - large["low"]) < 0.5 * (small["high"] - small["low"])


def test_paired_bootstrap_cancels_what_both_methods_share():
    """Episodes that both methods find easy or hard: pairing removes that spread."""
    rng = np.random.default_rng(0)
    easy = rng.random((3, 40)) < 0.6  # per seed and episode, shared by both methods
    a = [list(row) for row in easy]
    b = [list(row & (rng.random(40) < 0.85)) for row in easy]  # b fails some of a's successes
    paired = bootstrap_difference(a, b, paired=True, draws=4000)
    unpaired = bootstrap_difference(a, b, draws=4000)
    assert paired["paired"] and paired["difference"] == unpaired["difference"] > 0
    assert paired["low"] > 0  # b never beats a on an episode: the paired interval sees it
    assert (paired["high"] - paired["low"]) < 0.6 * (unpaired["high"] - unpaired["low"])
    again = bootstrap_difference(a, b, paired=True, draws=4000)
    assert again == paired  # seeded


def test_paired_bootstrap_needs_matching_seeds_and_episodes():
    with pytest.raises(ValueError, match=r"same episodes per seed, got \[4, 4, 4\] and \[5, 5, 5\]"):
        bootstrap_difference([[True] * 4] * 3, [[True] * 5] * 3, paired=True)


def test_paired_bootstrap_pools_seeds_with_different_numbers_of_episodes():
    """A seed not yet topped up (20 episodes beside others' 60) still pairs episode by episode."""
    rng = np.random.default_rng(3)
    lengths = [60, 60, 60, 20]
    easy = [rng.random(n) < 0.5 for n in lengths]
    a = [list(row) for row in easy]
    b = [list(row & (rng.random(len(row)) < 0.7)) for row in easy]  # b never beats a on an episode
    paired = bootstrap_difference(a, b, paired=True, draws=4000)
    unpaired = bootstrap_difference(a, b, draws=4000)
    observed = sum(map(sum, a)) / 200 - sum(map(sum, b)) / 200
    assert paired["difference"] == pytest.approx(observed) and observed > 0
    assert 0 < paired["low"] < observed < paired["high"]
    assert (paired["high"] - paired["low"]) < 0.6 * (unpaired["high"] - unpaired["low"])
    same = bootstrap_difference(a, a, paired=True, draws=1000)
    assert same["low"] == same["high"] == 0.0
