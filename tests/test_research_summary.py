"""research/presets/summary.py, the script behind the README's results table and
research/ppo.md's tables: checked on hand-made run folders whose numbers are known, and the
README's table against what the script prints from the committed results."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from uavpath.experiments import paper

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = [f"E{i}" for i in range(1, 9)]


@pytest.fixture(scope="module")
def summary():
    spec = importlib.util.spec_from_file_location("summary", ROOT / "research/presets/summary.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_run(folder: Path, name: str, sr: list[float], cr: float = 1.0) -> Path:
    run = folder / name
    run.mkdir(parents=True)
    scenarios = {e: {"SR": v, "CR": cr} for e, v in zip(SCENARIOS, sr, strict=True)}
    (run / "eval.json").write_text(json.dumps({"scenarios": scenarios}))
    return run


def test_goals_are_read_from_the_committed_seen_baseline(summary):
    seen = json.loads((ROOT / "docs/results/baselines/seen.json").read_text())["scenarios"]
    for e in SCENARIOS[:4]:
        assert summary.GOALS[e] == 95.0
    for e in SCENARIOS[4:]:  # issue 31: 0.95 x seen where seen is below 94.7 %, else 90 %
        expected = 90.0 if seen[e]["SR"] >= 94.7 else 0.95 * seen[e]["SR"]
        assert summary.GOALS[e] == pytest.approx(expected)


def test_per_preset_mean_worst_seed_and_seeds_above_itd3(summary, tmp_path):
    itd3 = np.array([paper.PUBLISHED["itd3"][e]["SR"] for e in SCENARIOS])
    above = list(itd3 + 5.0)  # above I-TD3 everywhere
    below_on_e8 = [*above[:7], itd3[7] - 1.0]
    write_run(tmp_path, "ppo-x-s0", above)
    write_run(tmp_path, "ppo-x-s3", below_on_e8)
    runs = summary.load(tmp_path)
    assert sorted(runs["ppo-x"]) == [0, 3]
    text = "\n".join(summary.per_preset("ppo-x", runs["ppo-x"]))
    mean_row = next(line for line in text.splitlines() if line.startswith("| SR mean"))
    cells = [float(c) for c in mean_row.strip("|").split("|")[1:]]
    expected = (np.array(above) + np.array(below_on_e8)) / 2
    np.testing.assert_allclose(cells[:8], expected, atol=0.051)
    worst_row = next(line for line in text.splitlines() if line.startswith("| SR worst seed"))
    assert float(worst_row.strip("|").split("|")[8]) == pytest.approx(itd3[7] - 1.0, abs=0.051)
    assert "Seeds above the paper's I-TD3 on every scenario: 1 of 2 (0)." in text


def test_ablation_and_sac_small_tables_pair_the_same_seeds(summary, tmp_path):
    base = [99.0, 98.0, 97.0, 96.0, 98.0, 90.0, 98.0, 76.0]
    for seed in (0, 1, 2):
        write_run(tmp_path, f"sac-small-s{seed}", base)
        write_run(tmp_path, f"ppo-s{seed}", [v - 1.0 for v in base])  # 1 point below everywhere
    write_run(tmp_path, "ppo-s7", [0.0] * 8)  # no sac-small seed 7: paired on nothing
    runs = summary.load(tmp_path)
    rows = [line for line in summary.ablations(runs) if line.startswith("| ppo |")]
    assert len(rows) == 1 and "| sac-small | 0, 1, 2 |" in rows[0]
    assert rows[0].endswith("| -1.0 [-1.0, -1.0] |")
    paired = [line for line in summary.against_sac_small(runs) if line.startswith("| ppo |")]
    assert [line.split("|")[2].strip() for line in paired] == ["0", "1", "2"]
    assert all(line.rstrip(" |").endswith("-1.00") for line in paired)
    assert all("| 89.00 | -1.00 | 75.00 | -1.00 |" in line for line in paired)


def test_training_table_shows_rates_wall_selection_and_a_late_collapse(summary, tmp_path):
    run = tmp_path / "ppo-x-s0"
    run.mkdir()
    # chunks of 1 M env steps: a compiling first chunk at 100/s, then 1000, 2000 and 4000/s
    rates = [100.0, 1000.0, 2000.0, 4000.0]
    metrics = [{"env_step": 1_000_000 * (i + 1), "env_steps_per_s": r, "entropy": 1.5 - i,
                "approx_kl": 0.01 * (i + 1)} for i, r in enumerate(rates)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(m) + "\n" for m in metrics))
    validations = [{"env_step": 2_000_000, "score": [90.0, 40.0]},
                   {"env_step": 3_000_000, "score": [93.0, 45.0], "best": True},
                   {"env_step": 4_000_000, "score": [70.0, 30.0]}]  # fell apart after the selection
    (run / "validation.jsonl").write_text("".join(json.dumps(v) + "\n" for v in validations))
    row = next(line for line in summary.training(tmp_path) if line.startswith("| ppo-x-s0 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    wall_min = (10_000 + 1000 + 500 + 250) / 60  # each chunk's 1 M steps at its rate, compiling one included
    assert cells == ["ppo-x-s0", "4,000,000", "2,000", "1,000–4,000", f"{wall_min:.1f}", "3.0 M",
                     "93.0 / 70.0", "-1.50", "0.0400"]


def test_the_readme_table_is_what_the_script_prints_from_the_committed_results(summary, monkeypatch):
    monkeypatch.chdir(ROOT)
    table = "\n".join(summary.readme_table(ROOT))
    assert table in (ROOT / "README.md").read_text(), (
        "README.md's results table differs from `python research/presets/summary.py --readme`")
