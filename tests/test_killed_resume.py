"""SIGKILL, then ``--resume``, gives what an uninterrupted run gives, bit for bit, for the
learners with the most state between chunks: ``ppo-gru`` (a hidden state per world) and a
DAgger student killed in its distillation phase (issue 44).

The killed run is a ``uavpath train`` process; it is killed as soon as its checkpoint holds two
chunks, far from the end of its budget, so the kill lands mid-run (a run that finishes first
fails the test rather than passing it unexercised).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from uavpath.experiments import checkpoint, episodes, train

CHUNKS = 60  # the budget, in chunks of chunk x n_envs env steps
CHUNK, N_ENVS = 40, 4
STEPS = CHUNKS * CHUNK * N_ENVS
RUN = (f"[run]\nalgo = \"{{algo}}\"\nscenario = \"E0\"\nn_envs = {N_ENVS}\nchunk = {CHUNK}\n"
       "checkpoint_every = 1\n"
       "[agent]\nnum_steps = 20\nnum_minibatches = 2\nupdate_epochs = 2\nhidden = [16]\n{agent}"
       "[env]\nmax_steps = 30\n{env}")


def write_config(path: Path, algo: str, agent: str = "", env: str = "") -> Path:
    path.write_text(RUN.format(algo=algo, agent=agent, env=env))
    return path


def kill_mid_run(argv: list[str], run: Path) -> int:
    """Start ``uavpath train ARGV --out RUN``, SIGKILL it once its checkpoint holds two chunks;
    the env step of the checkpoint it leaves."""
    proc = subprocess.Popen([sys.executable, "-m", "uavpath.cli", "train", *argv, "--out", str(run),
                             "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline, saved = time.time() + 300, run / checkpoint.CHECKPOINT_FILE
    try:
        while time.time() < deadline and proc.poll() is None:
            try:
                if checkpoint.metadata(saved)["env_step"] >= 2 * CHUNK * N_ENVS:
                    break
            except checkpoint.CheckpointError:  # not written yet
                pass
            time.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        _, err = proc.communicate()
    assert proc.returncode == -signal.SIGKILL, f"the run ended before it was killed: {err.decode()[-2000:]}"
    taken = checkpoint.metadata(saved)["env_step"]
    assert taken < STEPS // 2, f"killed too late to test a resume ({taken} of {STEPS} env steps)"
    return taken


def resume(run: Path, *extra: str) -> None:
    done = subprocess.run([sys.executable, "-m", "uavpath.cli", "train", "--resume", str(run), "--steps",
                           str(STEPS), "--no-progress", *extra], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def assert_same_run(resumed: Path, straight: Path) -> None:
    """The same weights, optimiser, worlds and keys, the same episodes and the same metrics
    (but their measured rate)."""
    (a, meta_a), (b, meta_b) = (checkpoint.load(p / checkpoint.CHECKPOINT_FILE) for p in (resumed, straight))
    assert meta_a["env_step"] == meta_b["env_step"] == STEPS
    a, b = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert episodes.read_log(resumed) == episodes.read_log(straight)

    def metrics(run: Path) -> list[dict]:
        rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        return [{k: v for k, v in r.items() if k != "env_steps_per_s"} for r in rows]

    assert metrics(resumed) == metrics(straight)


@pytest.mark.slow
def test_a_killed_ppo_gru_run_resumes_bit_for_bit(tmp_path):
    config = write_config(tmp_path / "gru.toml", "ppo-gru", agent="gru_size = 8\n")
    killed = tmp_path / "killed"
    kill_mid_run(["--config", str(config), "--steps", str(STEPS)], killed)
    resume(killed)
    straight = train.run(train.RunConfig.from_toml(config, steps=STEPS, progress=False), out=tmp_path / "s")
    assert_same_run(killed, straight)


@pytest.mark.slow
def test_a_dagger_student_killed_while_distilling_resumes_bit_for_bit(tmp_path):
    teacher_config = write_config(tmp_path / "teacher.toml", "ppo", env="obs_obstacles = 2\n")
    teacher = train.run(train.RunConfig.from_toml(teacher_config, steps=2 * CHUNK * N_ENVS, progress=False),
                        out=tmp_path / "teacher")
    distill = STEPS * 3 // 4  # the first 45 of the 60 chunks learn the teacher's actions
    config = write_config(tmp_path / "student.toml", "ppo", agent=f"distill_steps = {distill}\n",
                          env="critic_obstacles = 2\n")
    killed = tmp_path / "killed"
    taken = kill_mid_run(["--config", str(config), "--teacher", str(teacher), "--steps", str(STEPS)], killed)
    assert taken < distill  # killed in the distillation phase
    resume(killed, "--teacher", str(teacher))
    straight = train.run(train.RunConfig.from_toml(config, steps=STEPS, teacher=str(teacher), progress=False),
                         out=tmp_path / "s")
    assert_same_run(killed, straight)
