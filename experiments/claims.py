"""The paper's claims as checks on the per-run records, and how the simulation's data answer them.

A :class:`Claim` holds one or more :class:`Check`: group A against group B on one metric, with the
direction the paper reports (``lower``, ``higher``, ``significantly lower``, ``similar``), or a
:class:`RateCheck`: the share of runs of a group meeting a condition. Each check gives an outcome:

- ``yes``: the difference of medians has the paper's sign and Cliff's δ agrees at least "small"
  (|δ| ≥ 0.147); for ``significantly ...`` also Mann–Whitney p < 0.05; for ``similar``: no significant
  difference (p ≥ 0.05; with too few runs for the test, or all values tied, |δ| < 0.33);
- ``weak``: the paper's direction, but negligible (or, for a significance claim, not significant; or
  a difference of medians below the check's ``min_difference``, too small to matter in practice);
- ``no``: the opposite direction (or, for ``similar``, a significant / large difference);
- ``n/a``: a group has no data (e.g. every run of it failed).

A claim is *reproduced* when all its checks say yes, *not reproduced* when none does, else *partly*.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from experiments.stats import Comparison, compare, delta_magnitude
from experiments.table import select, values

SIGNIFICANCE = 0.05
NEGLIGIBLE = 0.147
SIMILAR_MAX = 0.33
EXPECTATIONS = ("lower", "higher", "significantly lower", "significantly higher", "similar")


@dataclass(frozen=True)
class Check:
    """Group ``a`` against group ``b`` on ``metric``; the paper says ``a`` is ``expect`` than ``b``."""

    label: str
    metric: str
    a: dict[str, Any]
    b: dict[str, Any]
    expect: str
    min_difference: float = 0.0  # in the metric's unit: a smaller difference of medians is only ``weak``

    def __post_init__(self) -> None:
        if self.expect not in EXPECTATIONS:
            raise ValueError(f"expect {self.expect!r}: choose from {EXPECTATIONS}")
        if not (self.min_difference >= 0 and math.isfinite(self.min_difference)):
            raise ValueError(f"min_difference {self.min_difference!r}: must be finite and >= 0")

    def evaluate(self, records: list[dict[str, Any]]) -> CheckResult:
        cmp = compare(values(select(records, **self.a), self.metric), values(select(records, **self.b), self.metric))
        outcome = judge(cmp, self.expect)
        if outcome == "yes" and self.expect != "similar" and abs(cmp.median_diff) < self.min_difference:
            outcome = "weak"
        return CheckResult(self, cmp, outcome)


@dataclass(frozen=True)
class RateCheck:
    """The share of runs matching ``where`` for which ``ok(record)`` holds must be ≥ ``at_least``."""

    label: str
    where: dict[str, Any]
    ok: Callable[[dict[str, Any]], bool]
    at_least: float = 1.0
    describe: str = ""

    def evaluate(self, records: list[dict[str, Any]]) -> RateResult:
        group = select(records, **self.where)
        hits = sum(1 for r in group if self.ok(r))
        if not group:
            return RateResult(self, 0, 0, "n/a")
        return RateResult(self, hits, len(group), "yes" if hits / len(group) >= self.at_least - 1e-12 else "no")


@dataclass(frozen=True)
class CheckResult:
    check: Check
    comparison: Comparison
    outcome: str


@dataclass(frozen=True)
class RateResult:
    check: RateCheck
    hits: int
    total: int
    outcome: str


def judge(cmp: Comparison, expect: str) -> str:
    """The outcome of a comparison against what the paper reports (see the module docstring)."""
    if not cmp.enough or math.isnan(cmp.delta):
        return "n/a"
    if expect == "similar":
        if not math.isnan(cmp.p_value):
            return "yes" if cmp.p_value >= SIGNIFICANCE else "no"
        return "yes" if abs(cmp.delta) < SIMILAR_MAX else "no"  # too few runs for a test (or all tied)
    sign = -1.0 if expect.endswith("lower") else 1.0
    diff, delta = sign * cmp.median_diff, sign * cmp.delta  # > 0: the paper's direction
    strong = diff > 0 and delta >= NEGLIGIBLE
    if not strong and not ((diff >= 0 and delta > 0) or (diff > 0 and delta >= 0)):
        return "no"
    if expect.startswith("significantly"):
        significant = not math.isnan(cmp.p_value) and cmp.p_value < SIGNIFICANCE
        return "yes" if strong and significant else "weak"
    return "yes" if strong else "weak"


@dataclass(frozen=True)
class Claim:
    """A statement of the paper and the checks that test it."""

    ident: str
    text: str
    source: str  # where in the paper
    checks: Sequence[Check | RateCheck] = field(default_factory=tuple)
    note: str = ""

    def evaluate(self, records: list[dict[str, Any]]) -> ClaimResult:
        results = [c.evaluate(records) for c in self.checks]
        return ClaimResult(self, results, verdict([r.outcome for r in results]))


@dataclass(frozen=True)
class ClaimResult:
    claim: Claim
    results: list[CheckResult | RateResult]
    verdict: str


def verdict(outcomes: Sequence[str]) -> str:
    """``reproduced`` | ``partly reproduced (k of n)`` | ``not reproduced`` | ``not tested (no data)``."""
    tested = [o for o in outcomes if o != "n/a"]
    if not tested:
        return "not tested (no data)"
    yes = sum(o == "yes" for o in tested)
    if yes == len(tested) and len(tested) == len(outcomes):
        return "reproduced"
    if yes == 0:
        return "not reproduced"
    return f"partly reproduced ({yes} of {len(outcomes)} checks)"


# ------------------------------------------------------------------ rendering
def _num(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def render(result: ClaimResult, name_a: Callable[[dict[str, Any]], str] | None = None) -> list[str]:
    """Markdown lines for one claim: the statement, the verdict, a table of its checks."""
    c = result.claim
    lines = [f"### {c.ident}. {c.text}", "", f"*Paper: {c.source}.* **Simulation: {result.verdict}.**", ""]
    comparisons = [r for r in result.results if isinstance(r, CheckResult)]
    rates = [r for r in result.results if isinstance(r, RateResult)]
    if comparisons:
        lines += ["| check | metric | n (A/B) | median A | median B | Δ median (A−B) | Cliff's δ | p (MWU) | outcome |",
                  "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in comparisons:
            m = r.comparison
            lines.append(f"| {r.check.label} | {r.check.metric} | {m.n_a}/{m.n_b} | {_num(m.median_a)} | "
                         f"{_num(m.median_b)} | {_num(m.median_diff)} | {_num(m.delta, 2)} ({delta_magnitude(m.delta)}) "
                         f"| {_num(m.p_value, 2)} | {r.outcome} |")  # fmt: skip
        lines.append("")
    if rates:
        lines += ["| check | runs meeting it | required | outcome |", "|---|---|---|---|"]
        for r in rates:
            lines.append(f"| {r.check.label} | {r.hits}/{r.total} | ≥ {r.check.at_least:.0%} | {r.outcome} |")
        lines.append("")
    if c.note:
        lines += [c.note, ""]
    return lines
