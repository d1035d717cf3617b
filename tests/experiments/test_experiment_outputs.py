"""metrics.csv, the box-plot PNGs and report.md from synthetic per-run records (no stack runs)."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from experiments.report import adversary_note, automatic_notes, claims_a, claims_b
from experiments.scenes import B_YIELD_HORIZON_S
from experiments.suite import finish_study, split_by_study, write_index
from experiments.synthetic import synthetic_records
from experiments.table import read_csv, select, values, write_csv
from experiments.verdicts import evaluate
from services.scene import SCENES_DIR


def test_csv_round_trip_keeps_types_and_missing_values(tmp_path):
    rows = [{"run_id": "r1", "n_h": 2, "success": True, "nav_time_s": 12.5, "retreat_m": None, "status": "done"},
            {"run_id": "r2", "n_h": 3, "success": False, "nav_time_s": math.nan, "extra": "x", "status": "failed: y"}]
    path = tmp_path / "m.csv"
    write_csv(path, rows)
    back = read_csv(path)
    assert back[0]["n_h"] == 2 and back[0]["success"] is True and back[0]["nav_time_s"] == 12.5
    assert back[0]["retreat_m"] is None and back[1]["nav_time_s"] is None and back[1]["extra"] == "x"
    assert path.read_text().splitlines()[0].startswith("study,run_id,task")
    assert values(back, "nav_time_s") == [12.5]
    assert [r["run_id"] for r in select(back, n_h=(2, 3), success=False)] == ["r2"]


def test_monitor_share_is_derived_from_the_interventions_and_steps():
    rows = [{"driver_interventions": 30, "solver_steps": 120}, {"driver_interventions": 5, "solver_steps": 0},
            {"driver_interventions": None, "solver_steps": 10}, {"driver_interventions": 0, "solver_steps": 50}]
    assert values(rows, "monitor_share_pct") == [25.0, 0.0]


def test_monitor_and_fallback_shares_from_the_step_counts_when_a_record_has_them():
    rows = [{"driver_interventions": 3, "solver_steps": 100, "steps_held_by_monitor": 20, "control_steps": 80,
             "fallback_steps": 8}]  # fmt: skip
    assert values(rows, "monitor_share_pct") == [25.0] and values(rows, "fallback_share_pct") == [10.0]


def test_csv_has_a_column_per_step_kind_after_the_solver_columns(tmp_path):
    from experiments.table import STEP_COLUMNS

    assert STEP_COLUMNS == ("steps_solved", "steps_partial", "steps_unconverged", "steps_rescue", "steps_shifted",
                            "steps_brake", "steps_hold")  # fmt: skip
    row = {"run_id": "r", "control_steps": 12, "fallback_steps": 2, "steps_held_by_monitor": 1,
           **dict.fromkeys(STEP_COLUMNS, 0), "steps_solved": 10, "steps_rescue": 2}  # fmt: skip
    write_csv(tmp_path / "m.csv", [row])
    header = (tmp_path / "m.csv").read_text().splitlines()[0].split(",")
    at = header.index("solver_steps")
    assert header[at + 1: at + 12] == ["control_steps", *STEP_COLUMNS, "fallback_steps", "steps_held_by_monitor",
                                       "monitor_time_share"]  # fmt: skip
    assert read_csv(tmp_path / "m.csv")[0]["steps_rescue"] == 2


def test_report_counts_the_steps_of_each_method_by_kind(tmp_path):
    records = synthetic_records(["C"], "full", seed=3)
    for i, r in enumerate(records):
        kinds = {"steps_solved": 100, "steps_partial": 0, "steps_unconverged": 0, "steps_rescue": 4 if
                 r["method"] == "sm2ith" else 0, "steps_shifted": 1, "steps_brake": 0, "steps_hold": 2}
        r |= kinds | {"control_steps": sum(kinds.values()), "fallback_steps": sum(kinds.values()) - 100,
                      "steps_held_by_monitor": 10}  # fmt: skip
    report = finish_study("C", records, tmp_path / "C", preset="full")["report"].read_text()
    section = report.split("## Control steps by what they executed")[1].split("##")[0]
    runs = {m: len(select(records, method=m)) for m in ("sm2ith", "cvmm")}
    assert "| method | runs | steps | solved | partial | unconverged | rescue | shifted | brake | hold |" in section
    n = runs["sm2ith"]
    assert (f"| sm2ith | {n} | {107 * n} | {100 * n} | 0 | 0 | {4 * n} | {n} | 0 | {2 * n} | {7 * n} | 6.5 | "
            f"{10 * n} | 9.3 |") in section, section
    assert "every control step that was not `solved`" in report
    bare = finish_study("C", synthetic_records(["C"], "full", seed=3), tmp_path / "C2", preset="full")
    assert "no per-kind step counts" in bare["report"].read_text()


@pytest.mark.parametrize("study", ["A", "B", "C", "sweep"])
def test_finish_study_writes_csv_figures_and_report(tmp_path, study):
    records = split_by_study(synthetic_records([study], "full", seed=1), [study])[study]
    paths = finish_study(study, records, tmp_path / study, preset="full")
    assert len(read_csv(paths["metrics"])) == len(records)
    pngs = list((tmp_path / study).glob("*.png"))
    assert pngs and all(p.stat().st_size > 10_000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    report = paths["report"].read_text()
    assert "## Verdicts" in report and "Cliff" in report
    for png in pngs:
        assert f"]({png.name})" in report


def test_report_verdicts_follow_the_data(tmp_path):
    agree = split_by_study(synthetic_records(["A", "B"], "full", seed=2, agree=True), ["A", "B"])
    disagree = split_by_study(synthetic_records(["A", "B"], "full", seed=2, agree=False), ["A", "B"])
    for study, claims in (("A", claims_a), ("B", claims_b)):
        good, bad = evaluate(claims, agree[study]), evaluate(claims, disagree[study])
        assert list(good) == list(bad) == ["on", "off"]  # the full preset: both monitor settings
        directional = {"A": ("A3", "A4", "A5"), "B": ("B1", "B3", "B4")}[study]
        for monitor in good:
            good_v = {r.claim.ident: r.verdict for r in good[monitor]}
            bad_v = {r.claim.ident: r.verdict for r in bad[monitor]}
            for ident in directional:
                assert good_v[ident] == "reproduced", (monitor, ident, good_v[ident])
                assert bad_v[ident] != "reproduced", (monitor, ident, bad_v[ident])
    report = finish_study("A", disagree["A"], tmp_path / "A", preset="quick")["report"].read_text()
    assert "not reproduced" in report and "`quick` preset" in report


def test_claims_json_has_every_claim_per_monitor_setting_with_its_numbers(tmp_path):
    records = split_by_study(synthetic_records(["A"], "full", seed=2, agree=True), ["A"])["A"]
    finish_study("A", records, tmp_path / "A", preset="full")
    rows = json.loads((tmp_path / "A" / "claims.json").read_text())
    assert {(r["id"], r["monitor"]) for r in rows} == {(f"A{i}", m) for i in range(1, 7) for m in ("on", "off")}
    a3 = [r for r in rows if r["id"] == "A3" and r["monitor"] == "off"]
    assert len(a3) == 3 and all(r["reproduced"] == "yes" and r["metric"] == "max_ee_error_m" for r in a3)
    assert all(r["sm2ith"] < r["other"] and -1 <= r["effect"] < 0 and 0 <= r["p"] <= 1 for r in a3)
    assert all(r["n"] == [5, 5] for r in a3)  # the weighted runs at the default ratio only
    report = (tmp_path / "A" / "report.md").read_text()
    assert "monitor off (the paper's setting)" in report and "## The weighted sum's weight ratio" in report
    assert "| weighted 3:1 | weighted 10:1 | weighted 100:1 | best ratio |" in report
    table = report.split("## The weighted sum's weight ratio")[1].split("##")[0]
    for task, top, second in (("banner", "mean_ee_error_m", "path_deviation_m"),
                              ("cup", "path_deviation_m", "mean_ee_error_m")):  # both tasks: the trade-off shows
        rows = [line for line in table.splitlines() if line.startswith(f"| {task} | 3 | off |")]
        assert [row.split(" | ")[3] for row in rows] == [top, second], rows
        assert rows[1].endswith("| (second task) |") and not rows[0].endswith("| (second task) |")


def test_report_lists_failed_runs_and_collisions(tmp_path):
    records = synthetic_records(["C"], "full", seed=3)
    records[0] |= {"status": "failed: phase 'to_goal' timed out", "success": False, "ended": True, "nav_time_s": None}
    records[1] |= {"collisions": 2}
    report = finish_study("C", records, tmp_path / "C", preset="full")["report"].read_text()
    assert records[0]["run_id"] in report and "timed out" in report
    assert "No run collides with a person. | not reproduced" in report


def test_index_links_each_study(tmp_path):
    by_study = split_by_study(synthetic_records(["A", "C"], "quick"), ["A", "C"])
    text = write_index(tmp_path, by_study, preset="quick", wall_s=90.0).read_text()
    assert "(A/report.md)" in text and "(C/report.md)" in text and "1.5 min" in text


def test_report_only_rebuilds_from_metrics_csv_and_keeps_the_suite_wall_time(tmp_path, capsys):
    from experiments.cli import main
    from experiments.suite import save_suite

    by_study = split_by_study(synthetic_records(["C"], "quick"), ["C"])
    finish_study("C", by_study["C"], tmp_path / "C", preset="quick")
    (tmp_path / "C" / "report.md").unlink()
    save_suite(tmp_path, preset="quick", wall_s=125.0, studies=["C"], runs=2)
    assert main(["--report-only", "--quick", "--study", "C", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "C" / "report.md").stat().st_size > 1000
    assert "2.1 min" in (tmp_path / "README.md").read_text()
    assert "suite wall time 125 s" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["--report-only", "--study", "A", "--out", str(tmp_path)])  # A was never run there
    assert exc.value.code == 2


def test_identical_paired_runs_are_counted_per_scene_seed_and_monitor():
    from experiments.report import identical_pairs

    def run(method, seed, nav, clearance, monitor="on", **extra):
        return {"method": method, "task": "pick_place", "variant": "", "robot": "stretch3", "n_h": 1, "seed": seed,
                "monitor": monitor, "success": True, "nav_time_s": nav, "min_human_distance_m": clearance} | extra

    records = [run("sm2ith", 0, 30.0, 0.50), run("cvmm", 0, 30.05, 0.502),  # the same run
               run("sm2ith", 1, 30.0, 0.50), run("cvmm", 1, 31.0, 0.50),  # 1 s apart
               run("sm2ith", 2, 30.0, 0.50), run("cvmm", 2, 30.0, 0.40),  # another clearance
               run("sm2ith", 0, 30.0, 0.50, "off"),  # no CVMM run to pair with
               run("weighted", 0, 30.0, 0.50, weight_ratio=3.0)]  # not the default ratio: not a pair
    assert identical_pairs(records, "cvmm") == (1, 3)
    assert identical_pairs(records, "weighted") == (0, 0)


def test_study_notes_describe_the_scenes_as_they_are(tmp_path):
    scene = tmp_path / "adversary.yaml"
    scene.write_text(yaml.safe_dump({"extends": str(SCENES_DIR / "fig8_adversarial.yaml"), "world": {
        "crowd": {"adversary_standoff": 0.35}, "walkers": {"adversary": {"leave_when_unyielding_s": 4.0}}}}))
    note = adversary_note(str(scene))
    assert "stops 0.35 m from its footprint" in note and "has not for 4 s" in note and "30 s after" in note
    assert "stops 0.2 m from its footprint" in adversary_note()  # the stock scene
    (b_note,) = [n for n in automatic_notes("B", []) if "yield late" in n]
    assert f"once a collision is {B_YIELD_HORIZON_S:g} s away" in b_note and "within the robot's 1 s plan" in b_note
