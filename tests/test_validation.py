"""Model selection on validation worlds: selected.npz, validation.jsonl, resume, evaluate's choice."""

from __future__ import annotations

import json
import shutil

import jax
import numpy as np
import pytest

from uavpath import cli
from uavpath.experiments import checkpoint, evaluate, train, validation
from uavpath.validate import ConfigError
from uavpath.world import env as core

TINY = dict(
    algo="td3", scenario="E0,E2", n_envs=2, steps=1800, episodes=None, chunk=150, checkpoint_every=2,
    validate_every=1, validate_episodes=6, progress=False,
    agent={"learning_starts": 300, "hidden": [32, 32], "replay": {"capacity": 2048}},
    env={"max_steps": 60},
)


def tiny(**changes) -> train.RunConfig:
    return train.RunConfig(**{**TINY, **changes})


@pytest.fixture(scope="module")
def validated(tmp_path_factory):
    return train.run(tiny(), out=tmp_path_factory.mktemp("runs") / "validated")


def rows(run_dir):
    return [json.loads(line) for line in (run_dir / validation.VALIDATION_FILE).read_text().splitlines()]


def test_every_validation_is_logged_and_the_best_actor_kept(validated):
    log = rows(validated)
    assert [r["env_step"] for r in log] == list(range(300, 1801, 300))  # every chunk of 2 × 150 steps
    scores = [r["score"] for r in log]
    best = max(range(len(log)), key=lambda i: (scores[i], -i))
    # `best` marks each new best so far, and the last one marked is the best overall
    running = [scores[i] > max(scores[:i], default=[-1.0]) for i in range(len(log))]
    assert [r["best"] for r in log] == running and max(i for i, r in enumerate(log) if r["best"]) == best
    cfg, agent_cfg, agent, meta = evaluate.load_run(validated)
    assert meta["checkpoint"] == "selected" and meta["env_step"] == log[best]["env_step"]
    # Flown again independently on the validation worlds, the kept actor gives its row's figures.
    for name in cfg.scenarios:
        key = evaluate.scenario_key(cfg.seed + validation.VALIDATION_SEED_OFFSET, name)
        acc = evaluate.rollout_episodes(evaluate.Greedy(agent_cfg, agent), core.make_params(name, **cfg.env),
                                        key, cfg.validate_episodes)
        figures = evaluate.summarize(acc)
        assert figures["SR"] == log[best]["SR"][name]
        assert figures["AR"] == pytest.approx(log[best]["AR"][name], abs=1e-5)
    _, _, last, last_meta = evaluate.load_run(validated, "last")
    assert last_meta["checkpoint"] == "last" and last_meta["env_step"] == 1800
    differs = [not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(agent), jax.tree.leaves(last),
                                                        strict=True)]
    assert any(differs) == (best != len(log) - 1)


def test_validation_worlds_are_neither_training_nor_test_worlds():
    for seed in (0, 7):
        keys = {np.asarray(evaluate.scenario_key(seed + offset, "E1")).tobytes()
                for offset in (0, evaluate.EVAL_SEED_OFFSET, validation.VALIDATION_SEED_OFFSET)}
        assert len(keys) == 3
    assert validation.VALIDATION_SEED_OFFSET + train.MAX_SEED < 2**32  # no PRNGKey folding


def test_resume_makes_the_same_validations_and_best(validated, tmp_path):
    first = train.run(tiny(steps=900), out=tmp_path / "split")
    # A crash after a validation the checkpoint does not know: the resume drops it and redoes it.
    with open(first / validation.VALIDATION_FILE, "a") as f:
        stale = {"env_step": 1200, "SR": {}, "AR": {}, "score": [100.0, 0.0], "best": True}
        f.write(json.dumps(stale) + "\n")
    train.run(tiny(), resume=first)
    assert rows(first) == rows(validated)
    a, meta_a = checkpoint.load(first / validation.SELECTED_FILE)
    b, meta_b = checkpoint.load(validated / validation.SELECTED_FILE)
    assert meta_a["validation"] == meta_b["validation"]
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_evaluate_chooses_best_or_last(validated, tmp_path, capsys):
    log = rows(validated)
    best = max(log, key=lambda r: r["score"])
    out = tmp_path / "eval.json"
    command = ["evaluate", str(validated), "--scenarios", "E0", "--episodes", "4", "--json", str(out)]
    assert cli.main(command) == 0
    results = json.loads(out.read_text())
    assert results["checkpoint"] == "selected" and results["env_steps_trained"] == best["env_step"]
    assert cli.main([*command, "--checkpoint", "last"]) == 0
    assert json.loads(out.read_text())["env_steps_trained"] == 1800
    capsys.readouterr()


