"""Seed-level statistics on tables small enough to compute by hand."""

import numpy as np
import pytest

from safeperc.rl import stats


def test_t_quantiles_match_the_printed_table():
    # Student's t, 0.975 quantile (any statistics table): df 1, 2, 4, 10, 30
    for df, q in ((1, 12.7062), (2, 4.3027), (4, 2.7764), (10, 2.2281), (30, 2.0423)):
        assert stats.t_quantile(0.975, df) == pytest.approx(q, abs=1e-4)
    with pytest.raises(ValueError):
        stats.t_quantile(0.2, 3)


def test_t_interval_of_one_two_three():
    # mean 2, sd 1, half-width 4.3027 / sqrt(3) = 2.4841
    est, lo, hi = stats.t_interval([1.0, 2.0, 3.0])
    assert (est, lo, hi) == pytest.approx((2.0, -0.4841, 4.4841), abs=1e-4)
    est, lo, hi = stats.t_interval([5.0])
    assert est == 5.0 and np.isnan(lo) and np.isnan(hi), "one seed has no seed-level interval"


def test_the_issue_per_seed_differences_do_not_exclude_zero():
    # issue 14: rb - pc per seed at fog 20 was -108, -18, -78: mean -68, sd 45, half 4.3027 * 45 / sqrt(3)
    est, lo, hi = stats.t_interval([-108.0, -18.0, -78.0])
    assert est == pytest.approx(-68.0)
    assert lo == pytest.approx(-68 - 4.302653 * 45.8258 / np.sqrt(3), abs=1e-3)
    assert lo < 0 < hi


def test_welch_against_a_one_model_arm_is_the_one_sample_interval():
    est, lo, hi = stats.welch_interval([3.0, 4.0, 5.0], [2.0])
    assert (est, lo, hi) == pytest.approx(stats.t_interval([1.0, 2.0, 3.0]))
    # two arms of two seeds each: diff 2, variances 0.5/2 + 0.5/2 = 0.5, Welch df = 0.25 / (2 * 0.0625) = 2
    est, lo, hi = stats.welch_interval([3.0, 4.0], [1.0, 2.0])
    assert est == pytest.approx(2.0)
    assert hi - est == pytest.approx(4.302653 * np.sqrt(0.5), abs=1e-4)


def test_two_level_bootstrap_resamples_seeds():
    # two seeds whose episodes are constant: resampled means are 0, 1, 2 (prob 1/4, 1/2, 1/4) -> [0, 2]
    x = np.array([[0.0, 0.0, 0.0], [2.0, 2.0, 2.0]])
    draws = stats.bootstrap_draws({"a": 2}, 3, n_boot=4000, seed=1)
    boots = stats.resampled_means(x, np.ones_like(x), draws.seeds["a"], draws.episodes)
    assert set(np.unique(boots)) == {0.0, 1.0, 2.0}
    assert stats.percentile(boots) == (0.0, 2.0)


def test_two_level_bootstrap_resamples_episodes_within_a_seed():
    # one seed, episodes 0 and 4: resampled means are 0, 2, 4 -> [0, 4]
    x = np.array([[0.0, 4.0]])
    draws = stats.bootstrap_draws({"a": 1}, 2, n_boot=4000, seed=2)
    boots = stats.resampled_means(x, np.ones_like(x), draws.seeds["a"], draws.episodes)
    assert set(np.unique(boots)) == {0.0, 2.0, 4.0} and stats.percentile(boots) == (0.0, 4.0)


def _cell(arm, seed, values, fog=40.0, collided=None, extra=None):
    recs = []
    for e, v in enumerate(values):
        rec = {"episode": e, "family": "lead_brake" if e % 2 == 0 else "empty_road", "totals": [v, 0.0],
               "collided": bool(collided[e]) if collided is not None else False, "impact_speed": 2.0,
               "distance": 10.0 * (1 + seed), "mean_speed": 1.0, "prio_hit": 1, "prio_total": 2,
               "prio_pred_hit": 1, "prio_pred": 1, "other_hit": 0, "other_total": 1, "other_pred_hit": 0,
               "other_pred": 0}
        rec.update(extra or {})
        recs.append(rec)
    return {"arm": arm, "seed": seed, "fog": fog, "name": f"{arm}_s{seed}", "rule_names": ["r1", "r2"],
            "episodes": recs}


