"""How the report writes an algorithm's name and an interval: the same words in every section.

``research/benchmarks/compare_results.py`` writes its intervals with :func:`ci_text` too.
"""

from __future__ import annotations

from uavpath.experiments import paper, stats


def algo_name(algo: str) -> str:
    """The paper's name of ``algo`` (``itd3`` → ``I-TD3``), else ``algo`` itself."""
    return paper.NAMES.get(algo, algo)


def ci_text(iv: stats.Interval | None, runs: int, digits: int = 1, signed: bool = False) -> str:
    """``"71.2 [65.0, 77.1]"``; with one run ``"71.2 (1 seed: no interval)"``; ``"–"`` without runs."""
    if iv is None or runs == 0:
        return "–"
    f = f"{{:{'+' if signed else ''}.{digits}f}}"
    if runs == 1:
        return f"{f.format(iv.point)} (1 seed: no interval)"
    return f"{f.format(iv.point)} [{f.format(iv.low)}, {f.format(iv.high)}]"