def test_a_schema_1_run_folder_keeps_its_selected_weights_in_best_npz(validated, tmp_path, capsys):
    """Before schema 2 the model-selected weights were ``best.npz``: they still load (and
    ``--checkpoint selected`` finds them) until a resumed run writes ``selected.npz``."""
    copy = tmp_path / "schema1"
    shutil.copytree(validated, copy)
    (copy / validation.SELECTED_FILE).rename(copy / validation.SCHEMA1_FILE)
    assert validation.selected_path(copy) == copy / validation.SCHEMA1_FILE
    want = evaluate.load_run(validated)
    got = evaluate.load_run(copy, "selected")
    assert got[3]["checkpoint"] == "selected" and got[3]["env_step"] == want[3]["env_step"]
    pairs = zip(jax.tree.leaves(got[2]), jax.tree.leaves(want[2]), strict=True)
    assert all(np.array_equal(a, b) for a, b in pairs)
    shutil.copy(copy / validation.SCHEMA1_FILE, copy / validation.SELECTED_FILE)
    assert validation.selected_path(copy) == copy / validation.SELECTED_FILE


def test_bad_or_missing_best_is_refused(validated, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(validated, copy)
    path = copy / validation.SELECTED_FILE
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(checkpoint.CheckpointError):
        evaluate.load_run(copy)
    assert evaluate.load_run(copy, "last")[3]["checkpoint"] == "last"  # the last weights still load
    # another run's selected.npz (another seed) is named as such
    other = train.run(tiny(seed=1, steps=300), out=tmp_path / "other")
    shutil.copy(other / validation.SELECTED_FILE, path)
    with pytest.raises(checkpoint.CheckpointError, match="another run"):
        evaluate.load_run(copy)
    # --checkpoint selected of a run that never validated: a one-line error, exit status 2
    plain = train.run(tiny(validate_every=0, steps=300), out=tmp_path / "plain")
    assert not (plain / validation.SELECTED_FILE).exists()
    assert not (plain / validation.VALIDATION_FILE).exists()
    assert cli.main(["evaluate", str(plain), "--episodes", "2", "--checkpoint", "selected"]) == 2
    assert "no selected.npz" in capsys.readouterr().err
    assert cli.main(["evaluate", "--policy", "goal", "--checkpoint", "last"]) == 2


@pytest.mark.parametrize(("key", "value"), [("validate_every", -1), ("validate_episodes", 0),
                                            ("validate_every", 1.5)])
def test_bad_validation_settings_are_refused(key, value):
    with pytest.raises(ConfigError, match=key):
        tiny(**{key: value})


def test_validating_does_not_change_what_is_trained(validated, tmp_path):
    plain = train.run(tiny(validate_every=0), out=tmp_path / "plain")
    a, _ = checkpoint.load(plain / checkpoint.CHECKPOINT_FILE)
    b, _ = checkpoint.load(validated / checkpoint.CHECKPOINT_FILE)
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_until_stops_after_the_chunk_it_names_with_a_checkpoint(validated, tmp_path):
    seen = []

    def until(env_step, log):
        seen.append((env_step, [r["env_step"] for r in log]))
        return env_step >= 900

    stopped = train.run(tiny(), out=tmp_path / "stopped", until=until)
    # called after every chunk of 2 x 150 env steps, after that chunk's validation
    assert seen == [(300, [300]), (600, [300, 600]), (900, [300, 600, 900])]
    assert checkpoint.metadata(stopped / checkpoint.CHECKPOINT_FILE)["env_step"] == 900
    assert rows(stopped) == rows(validated)[:3]
    train.run(tiny(), resume=stopped)  # a stopped run resumes to its budget as if never stopped
    assert rows(stopped) == rows(validated)
    a, _ = checkpoint.load(stopped / checkpoint.CHECKPOINT_FILE)
    b, _ = checkpoint.load(validated / checkpoint.CHECKPOINT_FILE)
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))
