"""The report's figures: PNGs under ``<out>/figures/``, drawn with matplotlib's Agg canvas.

Each function draws one figure from what a section prepared, writes it atomically and returns
its path relative to the report folder, for :meth:`~uavpath.experiments.report.document.Doc.figure`.
Every algorithm keeps one colour in every figure and every report (:func:`colours`); bands over
seeds are 95% t-intervals (none with one seed), those of the performance profile bootstrap ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import scipy.stats
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uavpath import files
from uavpath.experiments import stats
from uavpath.experiments.plot import moving_average, success_per_block
from uavpath.experiments.report.results import Trial, learning_curve
from uavpath.experiments.report.text import algo_name
from uavpath.experiments.rundir import ResultsFile

FIGURES_DIR = ResultsFile.FIGURES
_PALETTE = {"ddpg": "#1f77b4", "td3": "#ff7f0e", "sac": "#2ca02c", "itd3": "#d62728",
            "td3-per": "#9467bd", "td3-mean": "#8c564b", "itd3-rank": "#e377c2"}
_SPARE_COLOURS = ("#17becf", "#bcbd22", "#7f7f7f", "#000000")

Log = dict[str, np.ndarray]  # the columns of one run's episode log (episodes.read_episodes)


def colours(algos: Sequence[str]) -> dict[str, str]:
    """One fixed colour per algorithm, the same in every figure (and every report)."""
    spare = iter(_SPARE_COLOURS * (1 + len(algos)))
    return {a: _PALETTE.get(a) or next(spare) for a in algos}


def smoothing_window(episodes: int) -> int:
    """The trailing window of Fig. 9 per episode: a tenth of ``episodes``, from 1 to 100."""
    return min(100, max(1, episodes // 10))


def copy_picture(source: Path, out_dir: Path, name: str) -> str:
    """Copy the PNG ``source`` to ``<out_dir>/figures/<name>``; that path relative to ``out_dir``."""
    (out_dir / FIGURES_DIR).mkdir(parents=True, exist_ok=True)
    with files.atomic_writer(out_dir / FIGURES_DIR / name, binary=True) as f:
        f.write(source.read_bytes())
    return f"{FIGURES_DIR}/{name}"


def performance_profile(taus: np.ndarray, profiles: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                        colour: dict[str, str], out_dir: Path) -> str:
    """Per algorithm, the fraction of runs × scenarios with SR above each τ and its band.

    ``profiles``: :func:`uavpath.experiments.stats.performance_profile` of ``taus``.
    """
    fig = _new_figure(7, 4.5)
    ax = fig.subplots()
    for a, (prof, low, high) in profiles.items():
        _band(ax, taus, prof, low, high, colour[a], algo_name(a))
    ax.set_xlabel("success rate threshold τ (%)")
    ax.set_ylabel("fraction of runs × scenarios with SR > τ")
    ax.set_title("Performance profile of SR (band: 95% bootstrap CI)")
    ax.set_xlim(0, 100)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out_dir, "performance_profile.png")


def training_return(logs: dict[str, list[Log]], by_steps: bool, edges: np.ndarray, length: int,
                    colour: dict[str, str], out_dir: Path) -> str:
    """Fig. 9: training return per algorithm, mean over seeds with its band.

    With ``by_steps`` the episodes are binned by the env step at which they ended (bin
    ``edges``), else smoothed per episode over the first ``length`` episodes of every seed.
    """
    fig = _new_figure()
    ax = fig.subplots()
    for a, group in logs.items():
        x, rows = _reward_rows(group, by_steps, edges, length)
        mean, low, high, n = _t_band(rows)
        ok = n > 0
        _band(ax, x[ok], mean[ok], low[ok], high[ok], colour[a], _legend(a, len(group)))
    ax.set_xlabel("training env steps" if by_steps else "training episode")
    ax.set_ylabel("episode return")
    ax.set_title("Average training return (Fig. 9; band: 95% t-interval over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out_dir, "fig9_training_return.png")


def training_success(logs: dict[str, list[Log]], block: int, colour: dict[str, str], out_dir: Path) -> str:
    """Fig. 10: success rate per ``block`` training episodes, up to the last block every seed of
    the algorithm completed; mean over seeds with its band."""
    fig = _new_figure()
    ax = fig.subplots()
    for a, group in logs.items():
        n_blocks = min(len(ep["outcome"]) for ep in group) // block
        rows = np.stack([100 * success_per_block(ep["outcome"][: n_blocks * block], block)[1]
                         for ep in group])
        mean, low, high, _ = _t_band(rows)
        x = np.arange(1, n_blocks + 1) * block
        ax.plot(x, mean, marker="o", ms=3, color=colour[a], lw=1.5,
                label=_legend(a, len(group)))
        ax.fill_between(x, low, high, color=colour[a], alpha=0.2, lw=0)
    ax.set_xlabel("training episode (end of block)")
    ax.set_ylabel(f"success rate per {block} episodes (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(f"Training success rate per {block} episodes (Fig. 10; band: 95% t-interval over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out_dir, "fig10_training_success.png")


def learning_curve_sr(curves: dict[str, list[Trial]], threshold: float, colour: dict[str, str],
                      out_dir: Path, goal_sr: float | None = None) -> str:
    """Greedy SR during training per algorithm, its seeds' curves interpolated onto the env steps
    they all cover, the success ``threshold`` and, if given, the straight-line ``goal`` policy's SR."""
    fig = _new_figure()
    ax = fig.subplots()
    for a, trials in curves.items():
        data = [learning_curve(t) for t in trials]
        lo, hi = max(d[0][0] for d in data), min(d[0][-1] for d in data)
        grid = data[0][0][(data[0][0] >= lo) & (data[0][0] <= hi)]
        if grid.size == 0:
            continue
        rows_sr = np.stack([np.interp(grid, d[0], d[2]) for d in data])
        mean, low, high, _ = _t_band(rows_sr)
        _band(ax, grid, mean, low, high, colour[a], _legend(a, len(trials)))
    ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}%")
    if goal_sr is not None:
        ax.axhline(goal_sr, color="0.45", ls=":", lw=1.5, label=f"straight-line goal policy {goal_sr:.1f}%")
    ax.set_xlabel("training env steps")
    ax.set_ylabel("greedy success rate (%)")
    ax.set_ylim(-2, 102)
    ax.set_title("Greedy SR during training (band: 95% t-interval over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out_dir, "learning_curve_sr.png")


def q_bias_bars(ivs: dict[str, tuple[stats.Interval | None, stats.Interval | None]], colour: dict[str, str],
                out_dir: Path) -> str:
    """Bias and normalized bias per algorithm (``ivs[algo]``, either None if not recorded): bars
    at the mean over seeds, error bars the interval."""
    fig = _new_figure(9, 4)
    labels = ("bias (return units)", "normalized bias")
    for ax, j, label in zip(fig.subplots(1, 2), (0, 1), labels, strict=True):
        names = [a for a in ivs if ivs[a][j] is not None]
        shown = [iv for a in names if (iv := ivs[a][j]) is not None]  # the intervals of names
        points = np.array([iv.point for iv in shown])
        err = np.array([[iv.point - iv.low, iv.high - iv.point] for iv in shown]).T
        ax.bar(range(len(names)), points, yerr=err if len(names) else None, capsize=4,
               color=[colour[a] for a in names])
        ax.set_xticks(range(len(names)), [algo_name(a) for a in names], rotation=20)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_ylabel(label)
        ax.set_title(f"{label.split(' (')[0]}: mean over seeds, 95% CI")
        ax.grid(alpha=0.3, axis="y")
    return _save(fig, out_dir, "q_bias.png")


def _reward_rows(logs: list[Log], by_steps: bool, edges: np.ndarray,
                 length: int) -> tuple[np.ndarray, np.ndarray]:
    """Per seed, return per env-step bin (``by_steps``) or smoothed per episode: x and (seeds, points)."""
    if by_steps:
        rows = np.full((len(logs), len(edges) - 1), np.nan)
        for i, ep in enumerate(logs):
            which = np.digitize(ep["env_step"], edges[1:-1], right=True)
            keep = ep["env_step"] <= edges[-1]
            for b in np.unique(which[keep]):
                rows[i, b] = ep["return"][keep & (which == b)].mean()
        return 0.5 * (edges[1:] + edges[:-1]), rows
    window = smoothing_window(length)
    rows = np.stack([moving_average(ep["return"][:length], window) for ep in logs])
    return np.arange(1, length + 1), rows


def _t_band(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per column of ``rows`` (seeds, points), ignoring NaN: mean, 95% t-interval low/high, count."""
    n = np.sum(np.isfinite(rows), axis=0)
    mean = np.array([np.nanmean(c) if k else np.nan for c, k in zip(rows.T, n, strict=True)])
    sd = np.array([np.nanstd(c, ddof=1) if k > 1 else 0.0 for c, k in zip(rows.T, n, strict=True)])
    half = scipy.stats.t.ppf(0.975, np.maximum(n - 1, 1)) * sd / np.sqrt(np.maximum(n, 1))
    half = np.where(n > 1, half, 0.0)
    return mean, mean - half, mean + half, n


def _legend(algo: str, seeds: int) -> str:
    return f"{algo_name(algo)} ({seeds} seed{'' if seeds == 1 else 's'})"


def _new_figure(width: float = 8.0, height: float = 4.5) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, out_dir: Path, name: str) -> str:
    """Write ``fig`` to ``<out_dir>/figures/<name>`` and return that path relative to ``out_dir``."""
    fig.tight_layout()
    (out_dir / FIGURES_DIR).mkdir(parents=True, exist_ok=True)
    with files.atomic_writer(out_dir / FIGURES_DIR / name, binary=True) as f:
        fig.savefig(f, format="png")
    return f"{FIGURES_DIR}/{name}"


def _band(ax, x, mean, low, high, colour: str, label: str) -> None:
    ax.plot(x, mean, color=colour, lw=1.8, label=label)
    ax.fill_between(x, low, high, color=colour, alpha=0.2, lw=0)
