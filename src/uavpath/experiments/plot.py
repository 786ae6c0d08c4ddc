"""Training curves of a run folder: the paper's Fig. 9 (average reward) and Fig. 10 (success
rate per 100 episodes), from the episode log (``episodes.csv`` or ``episodes.csv.gz``).
Matplotlib, numpy side only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uavpath import files
from uavpath.experiments.episodes import read_episodes
from uavpath.experiments.rundir import RunFile


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` values (shorter at the start), same length as ``x``."""
    c = np.cumsum(np.insert(np.asarray(x, np.float64), 0, 0.0))
    n = np.arange(1, len(x) + 1)
    lo = np.maximum(n - window, 0)
    return (c[n] - c[lo]) / (n - lo)


def success_per_block(outcomes: np.ndarray, block: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Success rate of consecutive blocks of ``block`` episodes: (block end episode, rate)."""
    n = len(outcomes) // block
    wins = (np.asarray(outcomes[: n * block]) == "success").reshape(n, block).mean(axis=1)
    return (np.arange(1, n + 1) * block), wins


def success_bars(outcomes: np.ndarray, block: int = 100) -> list[tuple[int, int, float]]:
    """Bars of the success panel: ``(first episode, episodes, rate)`` of every full block of
    ``block`` episodes, then of the episodes after the last full block, if any (so a run
    shorter than one block still shows its rate)."""
    ends, rates = success_per_block(outcomes, block)
    bars = [(int(e) - block, block, float(r)) for e, r in zip(ends, rates, strict=True)]
    rest = len(outcomes) % block
    if rest:
        tail = np.asarray(outcomes[len(outcomes) - rest :]) == "success"
        bars.append((len(outcomes) - rest, rest, float(tail.mean())))
    return bars


def plot_run(run_dir: str | Path, out: str | Path | None = None, window: int = 100) -> Path:
    """Write ``training.png`` (reward curve and success rate per 100 episodes) for a run."""
    run_dir = Path(run_dir)
    ep = read_episodes(run_dir)
    if len(ep["episode"]) == 0:
        raise ValueError(f"{run_dir}: no finished episodes to plot yet")
    fig = Figure(figsize=(10, 4), dpi=110)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    x = ep["episode"] + 1
    ax1.plot(x, ep["return"], color="#9bb4d6", lw=0.6, label="episode return")
    ax1.plot(x, moving_average(ep["return"], window), color="#1f5fd6", lw=1.8,
             label=f"mean of last {window}")
    ax1.set_xlabel("episode")
    ax1.set_ylabel("return")
    ax1.set_title("average reward (Fig. 9)")
    ax1.legend(fontsize=8)
    for first, n, rate in success_bars(ep["outcome"]):
        full = n == 100
        ax2.bar(first + n / 2, 100 * rate, width=0.9 * n, color="#1e9e3a", alpha=1.0 if full else 0.4)
        if not full:  # a partial block: say how many episodes it holds
            ax2.annotate(f"last {n}\nepisodes", (first + n / 2, 100 * rate), ha="center",
                         va="bottom", fontsize=7)
    ax2.set_xlabel("episode")
    ax2.set_ylabel("success rate (%)")
    ax2.set_ylim(0, 100)
    ax2.set_title("success rate per 100 episodes (Fig. 10)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out) if out else run_dir / RunFile.PLOT
    with files.atomic_writer(out, binary=True) as f:
        fig.savefig(f, format="png")
    return out
