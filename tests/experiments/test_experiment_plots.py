"""Study A's figures draw the weighted sum once per weight ratio, beside SM²ITH."""

from __future__ import annotations

from experiments.plots import METHOD_COLORS, METHOD_LABELS, by_weight_ratio


def test_weighted_runs_are_named_by_their_ratio_lowest_first():
    records = [{"method": "sm2ith", "weight_ratio": None}, {"method": "weighted", "weight_ratio": 100.0},
               {"method": "weighted", "weight_ratio": 3.0}, {"method": "weighted", "weight_ratio": 10.0}]  # fmt: skip
    named, methods = by_weight_ratio(records)
    assert methods == ("sm2ith", "weighted 3:1", "weighted 10:1", "weighted 100:1")
    assert [r["method"] for r in named] == ["sm2ith", "weighted 100:1", "weighted 3:1", "weighted 10:1"]
    assert records[1]["method"] == "weighted"  # the caller's records are left as they were
    assert len({METHOD_COLORS[m] for m in methods}) == 4 and METHOD_LABELS["weighted 10:1"] == "Weighted 10:1"
    assert by_weight_ratio([{"method": "sm2ith"}])[1] == ("sm2ith", "weighted")  # no ratio recorded: one box
