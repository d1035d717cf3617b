"""The paper's claims evaluated per separation-monitor setting, and as the machine-readable ``claims.json``.

Every study runs its cells with the driver's separation monitor on (as deployed) and, in the ``full``
preset, off (the paper's setting, which had no such layer). The claims compare the paper's methods in
one setting at a time, the weighted-sum baseline at its default ratio (:data:`DEFAULT_WEIGHT_RATIO`;
the other ratios are compared in their own table). Records from before the factor existed count as
monitor on.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from experiments.claims import Claim, ClaimResult, CheckResult, RateResult
from experiments.studies import DEFAULT_WEIGHT_RATIO, MONITOR_SETTINGS
from experiments.table import weight_ratio_of

CLAIMS_FILE = "claims.json"


def monitor_of(record: dict[str, Any]) -> str:
    return str(record.get("monitor") or "on")


def at_default_ratio(record: dict[str, Any]) -> bool:
    """Not a weighted run, or one at the default ratio."""
    ratio = weight_ratio_of(record)
    return ratio is None or ratio == DEFAULT_WEIGHT_RATIO


def paper_cells(records: Sequence[dict[str, Any]], monitor: str) -> list[dict[str, Any]]:
    """The runs the claims compare in one monitor setting."""
    return [r for r in records if monitor_of(r) == monitor and at_default_ratio(r)]


def monitors_in(records: Sequence[dict[str, Any]]) -> list[str]:
    present = {monitor_of(r) for r in records}
    return [m for m in MONITOR_SETTINGS if m in present]


def evaluate(claims_for: Callable[[list[dict[str, Any]]], list[Claim]],
             records: Sequence[dict[str, Any]]) -> dict[str, list[ClaimResult]]:
    """Per monitor setting present: every claim's result on that setting's paper cells."""
    out = {}
    for monitor in monitors_in(records):
        cells = paper_cells(records, monitor)
        out[monitor] = [claim.evaluate(cells) for claim in claims_for(cells)]
    return out


def reproduced(verdict: str) -> str:
    """``yes`` | ``partly`` | ``no`` | ``n/a`` from a claim's verdict."""
    if verdict == "reproduced":
        return "yes"
    if verdict.startswith("partly"):
        return "partly"
    return "n/a" if verdict.startswith("not tested") else "no"


def _number(x: Any) -> float | None:
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else round(float(x), 6)


def claim_rows(study: str, by_monitor: dict[str, list[ClaimResult]]) -> list[dict[str, Any]]:
    """One row per check of each claim and monitor setting: the claim's verdict and the check's numbers
    (``sm2ith``/``other``: the two groups' medians, or for a rate check the share meeting it)."""
    rows = []
    for monitor, results in by_monitor.items():
        for result in results:
            base = {"study": study, "id": result.claim.ident, "claim": result.claim.text,
                    "reproduced": reproduced(result.verdict), "verdict": result.verdict, "monitor": monitor}
            for r in result.results:
                if isinstance(r, CheckResult):
                    m = r.comparison
                    rows.append(base | {"check": r.check.label, "metric": r.check.metric, "expect": r.check.expect,
                                        "sm2ith": _number(m.median_a), "other": _number(m.median_b),
                                        "n": [m.n_a, m.n_b], "effect": _number(m.delta), "p": _number(m.p_value),
                                        "outcome": r.outcome})  # fmt: skip
                elif isinstance(r, RateResult):
                    share = r.hits / r.total if r.total else None
                    rows.append(base | {"check": r.check.label, "metric": "share of runs", "expect": f">= {r.check.at_least:g}",
                                        "sm2ith": _number(share), "other": None, "n": [r.total, 0], "effect": None,
                                        "p": None, "outcome": r.outcome})  # fmt: skip
    return rows


def write_claims(out: Path, study: str, by_monitor: dict[str, list[ClaimResult]]) -> Path:
    path = out / CLAIMS_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(claim_rows(study, by_monitor), indent=1, ensure_ascii=False) + "\n")
    return path


def verdict_table(by_monitor: dict[str, list[ClaimResult]]) -> list[str]:
    """Markdown: one row per claim, one column per monitor setting."""
    monitors = list(by_monitor)
    if not monitors:
        return ["No runs.", ""]
    head = ["claim"] + [f"monitor {m}" + (" (the paper's setting)" if m == "off" else " (as deployed)") for m in monitors]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, result in enumerate(by_monitor[monitors[0]]):
        cells = [f"{result.claim.ident}. {result.claim.text}"]
        for m in monitors:
            match = [r for r in by_monitor[m] if r.claim.ident == result.claim.ident]
            cells.append(match[0].verdict if match else "n/a")
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]