def test_episodes_are_paired_across_arms():
    """b = a + 1 on every episode, seeds identical: the paired difference is exactly 1 in every resample,
    although the episodes vary by 100 (an unpaired bootstrap would give a wide interval)."""
    a = [0.0, 100.0, 50.0, 7.0]
    b = [v + 1 for v in a]
    cells = [_cell("pc", s, b) for s in (0, 1)] + [_cell("rb", s, a) for s in (0, 1)]
    out = stats.summarize_cells(cells, n_boot=500)
    pair = out["fog"]["40"]["pairs"]["rb-pc"]["total"]
    assert pair["diff"] == pytest.approx(-1.0) and pair["diff_ci"] == pytest.approx([-1.0, -1.0])
    assert pair["diff_t_ci"] == pytest.approx([-1.0, -1.0])  # no seed variance at all
    assert pair["ratio"] == pytest.approx(157.0 / 161.0)


def test_summary_of_a_hand_table():
    """pc seeds: totals 2 and 4 on every episode; rb: 1 and 1. By hand: pc 3, rb 1, ratio rb/pc 1/3,
    rb's seed-level t-interval [1, 1], pc's 3 +- 12.706 * 1; collision rate of pc 1/2 (episodes 0, 2 of 4)."""
    pc = [_cell("pc", 0, [2.0] * 4, collided=[1, 0, 1, 0]), _cell("pc", 1, [4.0] * 4, collided=[1, 0, 1, 0])]
    rb = [_cell("rb", 0, [1.0] * 4), _cell("rb", 1, [1.0] * 4)]
    pre = [_cell("pretrained", -1, [6.0, 6.0, 6.0, 6.0])]
    out = stats.summarize_cells(pc + rb + pre, n_boot=2000)
    arms = out["fog"]["40"]["arms"]
    assert arms["pc"]["total"]["est"] == 3.0 and arms["rb"]["total"]["est"] == 1.0
    assert arms["pc"]["total"]["ci"] == [2.0, 4.0]
    assert arms["pc"]["total"]["t_ci"] == pytest.approx([3 - 12.7062, 3 + 12.7062], abs=1e-3)
    assert arms["rb"]["total"]["t_ci"] == [1.0, 1.0]
    assert arms["pretrained"]["seeds"] == 1 and arms["pretrained"]["total"]["t_ci"] == [None, None]
    assert arms["pc"]["collision_rate"]["est"] == 0.5
    assert arms["pc"]["impact_speed"]["est"] == 2.0, "mean over the colliding episodes only"
    assert arms["rb"]["impact_speed"]["est"] is None, "no collision: no impact speed"
    assert arms["pc"]["prioritized_recall"]["est"] == 0.5 and arms["pc"]["prioritized_precision"]["est"] == 1.0
    assert arms["pc"]["non_prioritized_precision"]["est"] is None, "no box: precision undefined, not 0"
    assert arms["pc"]["distance"]["est"] == 15.0 and arms["pc"]["r1"]["est"] == 3.0
    pair = out["fog"]["40"]["pairs"]["rb-pc"]["total"]
    assert pair["ratio"] == pytest.approx(1 / 3)
    # resampled pc means are 2, 3 or 4: rb / pc in {1/2, 1/3, 1/4}
    assert pair["ratio_ci"] == pytest.approx([0.25, 0.5])
    contract = stats.contract_json(out)
    assert contract == {"fog": {"40": {
        "arms": {"pretrained": {"total": 6.0, "total_ci": [6.0, 6.0], "seeds": 1, "collision_rate": 0.0},
                 "pc": {"total": 3.0, "total_ci": [2.0, 4.0], "seeds": 2, "collision_rate": 0.5},
                 "rb": {"total": 1.0, "total_ci": [1.0, 1.0], "seeds": 2, "collision_rate": 0.0}},
        "pairs": contract["fog"]["40"]["pairs"]}}}
    assert set(contract["fog"]["40"]["pairs"]) == {"pretrained-pc", "pretrained-rb", "pc-pretrained", "pc-rb",
                                                   "rb-pretrained", "rb-pc"}
    assert contract["fog"]["40"]["pairs"]["rb-pretrained"] == {"ratio": pytest.approx(1 / 6),
                                                               "ratio_ci": pytest.approx([1 / 6, 1 / 6])}


def test_cells_over_different_episodes_are_refused():
    cells = [_cell("pc", 0, [1.0, 2.0]), _cell("rb", 0, [1.0, 2.0, 3.0])]
    with pytest.raises(ValueError, match="same episodes"):
        stats.summarize_cells(cells, n_boot=10)
