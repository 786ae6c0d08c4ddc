"""The benchmark report: paper numbers, tables, verdicts, self-contained HTML, robustness."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
from fixtures.make_results import build, trial_id, write_benchmark, write_trial

from uavpath.experiments import episodes, paper, report, stats

# itd3 seeds 0-2; ddpg seed 2 fails and td3 seed 2 never finishes.
MAIN = {
    "ddpg": {"E1": [70.0, 72.0, 74.0], "E5": [66.0, 68.0, 70.0]},
    "td3": {"E1": [76.0, 78.0, 80.0], "E5": [72.0, 75.0, 78.0]},
    "itd3": {"E1": [80.0, 84.0, 88.0], "E5": [79.0, 81.0, 83.0]},
}
BIAS = {"ddpg": [3.0, 4.0, 5.0], "td3": [-2.0, -1.5, -1.0], "itd3": [0.5, 0.2, 0.8]}
REPS = 500


@pytest.fixture(scope="module")
def main_report(tmp_path_factory):
    root = build(tmp_path_factory.mktemp("bench") / "results", MAIN, bias=BIAS,
                 failed=[("ddpg", 2)], unfinished=[("td3", 2)])
    md, page = report.write(root, reps=REPS)
    return root, md.read_text(), page.read_text()


def tables(md: str, first_header: str) -> list[tuple[list[str], list[list[str]]]]:
    """Header and rows of each markdown table whose first header cell starts with ``first_header``."""
    cells = lambda s: [c.strip().replace("**", "") for c in s.strip().strip("|").split(" | ")]  # noqa: E731
    lines, found = md.splitlines(), []
    for i, line in enumerate(lines):
        if line.startswith(f"| {first_header}"):
            rows = []
            for row in lines[i + 2:]:
                if not row.startswith("|"):
                    break
                rows.append(cells(row))
            found.append((cells(line), rows))
    assert found, f"no table starting with {first_header!r}"
    return found


def cell(md: str, first_header: str, row: str, column: str) -> str:
    """The cell in ``row`` (its first cell) and ``column`` (its header) of the first such table."""
    for header, rows in tables(md, first_header):
        for r in rows if column in header else []:
            if r[0] == row:
                return r[header.index(column)]
    raise AssertionError(f"no row {row!r} in a table starting with {first_header!r}")


def verdict_row(md: str, claim_id: str) -> str:
    return next(line for line in md.splitlines() if line.startswith(f"| `{claim_id}`"))


def interval_of(text: str) -> tuple[float, float, float]:
    m = re.fullmatch(r"([-+]?\d+\.\d+) \[([-+]?\d+\.\d+), ([-+]?\d+\.\d+)\]", text)
    assert m, text
    return tuple(float(v) for v in m.groups())


# --------------------------------------------------------------------------- paper.py


def test_paper_numbers_match_the_published_tables():
    assert paper.TABLE2["itd3"]["E1"]["SR"] == 82.55
    assert paper.TABLE3["ddpg"]["E8"]["CR"] == 24.9
    assert paper.TABLE2["td3"]["E4"] == {"AR": -12.53, "LR": 6.95, "CR": 22.0, "SR": 71.05}
    assert paper.TABLE3["sac"]["E7"] == {"AR": -12.13, "LR": 6.6, "CR": 18.55, "SR": 74.85}
    assert paper.published("itd3", "E6")["AR"] == -10.91
    assert paper.published("td3-per", "E1") is None and paper.published("itd3", "E0") is None
    for algo in paper.ALGOS:
        assert set(paper.PUBLISHED[algo]) == set(paper.ENVIRONMENT_I + paper.ENVIRONMENT_II)
        for scenario, row in paper.PUBLISHED[algo].items():  # every episode is a loss, crash or success
            assert row["LR"] + row["CR"] + row["SR"] == pytest.approx(100.0), (algo, scenario)


def test_paper_drops_match_the_numbers_quoted_in_the_text():
    drop = lambda a, s, t: round(paper.published(a, s)["SR"] - paper.published(a, t)["SR"], 2)  # noqa: E731
    assert [drop(a, "E1", "E4") for a in ("itd3", "sac", "ddpg", "td3")] == [6.0, 6.15, 8.4, 10.75]
    assert [drop(a, "E5", "E8") for a in ("ddpg", "sac", "td3")] == [7.9, 6.35, 6.5]
    quote = paper.CLAIMS_BY_ID["smallest-drop-env2"].quote
    assert "7.9%" in quote and "3.25%" in quote  # the text's 3.25 (the table gives 3.15)
    assert {c.id for c in paper.CLAIMS if not c.paper} == {"ablation-mean-target", "ablation-per"}


# --------------------------------------------------------------------------- report files


def test_report_files_and_html_is_self_contained(main_report):
    root, md, page = main_report
    images = re.findall(r"!\[[^\]]*\]\((figures/[^)]+\.png)\)", md)
    assert len(images) >= 6 and all((root / p).is_file() for p in images)
    sources = re.findall(r"""\bsrc\s*=\s*["']([^"']*)""", page)
    assert len(sources) == len(images)
    assert all(s.startswith("data:image/png;base64,") for s in sources)
    assert not re.search(r"<link|<script|href\s*=\s*[\"']?(https?:|//)", page, re.I)
    first = base64.b64decode(sources[0].split(",", 1)[1])
    assert first == (root / images[0]).read_bytes()
    for heading in ("What was run", "Tables 2 and 3", "Aggregate over evaluation scenarios", "Fig. 11",
                    "Time to a good policy", "Q-value bias", "Verdicts on the paper's claims"):
        assert f"## {heading}" in md and heading.replace("'", "&#x27;") in page or heading in page


def test_out_dir_elsewhere(main_report, tmp_path):
    root, _, _ = main_report
    md, page = report.write(root, tmp_path / "rep", reps=50)
    assert md.parent == tmp_path / "rep" and page.is_file()
    assert (tmp_path / "rep" / "figures" / "q_bias.png").is_file()


def test_table_cells_show_our_mean_and_the_papers_number(main_report):
    _, md, _ = main_report
    point, low, high = interval_of(cell(md, "SR", "E1 ours", "I-TD3"))
    assert point == 84.0 and low < 84.0 < high  # mean of 80, 84, 88
    assert cell(md, "SR", "E1 paper", "I-TD3") == format(paper.TABLE2["itd3"]["E1"]["SR"], "g") == "82.55"
    assert interval_of(cell(md, "SR", "E1 ours", "DDPG"))[0] == 71.0  # seed 2 failed: mean of 70, 72
    # td3 seed 2 unfinished: CR = (100 - SR) * 0.75 over SR 72, 75 -> (21 + 18.75) / 2
    assert interval_of(cell(md, "CR", "E5 ours", "TD3"))[0] == 19.9
    assert cell(md, "CR", "E5 paper", "TD3") == "15.25"
    assert interval_of(cell(md, "AR", "E1 ours", "I-TD3"))[0] == -11.6
    assert "Table 3 (Environment II" in md and "E2 ours" not in md  # only evaluated scenarios


def test_header_lists_trials_failures_and_the_commands(main_report):
    root, md, page = main_report
    assert "7 done, 1 failed, 1 not finished (of 9)" in md
    assert "failed `ddpg-E1-s2`: RuntimeError: boom" in md
    assert "failed <code>ddpg-E1-s2</code>: RuntimeError: boom" in page
    assert "not finished `td3-E1-s2`" in md
    assert f"uavpath benchmark bench.toml --out {root}\nuavpath report {root}" in md
    assert "host: testhost" in md and "jax: 0.0-test" in md


def test_aggregate_time_to_threshold_and_bias(main_report):
    _, md, _ = main_report
    point, low, high = interval_of(cell(md, "algorithm", "I-TD3", "mean SR (%)"))
    assert point == 82.5  # mean over E1, E5 of the seed means 84 and 81
    poi = cell(md, "algorithm", "DDPG", "P(I-TD3 > algorithm)")
    assert interval_of(poi)[0] == 1.0  # every I-TD3 run beats every DDPG run
    assert cell(md, "algorithm | seeds reaching", "I-TD3", "seeds reaching SR ≥ 82.55%") == "2 of 3"
    # 84 and 88 pass 82.55 at the last point
    assert cell(md, "algorithm | seeds reaching", "I-TD3", "median env steps") == "5,000"
    bias = cell(md, "algorithm | seeds | bias", "TD3", "bias")
    assert interval_of(bias)[0] == -1.75
    assert "Positive = overestimation" in md


def test_fig11_uses_the_median_itd3_seed_and_small_blocks_are_explained(main_report):
    root, md, _ = main_report
    name = f"fig11_{trial_id('itd3', 1)}_E1.png"  # E1 SR 80, 84, 88: seed 1 is the median
    assert f"figures/{name}" in md
    source = root / "trials" / "itd3-E1-s1" / "trajectory_E1.png"
    assert (root / "figures" / name).read_bytes() == source.read_bytes()
    assert "blocks are 30 episodes" in md  # 150 episodes per seed: too few for 100-episode blocks


# --------------------------------------------------------------------------- verdicts


def separated(high: str, lows: tuple[str, ...]) -> dict:
    sr = {a: {"E1": [50.0, 51.0, 52.0], "E5": [50.0, 51.5, 52.0]} for a in lows}
    sr[high] = {"E1": [90.0, 91.0, 92.0], "E5": [88.0, 89.0, 90.0]}
    return sr


def test_verdicts_hold_and_fail_on_separated_data(tmp_path):
    good = report.load(build(tmp_path / "good", separated("itd3", ("ddpg", "td3")),
                             bias={"itd3": [0.5, 0.6, 0.7], "td3": [-2.0, -2.1, -2.2], "ddpg": [3.0] * 3}))
    bad = report.load(build(tmp_path / "bad", separated("ddpg", ("td3", "itd3")),
                            bias={"itd3": [-3.0, -3.1, -3.2], "td3": [0.5, 0.6, 0.7], "ddpg": [-5.0] * 3}))
    v_good, v_bad = report.verdicts(good, reps=REPS), report.verdicts(bad, reps=REPS)
    for claim in ("highest-sr-env1", "highest-sr-env2", "lowest-cr-env2", "no-underestimation",
                  "no-overestimation"):
        assert v_good[claim].verdict == "holds", claim
        assert v_bad[claim].verdict == "does not hold", claim
    assert v_good["ablation-per"].verdict == "not tested (algorithm td3-per not in this benchmark)"
    # the mean raises the estimate, but TD3 was not underestimating: less accurate, so no
    worse = report.load(build(tmp_path / "worse", separated("itd3", ("ddpg", "td3")),
                              bias={"itd3": [5.0, 5.1, 5.2], "td3": [1.0, 1.1, 1.2], "ddpg": [9.0] * 3}))
    checks = report.verdicts(worse, reps=REPS)["no-underestimation"].checks
    assert [c.verdict for c in checks] == ["holds", "does not hold"]
    assert v_good["sr-declines-env1"].verdict == "not tested (E4 not evaluated)"


def test_verdict_rows_in_the_report(tmp_path):
    root = build(tmp_path / "r", separated("itd3", ("ddpg", "td3")))
    md, _ = report.write(root, reps=REPS)
    row = verdict_row(md.read_text(), "highest-sr-env1")
    assert row.endswith("| **holds** |") and "E1 SR I-TD3 − TD3: +" in row
    assert "(paper +0.75)" in row  # 82.55 - 81.8


def test_overlapping_data_is_not_resolved(tmp_path):
    sr = {"ddpg": {"E1": [60.0, 80.0, 100.0]}, "td3": {"E1": [62.0, 81.0, 99.0]},
          "itd3": {"E1": [61.0, 80.0, 98.0]}}
    v = report.verdicts(report.load(build(tmp_path / "r", sr)), reps=REPS)
    assert v["highest-sr-env1"].verdict == "not resolved at 3 seeds"


def test_declines_smallest_drop_and_ablations(tmp_path):
    def worlds(e1: float, e4: float, e5: float, e8: float) -> dict[str, list[float]]:
        """SR per seed: the easy worlds vary by 0, 1, 2 over seeds and the hard ones by 0, 1.5, 1."""
        return {"E1": [e1, e1 + 1, e1 + 2], "E4": [e4, e4 + 1.5, e4 + 1], "E5": [e5, e5 + 1, e5 + 2],
                "E8": [e8, e8 + 1.5, e8 + 1]}
    sr = {"ddpg": worlds(80, 60, 80, 61), "td3": worlds(80, 62, 81, 60), "itd3": worlds(85, 80, 85, 82),
          "td3-mean": worlds(90, 90, 90, 90), "td3-per": worlds(10, 10, 10, 10)}
    v = report.verdicts(report.load(build(tmp_path / "r", sr)), reps=REPS)
    for claim in ("sr-declines-env1", "sr-declines-env2", "smallest-drop-env1", "smallest-drop-env2",
                  "ablation-mean-target"):
        assert v[claim].verdict == "holds", claim
    assert v["ablation-per"].verdict == "does not hold"
    checks = {c.label: c for c in v["sr-declines-env2"].checks}
    assert checks["DDPG SR(E5) − SR(E8)"].diff.point == pytest.approx(81.0 - (61 + 62.5 + 62) / 3)
    assert checks["DDPG SR(E5) − SR(E8)"].paper == pytest.approx(7.9)


def test_holm_correction_can_undo_an_uncorrected_verdict(tmp_path):
    # E1 separates itd3 from both baselines with p at the bootstrap floor; E5 only just, so its
    # comparisons pass at 5 % alone but not after Holm-Bonferroni over the whole family.
    sr = {"ddpg": {"E1": [50.0, 51.0, 52.0, 53.0], "E5": [54.5, 55.5, 56.5, 57.5]},
          "td3": {"E1": [50.5, 51.5, 52.5, 53.5], "E5": [55.0, 56.0, 57.0, 58.0]},
          "itd3": {"E1": [90.0, 91.0, 92.0, 93.0], "E5": [57.0, 58.0, 59.0, 60.0]}}
    v = report.verdicts(report.load(build(tmp_path / "r", sr)), reps=REPS)
    checks = {c.label: c for t in v.values() for c in t.checks}
    e1, e5 = checks["E1 SR I-TD3 − TD3"], checks["E5 SR I-TD3 − TD3"]
    assert e1.uncorrected == e1.verdict == "holds" and e1.p < 1e-3
    assert e5.uncorrected == "holds" and e5.verdict == "not resolved" and 0.005 < e5.p < 0.05
    family = [c for t in v.values() for c in t.checks if c.p is not None]
    expected = stats.holm(np.array([c.p for c in family]))  # the family is every comparison made
    assert [c.verdict != "not resolved" for c in family] == expected.tolist()
    assert v["highest-sr-env1"].verdict == "holds" and v["highest-sr-env2"].verdict.startswith("not resolved")
    md, _ = report.write(build(tmp_path / "w", sr), reps=REPS)
    text = md.read_text()
    assert f"Holm–Bonferroni at 5% over all {len(family)} comparisons" in text
    assert "(uncorrected: holds; p = " in verdict_row(text, "highest-sr-env2")


def test_learning_curve_shows_the_goal_policy_when_the_benchmark_flew_it(tmp_path):
    root = build(tmp_path / "r", MAIN)
    (root / "baselines").mkdir()
    (root / "baselines" / "goal.json").write_text(json.dumps(
        {"algo": "goal", "scenarios": {"E1": {"SR": 60.9, "CR": 39.1}}}))
    md, _ = report.write(root, reps=REPS)
    assert "straight-line `goal` policy's SR on E1 (60.9%, `baselines/goal.json`)" in md.read_text()
    (root / "baselines" / "goal.json").write_text("{not json")  # unreadable: the line is left out
    md, _ = report.write(root, reps=REPS)
    assert "straight-line `goal` policy" not in md.read_text()


def test_report_regenerates_byte_for_byte(tmp_path):
    root = build(tmp_path / "results", MAIN, bias=BIAS, failed=[("ddpg", 2)], unfinished=[("td3", 2)])
    first = tmp_path / "first"
    report.write(root, first, reps=REPS)
    snapshot = {p.relative_to(first): p.read_bytes() for p in sorted(first.rglob("*")) if p.is_file()}
    assert len(snapshot) > 5  # report.md, report.html and the figures
    report.write(root, first, reps=REPS)  # again, over the committed copy
    again = {p.relative_to(first): p.read_bytes() for p in sorted(first.rglob("*")) if p.is_file()}
    assert again.keys() == snapshot.keys()
    for name, data in snapshot.items():
        assert again[name] == data, name


# --------------------------------------------------------------------------- robustness


def test_one_seed_null_extras_no_curves_no_logs_no_pictures(tmp_path):
    root = tmp_path / "one"
    write_benchmark(root, ["itd3", "td3", "td3-per"], [0], ["E1", "E5"], steps=None, episodes=150)
    write_trial(root, "itd3", 0, {"E1": 85.0, "E5": 80.0}, curve=False, figures=False, extras=False,
                log=False)
    write_trial(root, "td3", 0, {"E1": 75.0, "E5": 70.0}, curve=False, figures=False, extras=False)
    (root / "trials" / "td3-per-E1-s0").mkdir(parents=True)
    (root / "trials" / "td3-per-E1-s0" / "result.json").write_text("{truncated")
    md, page = report.write(root, reps=REPS)
    text = md.read_text()
    assert "84" not in cell(text, "SR", "E1 ours", "I-TD3")
    assert cell(text, "SR", "E1 ours", "I-TD3") == "85.0 (1 seed: no interval)"
    assert "not resolved at 1 seed (1 seed: no interval)" in verdict_row(text, "highest-sr-env1")
    assert "Fig. 11 skipped" in text and "No finished trial recorded a learning curve" in text
    assert "not finished `td3-per-E1-s0` (result.json unreadable" in text
    assert "not tested (no finished trial of td3-per)" in verdict_row(text, "ablation-per")
    assert "No training log for `itd3-E1-s0`" in text
    assert "| I-TD3 | E1 | " in text and "| – | – | – |" in text  # null extras shown as dashes
    assert page.is_file()


def test_training_logs_are_read_compressed_and_a_damaged_one_is_noted(tmp_path):
    root = tmp_path / "gz"
    write_benchmark(root, ["itd3", "td3"], [0], ["E1", "E5"], steps=None, episodes=150)
    for algo in ("itd3", "td3"):  # finished runs keep episodes.csv.gz
        folder = write_trial(root, algo, 0, {"E1": 85.0, "E5": 80.0}, curve=False, figures=False)
        episodes.compress_log(folder / "run")
    packed = root / "trials" / "td3-E1-s0" / "run" / episodes.COMPRESSED_FILE
    packed.write_bytes(packed.read_bytes()[:100])
    text = report.write(root, reps=REPS)[0].read_text()
    assert "Figs. 9 and 10 skipped" not in text  # the itd3 log was read
    assert "No training log for `td3-E1-s0` (DamagedLog)" in text


def test_no_finished_trial_at_all(tmp_path):
    root = tmp_path / "empty"
    write_benchmark(root, ["itd3"], [0, 1], ["E1"])
    md, _ = report.write(root, reps=REPS)
    text = md.read_text()
    assert "0 done, 0 failed, 2 not finished" in text and "not finished `itd3-E1-s1` (not started)" in text
    assert "No finished trial has evaluation results yet." in text
    assert "not tested (no finished trial of I-TD3)" in verdict_row(text, "highest-sr-env1")


def test_missing_benchmark_json_is_a_clear_error(tmp_path):
    with pytest.raises(report.ReportError, match="no benchmark.json"):
        report.write(tmp_path)
    (tmp_path / "benchmark.json").write_text(json.dumps([1, 2]))
    with pytest.raises(report.ReportError, match="benchmark.json: must hold a JSON object, got list"):
        report.load(tmp_path)
