"""Claim checks: outcomes of comparisons against the paper's direction, rate checks, verdicts."""

from __future__ import annotations

import pytest

from experiments.claims import Check, Claim, RateCheck, judge, verdict
from experiments.stats import compare


def _records(metric: str, a: list[float], b: list[float]) -> list[dict]:
    return [{"method": "sm2ith", metric: v} for v in a] + [{"method": "cvmm", metric: v} for v in b]


def test_judge_directional_claims():
    lower = compare([1, 2, 3, 4, 5], [6, 7, 8, 9, 10])
    assert judge(lower, "lower") == "yes"
    assert judge(lower, "higher") == "no"
    assert judge(lower, "significantly lower") == "yes"  # p = 0.008
    barely = compare([1, 2, 3, 4, 5], [1, 2, 3, 4, 5.1])  # delta -0.04: right sign, negligible
    assert judge(barely, "lower") == "weak"


def test_judge_significance_needs_a_small_p():
    few = compare([1.0, 2.0], [3.0, 4.0])  # delta -1, but two runs a side cannot reach p < 0.05
    assert judge(few, "lower") == "yes"
    assert judge(few, "significantly lower") == "weak"


def test_judge_similar_and_missing_data():
    same = compare([1, 2, 3, 4, 5], [1.5, 2.5, 3.5, 4.5, 2.0])
    assert judge(same, "similar") == "yes"
    assert judge(compare([1, 2, 3, 4, 5], [11, 12, 13, 14, 15]), "similar") == "no"
    assert judge(compare([0.0, 0.0], [0.0, 0.0]), "similar") == "yes"  # all tied
    assert judge(compare([0.0, 0.0], [0.0, 0.0]), "lower") == "no"
    assert judge(compare([], [1.0]), "lower") == "n/a"


def test_check_selects_its_groups():
    check = Check("x", "nav_time_s", {"method": "sm2ith"}, {"method": "cvmm"}, "lower")
    result = check.evaluate(_records("nav_time_s", [10, 11, 12], [20, 21, 22]))
    assert result.outcome == "yes" and result.comparison.n_a == 3
    with pytest.raises(ValueError, match="expect"):
        Check("x", "m", {}, {}, "smaller")


def test_rate_check_and_verdicts():
    records = [{"collisions": 0}, {"collisions": 0}, {"collisions": 1}]
    check = RateCheck("no collisions", {}, lambda r: r["collisions"] == 0)
    res = check.evaluate(records)
    assert (res.hits, res.total, res.outcome) == (2, 3, "no")
    assert RateCheck("x", {"method": "none"}, lambda r: True).evaluate(records).outcome == "n/a"
    assert verdict(["yes", "yes"]) == "reproduced"
    assert verdict(["no", "weak"]) == "not reproduced"
    assert verdict(["yes", "no"]) == "partly reproduced (1 of 2 checks)"
    assert verdict(["yes", "n/a"]) == "partly reproduced (1 of 2 checks)"
    assert verdict(["n/a"]) == "not tested (no data)"


def test_claim_evaluates_all_its_checks():
    claim = Claim("Z1", "SM2ITH is faster", "nowhere", [
        Check("fast", "nav_time_s", {"method": "sm2ith"}, {"method": "cvmm"}, "lower"),
        RateCheck("all done", {}, lambda r: True)])
    result = claim.evaluate(_records("nav_time_s", [1, 2, 3], [4, 5, 6]))
    assert result.verdict == "reproduced" and len(result.results) == 2


def test_a_difference_below_the_checks_minimum_is_only_weak():
    records = _records("retreat_m", [2.200], [2.208])  # 8 mm less: Cliff's delta -1, but it does not matter
    check = Check("x", "retreat_m", {"method": "sm2ith"}, {"method": "cvmm"}, "lower", min_difference=0.05)
    assert check.evaluate(records).outcome == "weak"
    assert Check("x", "retreat_m", {"method": "sm2ith"}, {"method": "cvmm"}, "lower").evaluate(records).outcome == "yes"
    clear = _records("retreat_m", [1.0], [2.0])
    assert check.evaluate(clear).outcome == "yes"
    with pytest.raises(ValueError, match="min_difference"):
        Check("x", "retreat_m", {}, {}, "lower", min_difference=-1.0)
