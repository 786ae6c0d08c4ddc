"""The report of a benchmark results folder: ``report.md`` and a self-contained ``report.html``.

``uavpath report RESULTS_DIR`` runs :func:`write`. It reads what ``uavpath benchmark`` wrote
(``benchmark.json`` and one ``trials/<algo>-<scenario>-s<seed>/`` folder per trial, holding
``result.json`` or ``error.json`` and the training log ``run/episodes.csv``) and writes, with the
same content in both files:

* what was run (algorithms, seeds, budget, machine, versions), which trials finished or failed,
  and the commands that reproduce the folder and the report;
* Tables 2 and 3 of the paper: our mean over seeds with a 95% stratified-bootstrap interval
  (:mod:`uavpath.experiments.stats`) beside the paper's number (:mod:`uavpath.experiments.paper`);
* aggregates over the evaluation scenarios (mean and IQM of SR, probability of improvement of
  I-TD3, a performance profile), the training curves of Figs. 9 and 10, the time to a good
  policy, the critics' Q-value bias and a typical successful trajectory (Fig. 11);
* one verdict per claim of the paper: "holds", "does not hold", "not resolved at N seeds" or
  "not tested", decided by :func:`uavpath.experiments.stats.verdict` on intervals of differences.

Figures are PNGs under ``<out>/figures/``; the markdown links them, the HTML embeds them as
``data:`` URIs. Every part copes with one seed, missing algorithms or scenarios, failed or
unfinished trials, empty learning curves and null measures: it says what it could not show.
"""

from __future__ import annotations

import base64
import html
import json
import re
import shlex
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.stats
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uavpath import files
from uavpath.experiments import paper, stats
from uavpath.experiments.benchmark import BENCHMARK_FILE, TRIALS_DIR
from uavpath.experiments.plot import moving_average, success_per_block
from uavpath.experiments.train import read_episodes

FIGURES_DIR = "figures"
OTHER_PAPER_ALGOS = ("ddpg", "td3", "sac")  # the baselines I-TD3 is compared with
DEFAULT_THRESHOLD = paper.TABLE2["itd3"]["E1"]["SR"]  # 82.55: I-TD3's published SR on E1
_HIGHER_IS_BETTER = {"AR": True, "LR": False, "CR": False, "SR": True}
_METRIC_TITLES = {"AR": "AR (average return)", "LR": "LR (%, timeouts)", "CR": "CR (%, crashes)",
                  "SR": "SR (%, goal reached)"}
_PALETTE = {"ddpg": "#1f77b4", "td3": "#ff7f0e", "sac": "#2ca02c", "itd3": "#d62728",
            "td3-per": "#9467bd", "td3-mean": "#8c564b", "itd3-rank": "#e377c2"}
_SPARE_COLOURS = ("#17becf", "#bcbd22", "#7f7f7f", "#000000")
_TRIAL_NAME = re.compile(r"^(?P<algo>.+)-(?P<scenario>[^-]+)-s(?P<seed>\d+)$")


class ReportError(RuntimeError):
    """The folder is not a benchmark results folder; the message names it."""


# =========================================================================== results folder


@dataclass
class Trial:
    """One trial folder. ``status``: ``done``, ``failed``, ``unfinished`` or ``not started``."""

    id: str
    algo: str
    seed: int | None
    status: str
    path: Path
    result: dict[str, Any] | None = None
    error: str | None = None

    def eval_value(self, scenario: str, key: str) -> float | None:
        """``result["eval"][scenario][key]`` as a finite float, or None if absent or null."""
        value = ((self.result or {}).get("eval") or {}).get(scenario, {}).get(key)
        return _finite(value)


@dataclass
class Results:
    """A parsed results folder: ``benchmark.json`` and its trials."""

    dir: Path
    bench: dict[str, Any]
    trials: list[Trial]

    @property
    def config(self) -> dict[str, Any]:
        return self.bench.get("config") or {}

    @property
    def algos(self) -> list[str]:
        """The paper's algorithms in the order of its tables, then the others as configured or found."""
        names = list(self.config.get("algos") or [])
        names += sorted({t.algo for t in self.trials} - set(names))
        return [a for a in paper.ALGOS if a in names] + [a for a in names if a not in paper.ALGOS]

    def done(self, algo: str) -> list[Trial]:
        """The finished trials of ``algo``, by seed."""
        found = [t for t in self.trials if t.algo == algo and t.status == "done"]
        return sorted(found, key=lambda t: (t.seed is None, t.seed or 0, t.id))

    @property
    def algos_done(self) -> list[str]:
        """Algorithms with at least one finished trial."""
        return [a for a in self.algos if self.done(a)]

    @property
    def scenarios(self) -> list[str]:
        """Evaluation scenarios some finished trial has results for, configured order first."""
        seen = {s for t in self.trials if t.status == "done" for s in (t.result.get("eval") or {})}
        listed = [s for s in (self.config.get("eval_scenarios") or []) if s in seen]
        return listed + sorted(seen - set(listed), key=_scenario_key)

    def values(self, algo: str, scenario: str, key: str) -> np.ndarray:
        """``key`` of ``scenario`` over the finished trials of ``algo`` that have it: ``(runs,)``."""
        return per_trial(self.done(algo), lambda t: t.eval_value(scenario, key))

    def why_missing(self, algo: str) -> str:
        """Why ``algo`` has no results: not configured, or configured without a finished trial."""
        if algo in self.algos:
            return f"no finished trial of {_name(algo)}"
        return f"algorithm {algo} not in this benchmark"


def _finite(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None


def _int_or_none(value: Any) -> int | None:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def _scenario_key(name: str) -> tuple[int, str]:
    m = re.fullmatch(r"E(\d+)", name)
    return (int(m.group(1)), name) if m else (10**6, name)


def per_trial(trials: Sequence[Trial], fn: Callable[[Trial], float | None]) -> np.ndarray:
    """``fn`` of each trial, skipping trials where it is None: ``(runs,)`` floats."""
    return np.array([v for v in (fn(t) for t in trials) if v is not None], dtype=np.float64)


def _read_json(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise ValueError("not a JSON object")
    return data


def _load_trial(path: Path) -> Trial:
    """Parse one trial folder; an unreadable file makes it ``unfinished`` with the reason."""
    m = _TRIAL_NAME.match(path.name)
    algo, seed = (m.group("algo"), int(m.group("seed"))) if m else (path.name, None)
    for name, status in (("result.json", "done"), ("error.json", "failed")):
        file = path / name
        if not file.is_file():
            continue
        try:
            data = _read_json(file)
        except (OSError, UnicodeDecodeError, ValueError) as e:
            return Trial(path.name, algo, seed, "unfinished", path, error=f"{name} unreadable: {e}")
        algo, seed = str(data.get("algo", algo)), _int_or_none(data.get("seed", seed))
        if status == "done":
            data["eval"] = data.get("eval") if isinstance(data.get("eval"), dict) else {}
            return Trial(str(data.get("trial", path.name)), algo, seed, status, path, result=data)
        return Trial(str(data.get("trial", path.name)), algo, seed, status, path,
                     error=str(data.get("error") or "no error message"))
    return Trial(path.name, algo, seed, "unfinished", path)


def load(results_dir: str | Path) -> Results:
    """Read a results folder; trials the configuration expects but no folder holds are ``not started``.

    Raises:
      ReportError: ``benchmark.json`` is missing or unreadable.
    """
    results_dir = Path(results_dir)
    try:
        bench = _read_json(results_dir / BENCHMARK_FILE)
    except FileNotFoundError:
        raise ReportError(f"{results_dir} has no {BENCHMARK_FILE}: it is not the output folder of "
                          "`uavpath benchmark`") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ReportError(f"{results_dir / BENCHMARK_FILE} is not readable JSON: {e}") from None
    trials_dir = results_dir / TRIALS_DIR
    folders = sorted(p for p in trials_dir.iterdir() if p.is_dir() and not p.name.startswith(".")
                     ) if trials_dir.is_dir() else []
    trials = [_load_trial(p) for p in folders]
    config = bench.get("config") or {}
    present = {t.id for t in trials} | {p.name for p in folders}
    for algo in config.get("algos") or []:
        for seed in config.get("seeds") or []:
            tid = f"{algo}-{config.get('train_scenario', 'E1')}-s{seed}"
            if tid not in present:
                trials.append(Trial(tid, algo, seed, "not started", trials_dir / tid))
    return Results(results_dir, bench, trials)


# =========================================================================== numbers


def _name(algo: str) -> str:
    return paper.NAMES.get(algo, algo)


def _digits(key: str) -> int:
    return 2 if key == "AR" else 1


def _legend(algo: str, seeds: int) -> str:
    return f"{_name(algo)} ({seeds} seed{'' if seeds == 1 else 's'})"


def _paper_number(value: float | None) -> str:
    return "–" if value is None else format(value, "g")


def estimate(values: np.ndarray, reps: int = 2000, statistic: str = "mean") -> stats.Interval | None:
    """``statistic`` of ``values`` (``(runs,)`` or ``(runs, tasks)``) with a bootstrap CI; None if empty."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return None
    return stats.interval(values, statistic=statistic, reps=reps)


def ci_text(iv: stats.Interval | None, runs: int, digits: int = 1, signed: bool = False) -> str:
    """``"71.2 [65.0, 77.1]"``; with one run ``"71.2 (1 seed: no interval)"``; ``"–"`` without runs."""
    if iv is None or runs == 0:
        return "–"
    f = f"{{:{'+' if signed else ''}.{digits}f}}"
    if runs == 1:
        return f"{f.format(iv.point)} (1 seed: no interval)"
    return f"{f.format(iv.point)} [{f.format(iv.low)}, {f.format(iv.high)}]"


def _t_band(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per column of ``rows`` (seeds, points), ignoring NaN: mean, 95% t-interval low/high, count."""
    n = np.sum(np.isfinite(rows), axis=0)
    mean = np.array([np.nanmean(c) if k else np.nan for c, k in zip(rows.T, n, strict=True)])
    sd = np.array([np.nanstd(c, ddof=1) if k > 1 else 0.0 for c, k in zip(rows.T, n, strict=True)])
    half = scipy.stats.t.ppf(0.975, np.maximum(n - 1, 1)) * sd / np.sqrt(np.maximum(n, 1))
    half = np.where(n > 1, half, 0.0)
    return mean, mean - half, mean + half, n


# =========================================================================== document model


@dataclass
class Doc:
    """Blocks of a report, rendered to markdown (:meth:`markdown`) and HTML (:meth:`html`).

    Text may use ``**bold**`` and ```code```; a table cell may be a list of lines.
    """

    title: str
    blocks: list[tuple] = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(("heading", level, text))

    def para(self, text: str) -> None:
        self.blocks.append(("para", text))

    def bullets(self, items: Sequence[str]) -> None:
        if items:
            self.blocks.append(("bullets", list(items)))

    def code(self, text: str) -> None:
        self.blocks.append(("code", text))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]], caption: str = "",
              left: int = 1) -> None:
        """A table whose first ``left`` columns are left-aligned and the rest right-aligned."""
        self.blocks.append(("table", list(header), [list(r) for r in rows], caption, left))

    def figure(self, rel_path: str, caption: str) -> None:
        self.blocks.append(("figure", rel_path, caption))

    # ------------------------------------------------------------------ markdown
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                out += ["#" * block[1] + " " + block[2], ""]
            elif kind == "para":
                out += [block[1], ""]
            elif kind == "bullets":
                out += [f"- {item}" for item in block[1]] + [""]
            elif kind == "code":
                out += ["```", block[1], "```", ""]
            elif kind == "table":
                _, header, rows, caption, left = block
                if caption:
                    out += [caption, ""]
                align = [":---" if i < left else "---:" for i in range(len(header))]
                out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in [header, align]]
                out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows] + [""]
            elif kind == "figure":
                out += [f"![{_alt(block[2])}]({block[1]})", "", f"*{block[2]}*", ""]
        return "\n".join(out).rstrip() + "\n"

    # ------------------------------------------------------------------ HTML
    def html(self, base: Path) -> str:
        """Self-contained HTML; figure paths are read relative to ``base`` and embedded."""
        out = [f"<h1>{_inline(self.title)}</h1>"]
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                out.append(f"<h{block[1]}>{_inline(block[2])}</h{block[1]}>")
            elif kind == "para":
                out.append(f"<p>{_inline(block[1])}</p>")
            elif kind == "bullets":
                out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in block[1]) + "</ul>")
            elif kind == "code":
                out.append(f"<pre><code>{html.escape(block[1])}</code></pre>")
            elif kind == "table":
                _, header, rows, caption, left = block
                cls = ["" if i < left else ' class="num"' for i in range(len(header))]
                head = "".join(f"<th{cls[i]}>{_html_cell(c)}</th>" for i, c in enumerate(header))
                body = "".join(
                    "<tr>" + "".join(f"<td{cls[i]}>{_html_cell(c)}</td>" for i, c in enumerate(r)) + "</tr>"
                    for r in rows
                )
                cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
                out.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
            elif kind == "figure":
                data = base64.b64encode((base / block[1]).read_bytes()).decode("ascii")
                out.append(f'<figure><img alt="{html.escape(_alt(block[2]))}" '
                           f'src="data:image/png;base64,{data}"><figcaption>{_inline(block[2])}'
                           "</figcaption></figure>")
        body = "\n".join(out)
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head>\n"
            f"<body>\n{body}\n</body></html>\n"
        )


_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;"
    "line-height:1.45;color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.9em}"
    "th,td{border:1px solid #ccc;padding:.25em .5em;vertical-align:top}th{background:#f3f3f3}"
    "td.num,th.num{text-align:right;white-space:nowrap}caption{text-align:left;padding:.3em 0;"
    "font-style:italic}img{max-width:100%}figure{margin:1em 0 2em}figcaption{font-style:italic;"
    "font-size:.9em}pre{background:#f6f6f6;padding:.6em;overflow-x:auto}code{font-size:.92em}"
)


def _alt(caption: str) -> str:
    return re.sub(r"[*`\[\]]", "", caption.split(":")[0])


def _md_cell(cell: Any) -> str:
    lines = cell if isinstance(cell, list) else [cell]
    return "<br>".join(str(x).replace("|", "\\|").replace("\n", " ") for x in lines)


def _inline(text: str) -> str:
    """Escape ``text`` for HTML and turn ```code``` and ``**bold**`` into tags."""
    text = html.escape(str(text), quote=False)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)


def _html_cell(cell: Any) -> str:
    lines = cell if isinstance(cell, list) else [cell]
    return "<br>".join(_inline(x) for x in lines)


# =========================================================================== figures


def colours(algos: Sequence[str]) -> dict[str, str]:
    """One fixed colour per algorithm, the same in every figure (and every report)."""
    spare = iter(_SPARE_COLOURS * (1 + len(algos)))
    return {a: _PALETTE.get(a) or next(spare) for a in algos}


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


# =========================================================================== report sections


@dataclass
class Context:
    """What the sections share: the results, output folder, colours and bootstrap replicates."""

    results: Results
    out: Path
    colour: dict[str, str]
    reps: int


def _command_lines(res: Results) -> str:
    """The command that made the folder (from ``benchmark.json``) and the one that makes the report."""
    command = [str(a) for a in res.bench.get("command") or []]
    if command and Path(command[0]).name == "uavpath":
        command[0] = "uavpath"
    out = command[command.index("--out") + 1] if "--out" in command[:-1] else str(res.dir)
    first = shlex.join(command) if command else "(benchmark.json records no command)"
    return f"{first}\nuavpath report {shlex.quote(out)}"


def _budget(config: dict[str, Any]) -> str:
    parts = []
    if config.get("steps") is not None:
        parts.append(f"{int(config['steps']):,} env steps")
    if config.get("episodes") is not None:
        parts.append(f"{int(config['episodes']):,} episodes")
    return " or ".join(parts) + " per trial" if parts else "not recorded"


def _mapping_text(mapping: Any) -> str:
    if isinstance(mapping, dict):
        return "; ".join(f"{k}: {v}" for k, v in mapping.items() if v is not None) or "not recorded"
    return str(mapping) if mapping else "not recorded"


def section_header(doc: Doc, ctx: Context) -> None:
    """What was run, on which machine and versions, trial outcomes, and how to reproduce it."""
    res, cfg = ctx.results, ctx.results.config
    doc.heading("What was run")
    seeds = cfg.get("seeds") or sorted({t.seed for t in res.trials if t.seed is not None})
    doc.bullets([
        "Algorithms: " + (", ".join(f"{_name(a)} (`{a}`)" for a in res.algos) or "none"),
        f"Seeds: {', '.join(map(str, seeds)) or 'none'} ({len(seeds)} per algorithm)",
        f"Training: on {cfg.get('train_scenario', '?')}, {_budget(cfg)}",
        f"Evaluation: {cfg.get('eval_episodes', '?')} greedy episodes per scenario on "
        f"{', '.join(cfg.get('eval_scenarios') or res.scenarios) or 'no scenario'}",
        f"Learning curves: greedy evaluation every {cfg.get('curve_every', '?')} env steps over "
        f"{cfg.get('curve_episodes', '?')} episodes; success threshold "
        f"{cfg.get('success_threshold', DEFAULT_THRESHOLD)}% SR",
        f"Machine: {_mapping_text(res.bench.get('machine'))}",
        f"Versions: {_mapping_text(res.bench.get('versions'))}",
        f"Created: {res.bench.get('created', 'not recorded')}",
    ])
    by_status = {s: [t for t in res.trials if t.status == s]
                 for s in ("done", "failed", "unfinished", "not started")}
    unfinished = by_status["unfinished"] + by_status["not started"]
    doc.para(f"**Trials:** {len(by_status['done'])} done, {len(by_status['failed'])} failed, "
             f"{len(unfinished)} not finished (of {len(res.trials)}).")
    doc.bullets([f"failed `{t.id}`: {_error_line(t.error)}" for t in by_status["failed"]]
                + [f"not finished `{t.id}`" + (f" ({t.error})" if t.error else f" ({t.status})")
                   for t in unfinished])
    doc.para("Reproduce the results folder, then this report:")
    doc.code(_command_lines(res))


def _error_line(error: str | None) -> str:
    """The most telling line of an error message: its last non-empty line."""
    lines = [line.strip() for line in (error or "").splitlines() if line.strip()]
    return lines[-1] if lines else "no error message"


def _paper_groups(scenarios: Sequence[str]) -> list[tuple[str, list[str]]]:
    titles = {"Table 2": "Table 2 (Environment I, static obstacles)",
              "Table 3": "Table 3 (Environment II, moving obstacles)",
              None: "Scenarios the paper did not test"}
    groups = [(title, [s for s in scenarios if paper.table_of(s) == key]) for key, title in titles.items()]
    return [(title, group) for title, group in groups if group]


def section_tables(doc: Doc, ctx: Context) -> None:
    """Tables 2 and 3: per metric, rows of scenarios, columns of algorithms; ours then the paper's."""
    res = ctx.results
    doc.heading("Tables 2 and 3: test results")
    algos = res.algos_done
    if not algos or not res.scenarios:
        doc.para("No finished trial has evaluation results yet.")
        return
    runs = ", ".join(f"{_name(a)} {len(res.done(a))}" for a in algos)
    doc.para("Each scenario has two rows: **ours**, the mean over seeds with its 95% stratified-bootstrap "
             "interval in brackets, and **paper**, the published number ('–' where the paper has none). "
             f"The best mean of each row is in bold. Seeds per algorithm: {runs}.")
    for title, group in _paper_groups(res.scenarios):
        doc.heading(title, 3)
        for key in paper.METRICS:
            header = [_METRIC_TITLES[key]] + [_name(a) for a in algos]
            rows = []
            for s in group:
                ours = {a: res.values(a, s, key) for a in algos}
                ivs = {a: estimate(ours[a], ctx.reps) for a in algos}
                published = {a: (paper.published(a, s) or {}).get(key) for a in algos}
                best_ours = _best({a: iv.point for a, iv in ivs.items() if iv}, key)
                best_paper = _best({a: v for a, v in published.items() if v is not None}, key)
                rows.append([f"{s} ours"] + [
                    _bold(ci_text(ivs[a], len(ours[a]), _digits(key)), a == best_ours) for a in algos])
                rows.append([f"{s} paper"] + [_bold(_paper_number(published[a]), a == best_paper)
                                              for a in algos])
            doc.table(header, rows)
    section_extras(doc, ctx)


def _best(points: dict[str, float], key: str) -> str | None:
    if len(points) < 2:
        return None
    pick = max if _HIGHER_IS_BETTER[key] else min
    return pick(points, key=points.get)


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on and text != "–" else text


_EXTRAS = (("out_of_bounds_rate", "out of bounds (%)", 1), ("collision_rate", "collision (%)", 1),
           ("mean_path_length", "path length (m)", 1), ("mean_steps_to_goal", "steps to goal", 1),
           ("mean_min_clearance", "min clearance (m)", 2))


def section_extras(doc: Doc, ctx: Context) -> None:
    """Measures beyond the paper's, as plain means over the seeds that have them."""
    res = ctx.results
    rows = []
    for a in res.algos_done:
        for s in res.scenarios:
            cells = []
            for key, _, d in _EXTRAS:
                v = res.values(a, s, key)
                cells.append(f"{v.mean():.{d}f}" if v.size else "–")
            rows.append([_name(a), s, *cells])
    doc.table(["algorithm", "scenario", *(title for _, title, _ in _EXTRAS)], rows, left=2,
              caption="Beyond the paper: mean over seeds (path length and steps over successful episodes; "
                      "CR above counts collisions and leaving the flight band together). '–': no value.")


def sr_matrices(res: Results) -> tuple[list[str], dict[str, np.ndarray]]:
    """SR as ``(runs, tasks)`` per algorithm over the scenarios every finished trial evaluated."""
    done = [t for a in res.algos_done for t in res.done(a)]
    tasks = [s for s in res.scenarios if all(t.eval_value(s, "SR") is not None for t in done)]
    if not tasks:
        return [], {}
    return tasks, {a: np.array([[t.eval_value(s, "SR") for s in tasks] for t in res.done(a)])
                   for a in res.algos_done}


def section_aggregate(doc: Doc, ctx: Context) -> None:
    """Mean and IQM of SR, probability of improvement of I-TD3, and a performance profile."""
    res = ctx.results
    doc.heading("Aggregate over evaluation scenarios")
    tasks, scores = sr_matrices(res)
    if not scores:
        doc.para("No scenario was evaluated by every finished trial, so there is nothing to aggregate.")
        return
    doc.para(f"Scores: SR (%) of each finished trial on {', '.join(tasks)}. Intervals: 95% stratified "
             "bootstrap over seeds. IQM: interquartile mean of all runs × scenarios (Agarwal et al., "
             "2021). P(I-TD3 > X): probability that a run of I-TD3 beats a run of X on a scenario, "
             "averaged over scenarios; 0.5 means neither is better.")
    rows = []
    for a, s in scores.items():
        n = s.shape[0]
        poi = "–"
        if "itd3" in scores and a != "itd3":
            iv = stats.probability_of_improvement(scores["itd3"], s, reps=ctx.reps)
            poi = ci_text(iv, min(n, scores["itd3"].shape[0]), 2)
        rows.append([_name(a), str(n), ci_text(stats.interval(s, "mean", reps=ctx.reps), n),
                     ci_text(stats.interval(s, "iqm", reps=ctx.reps), n), poi])
    doc.table(["algorithm", "seeds", "mean SR (%)", "IQM SR (%)", "P(I-TD3 > algorithm)"], rows)
    taus = np.linspace(0.0, 100.0, 101)
    profiles = stats.performance_profile(scores, taus, reps=ctx.reps)
    fig = _new_figure(7, 4.5)
    ax = fig.subplots()
    for a, (prof, low, high) in profiles.items():
        _band(ax, taus, prof, low, high, ctx.colour[a], _name(a))
    ax.set_xlabel("success rate threshold τ (%)")
    ax.set_ylabel("fraction of runs × scenarios with SR > τ")
    ax.set_title("Performance profile of SR (band: 95% bootstrap CI)")
    ax.set_xlim(0, 100)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    doc.figure(_save(fig, ctx.out, "performance_profile.png"),
               f"Performance profile: fraction of runs × scenarios ({', '.join(tasks)}) whose SR exceeds "
               "τ; band: pointwise 95% stratified-bootstrap interval.")


def _episodes(ctx: Context) -> tuple[dict[str, list[dict[str, np.ndarray]]], list[str]]:
    """Training logs (``run/episodes.csv``) per algorithm, and notes on trials without one."""
    logs: dict[str, list[dict[str, np.ndarray]]] = {}
    missing = []
    for a in ctx.results.algos_done:
        for t in ctx.results.done(a):
            try:
                ep = read_episodes(t.path / "run")
            except (OSError, ValueError, KeyError) as e:
                missing.append(f"`{t.id}` ({type(e).__name__})")
                continue
            if len(ep["episode"]):
                logs.setdefault(a, []).append(ep)
            else:
                missing.append(f"`{t.id}` (no episodes)")
    return logs, missing


def _reward_rows(logs: list[dict[str, np.ndarray]], by_steps: bool, edges: np.ndarray,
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
    window = min(100, max(1, length // 10))
    rows = np.stack([moving_average(ep["return"][:length], window) for ep in logs])
    return np.arange(1, length + 1), rows


def section_training(doc: Doc, ctx: Context) -> None:
    """Fig. 9 (average training return) and Fig. 10 (training success rate per block of episodes)."""
    doc.heading("Training curves (Figs. 9 and 10)")
    logs, missing = _episodes(ctx)
    if missing:
        doc.para("No training log for " + ", ".join(missing) + ".")
    if not logs:
        doc.para("No finished trial has a training log (`run/episodes.csv`): Figs. 9 and 10 skipped.")
        return
    counts = [len(ep["episode"]) for group in logs.values() for ep in group]
    by_steps = len(set(counts)) > 1
    end = min(int(ep["env_step"][-1]) for group in logs.values() for ep in group)
    edges = np.linspace(0, max(end, 1), 41)
    fig = _new_figure()
    ax = fig.subplots()
    for a, group in logs.items():
        x, rows = _reward_rows(group, by_steps, edges, min(counts))
        mean, low, high, n = _t_band(rows)
        ok = n > 0
        _band(ax, x[ok], mean[ok], low[ok], high[ok], ctx.colour[a], _legend(a, len(group)))
    ax.set_xlabel("training env steps" if by_steps else "training episode")
    ax.set_ylabel("episode return")
    ax.set_title("Average training return (Fig. 9; band: 95% t-interval over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    how = (f"episodes binned by the env step at which they ended into 40 bins up to {end:,} steps (where "
           "the shortest seed ends); per seed the mean return of each bin" if by_steps else
           f"per seed the trailing mean return over {min(100, max(1, min(counts) // 10))} episodes, "
           f"all seeds have {min(counts)} episodes")
    doc.figure(_save(fig, ctx.out, "fig9_training_return.png"),
               f"Fig. 9: training return on {ctx.results.config.get('train_scenario', 'the training world')}"
               f"; {how}. Line: mean over seeds; band: 95% t-interval over seeds (none with 1 seed).")
    section_success_blocks(doc, ctx, logs, min(counts))


def section_success_blocks(doc: Doc, ctx: Context, logs: dict[str, list[dict[str, np.ndarray]]],
                           shortest: int) -> None:
    """Fig. 10: success rate per block of 100 training episodes (smaller if a seed has fewer)."""
    block = 100 if shortest >= 5 * 100 else max(1, shortest // 5)
    fig = _new_figure()
    ax = fig.subplots()
    for a, group in logs.items():
        n_blocks = min(len(ep["outcome"]) for ep in group) // block
        rows = np.stack([100 * success_per_block(ep["outcome"][: n_blocks * block], block)[1]
                         for ep in group])
        mean, low, high, _ = _t_band(rows)
        x = np.arange(1, n_blocks + 1) * block
        ax.plot(x, mean, marker="o", ms=3, color=ctx.colour[a], lw=1.5,
                label=_legend(a, len(group)))
        ax.fill_between(x, low, high, color=ctx.colour[a], alpha=0.2, lw=0)
    ax.set_xlabel("training episode (end of block)")
    ax.set_ylabel(f"success rate per {block} episodes (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(f"Training success rate per {block} episodes (Fig. 10; band: 95% t-interval over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    note = ("" if block == 100 else f" The shortest seed has only {shortest} episodes, too few for 5 blocks "
            f"of 100, so blocks are {block} episodes (the paper uses 100).")
    doc.figure(_save(fig, ctx.out, "fig10_training_success.png"),
               f"Fig. 10: share of training episodes that reached the goal, per block of {block} episodes, "
               "up to the last block every seed of the algorithm completed; line: mean over seeds; band: "
               f"95% t-interval over seeds.{note}")


def _key_scenario(res: Results) -> str | None:
    train = res.config.get("train_scenario")
    if train in res.scenarios:
        return train
    return "E1" if "E1" in res.scenarios else (res.scenarios[0] if res.scenarios else None)


def _figure_files(t: Trial) -> dict[str, Path]:
    figures = (t.result or {}).get("figures") or {}
    found = {s: t.path / p for s, p in figures.items() if isinstance(p, str)}
    return {s: p for s, p in sorted(found.items(), key=lambda kv: _scenario_key(kv[0])) if p.is_file()}


def _ranked(res: Results, algo: str) -> list[Trial]:
    """The finished trials of ``algo`` by SR on the key scenario (the training one, E1 in the paper)."""
    key = _key_scenario(res)
    return sorted(res.done(algo), key=lambda t: (t.eval_value(key, "SR") or 0.0) if key else 0.0)


def pick_trajectory_trial(res: Results) -> Trial | None:
    """The I-TD3 trial (else another algorithm's) with trajectory PNGs whose SR is nearest the median.

    SR on the training scenario (E1 in the paper) ranks the trials of an algorithm; the median
    seed (the lower one of an even number) is taken, or the seed nearest to it in rank that has
    pictures.
    """
    for a in ["itd3"] + [a for a in res.algos_done if a != "itd3"]:
        trials = _ranked(res, a)
        middle = (len(trials) - 1) // 2
        for i in sorted(range(len(trials)), key=lambda i: (abs(i - middle), i)):
            if _figure_files(trials[i]):
                return trials[i]
    return None


def section_trajectories(doc: Doc, ctx: Context) -> None:
    """Fig. 11: the pictures of a typical successful greedy episode, copied into ``figures/``."""
    doc.heading("Fig. 11: a typical successful episode")
    t = pick_trajectory_trial(ctx.results)
    if t is None:
        doc.para("No finished trial saved a trajectory picture: Fig. 11 skipped.")
        return
    key = _key_scenario(ctx.results)
    sr = t.eval_value(key, "SR") if key else None
    ranked = _ranked(ctx.results, t.algo)
    median = ranked[(len(ranked) - 1) // 2] is t
    if sr is None:
        why = "a finished trial"
    elif median:
        why = f"the seed whose {key} SR ({sr:.1f}%) is the median of its algorithm's seeds"
    else:
        why = f"{key} SR {sr:.1f}%, the seed nearest the median that saved pictures"
    if t.algo != "itd3":
        why += " (no I-TD3 trial saved pictures)"
    for scenario, path in _figure_files(t).items():
        (ctx.out / FIGURES_DIR).mkdir(parents=True, exist_ok=True)
        name = f"fig11_{t.id}_{scenario}.png"
        with files.atomic_writer(ctx.out / FIGURES_DIR / name, binary=True) as f:
            f.write(path.read_bytes())
        doc.figure(f"{FIGURES_DIR}/{name}",
                   f"Fig. 11: a successful greedy episode of {_name(t.algo)} (`{t.id}`, {why}) "
                   f"on {scenario}.")


def _curve(t: Trial) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A trial's learning curve as arrays: env steps, training wall seconds, greedy SR (%)."""
    points = [p for p in (t.result or {}).get("curve") or [] if _finite(p.get("SR")) is not None
              and _finite(p.get("env_step")) is not None]
    get = lambda k: np.array([_finite(p.get(k)) if _finite(p.get(k)) is not None else np.nan  # noqa: E731
                              for p in points], dtype=np.float64)
    steps, wall, sr = get("env_step"), get("train_wall_s"), get("SR")
    order = np.argsort(steps, kind="stable")
    return steps[order], wall[order], sr[order]


def first_reaching(t: Trial, threshold: float) -> tuple[float, float] | None:
    """(env steps, training wall seconds) of the first curve point with SR >= ``threshold``, or None."""
    steps, wall, sr = _curve(t)
    hits = np.flatnonzero(sr >= threshold)
    return (float(steps[hits[0]]), float(wall[hits[0]])) if hits.size else None


def section_time_to_threshold(doc: Doc, ctx: Context) -> None:
    """When each algorithm's greedy SR first reached the success threshold, and the SR curves."""
    res = ctx.results
    threshold = float(res.config.get("success_threshold") or DEFAULT_THRESHOLD)
    doc.heading("Time to a good policy")
    curves = {a: [t for t in res.done(a) if _curve(t)[0].size] for a in res.algos_done}
    curves = {a: ts for a, ts in curves.items() if ts}
    if not curves:
        doc.para("No finished trial recorded a learning curve: nothing to show.")
        return
    rows = []
    for a, trials in curves.items():
        hits = [h for h in (first_reaching(t, threshold) for t in trials) if h is not None]
        steps = f"{np.median([h[0] for h in hits]):,.0f}" if hits else "–"
        walls = [h[1] for h in hits if np.isfinite(h[1])]
        wall = f"{np.median(walls):,.1f}" if walls else "–"
        final = np.array([_curve(t)[2][-1] for t in trials])
        rows.append([_name(a), f"{len(hits)} of {len(trials)}", steps, wall, f"{final.mean():.1f}"])
    doc.table(["algorithm", f"seeds reaching SR ≥ {threshold:g}%", "median env steps",
               "median train wall (s)", "last curve SR (%), mean"], rows,
              caption=f"First greedy evaluation during training with SR ≥ {threshold:g}% (median over the "
                      "seeds that reached it; '–': none did). Wall time counts training only.")
    fig = _new_figure()
    ax = fig.subplots()
    for a, trials in curves.items():
        data = [_curve(t) for t in trials]
        lo, hi = max(d[0][0] for d in data), min(d[0][-1] for d in data)
        grid = data[0][0][(data[0][0] >= lo) & (data[0][0] <= hi)]
        if grid.size == 0:
            continue
        rows_sr = np.stack([np.interp(grid, d[0], d[2]) for d in data])
        mean, low, high, _ = _t_band(rows_sr)
        _band(ax, grid, mean, low, high, ctx.colour[a], _legend(a, len(trials)))
    ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}%")
    ax.set_xlabel("training env steps")
    ax.set_ylabel("greedy success rate (%)")
    ax.set_ylim(-2, 102)
    ax.set_title("Greedy SR during training (band: 95% t-interval over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    doc.figure(_save(fig, ctx.out, "learning_curve_sr.png"),
               f"Greedy SR on {res.config.get('train_scenario', 'the training scenario')} during training, "
               f"{res.config.get('curve_episodes', '?')} episodes per point; line: mean over seeds (curves "
               "interpolated onto common env steps); band: 95% t-interval over seeds.")


def trial_bias(t: Trial, key: str = "bias") -> float | None:
    """A trial's ``q_bias`` ``key`` averaged over the scenarios that have it, or None."""
    entries = ((t.result or {}).get("q_bias") or {}).values()
    values = [v for v in (_finite(e.get(key)) for e in entries if isinstance(e, dict)) if v is not None]
    return float(np.mean(values)) if values else None


def section_q_bias(doc: Doc, ctx: Context) -> None:
    """The critics' bias on visited evaluation states, per algorithm, with a bar figure."""
    res = ctx.results
    doc.heading("Q-value bias")
    doc.para("Bias: the critic's estimate Q(s, π(s)) minus the discounted Monte-Carlo return actually "
             "obtained from s, averaged over the states the greedy policy visited in the evaluation "
             "scenarios; normalized bias divides by |mean return|. Positive = overestimation, "
             "negative = underestimation. Per trial the mean over scenarios; intervals: 95% bootstrap "
             "over seeds.")
    data = {a: (per_trial(res.done(a), trial_bias),
                per_trial(res.done(a), lambda t: trial_bias(t, "normalized_bias"))) for a in res.algos_done}
    data = {a: d for a, d in data.items() if d[0].size or d[1].size}
    if not data:
        doc.para("No finished trial recorded a Q-value bias.")
        return
    ivs = {a: (estimate(b, ctx.reps), estimate(nb, ctx.reps)) for a, (b, nb) in data.items()}
    doc.table(["algorithm", "seeds", "bias", "normalized bias"],
              [[_name(a), str(len(b)), ci_text(ivs[a][0], len(b), 2, True),
                ci_text(ivs[a][1], len(nb), 3, True)] for a, (b, nb) in data.items()])
    fig = _new_figure(9, 4)
    labels = ("bias (return units)", "normalized bias")
    for ax, j, label in zip(fig.subplots(1, 2), (0, 1), labels, strict=True):
        names = [a for a in data if ivs[a][j] is not None]
        points = np.array([ivs[a][j].point for a in names])
        err = np.array([[ivs[a][j].point - ivs[a][j].low, ivs[a][j].high - ivs[a][j].point] for a in names]).T
        ax.bar(range(len(names)), points, yerr=err if len(names) else None, capsize=4,
               color=[ctx.colour[a] for a in names])
        ax.set_xticks(range(len(names)), [_name(a) for a in names], rotation=20)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_ylabel(label)
        ax.set_title(f"{label.split(' (')[0]}: mean over seeds, 95% CI")
        ax.grid(alpha=0.3, axis="y")
    doc.figure(_save(fig, ctx.out, "q_bias.png"),
               "Q-value bias per algorithm: mean over seeds; error bars: 95% bootstrap interval over seeds "
               "(none with 1 seed). Above 0: the critic overestimates.")


# =========================================================================== verdicts


@dataclass
class Check:
    """One comparison a claim needs: an interval that must lie above 0 for the claim to hold."""

    label: str
    diff: stats.Interval
    runs: int  # the fewer runs of the two sides
    paper: float | None = None

    @property
    def verdict(self) -> str:
        return stats.verdict(self.diff) if self.runs >= 2 else "not resolved"

    def text(self, digits: int = 1) -> str:
        published = "" if self.paper is None else f" (paper {self.paper:+.2f})"
        return f"{self.label}: {ci_text(self.diff, self.runs, digits, True)} → {self.verdict}{published}"


@dataclass
class Tested:
    """How a claim was tested: a description, the checks, notes, or why it could not be tested."""

    tested: str
    checks: list[Check] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    untested: str | None = None
    digits: int = 1

    @property
    def verdict(self) -> str:
        """``holds`` if all checks hold, ``does not hold`` if any does not, else ``not resolved ...``."""
        if self.untested:
            return f"not tested ({self.untested})"
        if not self.checks:
            return "not tested (no comparison possible)"
        verdicts = [c.verdict for c in self.checks]
        if "does not hold" in verdicts:
            return "does not hold"
        if all(v == "holds" for v in verdicts):
            return "holds"
        n = min(c.runs for c in self.checks)
        if n < 2:
            return "not resolved at 1 seed (1 seed: no interval)"
        return f"not resolved at {n} seeds"


def _diff(x: np.ndarray, y: np.ndarray, label: str, reps: int,
          paper_diff: float | None = None) -> Check | None:
    """A check of ``mean(x) - mean(y) > 0``; None when a side has no run."""
    if x.size == 0 or y.size == 0:
        return None
    return Check(label, stats.difference(x, y, reps=reps), min(x.size, y.size), paper_diff)


def _paper_diff(a: str, b: str, scenario: str, key: str) -> float | None:
    pa, pb = paper.published(a, scenario), paper.published(b, scenario)
    return pa[key] - pb[key] if pa and pb else None


def _require(res: Results, algos: Sequence[str], scenarios: Sequence[str] = ()) -> str | None:
    """Why a claim cannot be tested (a needed algorithm or every scenario missing), else None."""
    for a in algos:
        if a not in res.algos_done:
            return res.why_missing(a)
    if scenarios and not any(s in res.scenarios for s in scenarios):
        return f"scenarios {scenarios[0]}–{scenarios[-1]} not evaluated"
    return None


def _coverage_notes(res: Results, algos: Sequence[str], scenarios: Sequence[str]) -> list[str]:
    notes = [f"{s} not evaluated" for s in scenarios if s not in res.scenarios]
    return notes + [f"{_name(a)}: {res.why_missing(a)}" for a in algos if a not in res.algos_done]


def _baselines(res: Results, out: Tested) -> list[str]:
    """The paper's baselines with results; marks ``out`` untested when there are none."""
    others = [a for a in OTHER_PAPER_ALGOS if a in res.algos_done]
    if not out.untested and not others:
        out.untested = "DDPG, TD3 and SAC not in this benchmark"
    return others


def claim_best(res: Results, key: str, scenarios: Sequence[str], reps: int) -> Tested:
    """I-TD3 better than each other paper algorithm on ``key`` in each scenario."""
    higher = _HIGHER_IS_BETTER[key]
    out = Tested(f"for each of {', '.join(scenarios)} and each X of DDPG, TD3, SAC: "
                 + (f"{key}(I-TD3) − {key}(X) > 0" if higher else f"{key}(X) − {key}(I-TD3) > 0"))
    out.untested = _require(res, ["itd3"], scenarios)
    others = _baselines(res, out)
    if out.untested:
        return out
    out.notes = _coverage_notes(res, OTHER_PAPER_ALGOS, scenarios)
    for s in (s for s in scenarios if s in res.scenarios):
        for o in others:
            x, y = res.values("itd3", s, key), res.values(o, s, key)
            if higher:
                a, b, p = x, y, _paper_diff("itd3", o, s, key)
            else:
                a, b, p = y, x, _paper_diff(o, "itd3", s, key)
            sign = f"I-TD3 − {_name(o)}" if higher else f"{_name(o)} − I-TD3"
            check = _diff(a, b, f"{s} {key} {sign}", reps, p)
            out.checks += [check] if check else []
    return out


def _drops(res: Results, algo: str, first: str, last: str) -> np.ndarray:
    """Per trial of ``algo``: SR on ``first`` minus SR on ``last`` (same policy, so paired)."""
    def drop(t: Trial) -> float | None:
        a, b = t.eval_value(first, "SR"), t.eval_value(last, "SR")
        return None if a is None or b is None else a - b
    return per_trial(res.done(algo), drop)


def _paper_drop(algo: str, first: str, last: str) -> float | None:
    a, b = paper.published(algo, first), paper.published(algo, last)
    return a["SR"] - b["SR"] if a and b else None


def claim_declines(res: Results, first: str, last: str, reps: int) -> Tested:
    """SR on ``first`` above SR on ``last`` for every paper algorithm present (paired per seed)."""
    out = Tested(f"for each of DDPG, TD3, SAC, I-TD3 present: SR({first}) − SR({last}) > 0, per seed "
                 "(the same policy is evaluated on both), mean over seeds")
    missing = [s for s in (first, last) if s not in res.scenarios]
    present = [a for a in paper.ALGOS if a in res.algos_done]
    if missing:
        out.untested = f"{' and '.join(missing)} not evaluated"
    elif not present:
        out.untested = "none of DDPG, TD3, SAC, I-TD3 in this benchmark"
    if out.untested:
        return out
    out.notes = _coverage_notes(res, paper.ALGOS, ())
    for a in present:
        d = _drops(res, a, first, last)
        if d.size:
            out.checks.append(Check(f"{_name(a)} SR({first}) − SR({last})", stats.interval(d, reps=reps),
                                    d.size, _paper_drop(a, first, last)))
    return out


def claim_smallest_drop(res: Results, first: str, last: str, reps: int) -> Tested:
    """I-TD3's SR drop from ``first`` to ``last`` smaller than each other paper algorithm's."""
    out = Tested(f"drop = SR({first}) − SR({last}) per seed; for each X of DDPG, TD3, SAC: "
                 "drop(X) − drop(I-TD3) > 0")
    missing = [s for s in (first, last) if s not in res.scenarios]
    out.untested = f"{' and '.join(missing)} not evaluated" if missing else _require(res, ["itd3"])
    others = _baselines(res, out)
    if out.untested:
        return out
    out.notes = _coverage_notes(res, OTHER_PAPER_ALGOS, ())
    mine = _drops(res, "itd3", first, last)
    for o in others:
        po, pm = _paper_drop(o, first, last), _paper_drop("itd3", first, last)
        check = _diff(_drops(res, o, first, last), mine, f"drop {_name(o)} − drop I-TD3", reps,
                      None if po is None or pm is None else po - pm)
        out.checks += [check] if check else []
    return out


def claim_lower_ar(res: Results, reps: int) -> Tested:
    """The AR half of "higher SR but lower AR than TD3 and SAC" (the SR half is highest-sr-env1)."""
    scenarios = paper.ENVIRONMENT_I
    out = Tested(f"for each of {', '.join(scenarios)} and X in TD3, SAC: AR(X) − AR(I-TD3) > 0 (the "
                 "higher-SR half is the claim highest-sr-env1)", digits=2)
    out.untested = _require(res, ["itd3"], scenarios)
    others = [a for a in ("td3", "sac") if a in res.algos_done]
    if not out.untested and not others:
        out.untested = "TD3 and SAC not in this benchmark"
    if out.untested:
        return out
    out.notes = _coverage_notes(res, ("td3", "sac"), scenarios)
    for s in (s for s in scenarios if s in res.scenarios):
        for o in others:
            check = _diff(res.values(o, s, "AR"), res.values("itd3", s, "AR"), f"{s} AR {_name(o)} − I-TD3",
                          reps, _paper_diff(o, "itd3", s, "AR"))
            out.checks += [check] if check else []
    return out


def curve_area(t: Trial) -> float | None:
    """Mean greedy SR over a trial's learning-curve evaluations (area under the curve), or None."""
    sr = _curve(t)[2]
    return float(sr.mean()) if sr.size else None


def claim_faster(res: Results, reps: int) -> Tested:
    """Faster convergence, read as a larger area under the greedy-SR learning curve."""
    out = Tested("convergence speed as the mean greedy SR over the learning-curve evaluations (area under "
                 "the SR curve, same evaluation steps for all): for each X of DDPG, TD3, SAC: "
                 "area(I-TD3) − area(X) > 0")
    out.untested = _require(res, ["itd3"])
    mine = per_trial(res.done("itd3"), curve_area) if not out.untested else np.array([])
    if not out.untested and mine.size == 0:
        out.untested = "I-TD3 trials recorded no learning curve"
    others = _baselines(res, out)
    if out.untested:
        return out
    out.notes = _coverage_notes(res, OTHER_PAPER_ALGOS, ())
    for o in others:
        check = _diff(mine, per_trial(res.done(o), curve_area), f"area I-TD3 − {_name(o)}", reps)
        if check is None:
            out.notes.append(f"{_name(o)} recorded no learning curve")
        out.checks += [check] if check else []
    return out


def claim_bias_order(res: Results, high: str, low: str, reps: int, absolute: bool = False) -> Tested:
    """Bias of ``high`` above that of ``low`` (bias averaged over evaluation scenarios per trial);
    with ``absolute``, ``|bias|`` of ``high`` above that of ``low`` (``low`` is more accurate)."""
    bar = "|" if absolute else ""
    what = f"{bar}bias({_name(high)}){bar} − {bar}bias({_name(low)}){bar}"
    out = Tested(f"bias(Q − discounted return, mean over evaluation scenarios) per seed: {what} > 0",
                 digits=2)
    out.untested = _require(res, [high, low])
    if out.untested:
        return out
    measure = (lambda t: None if trial_bias(t) is None else abs(trial_bias(t))) if absolute else trial_bias
    check = _diff(per_trial(res.done(high), measure), per_trial(res.done(low), measure),
                  f"{bar}bias {_name(high)}{bar} − {bar}bias {_name(low)}{bar}", reps)
    if check is None:
        out.untested = "no Q-value bias recorded"
    out.checks += [check] if check else []
    return out


def _all_of(first: Tested, second: Tested) -> Tested:
    """One claim tested two ways: it holds only if both tests' comparisons hold."""
    return Tested(f"{first.tested}; and {second.tested}", first.checks + second.checks,
                  first.notes + second.notes, first.untested or second.untested, first.digits)


def mean_sr(res: Results) -> Callable[[Trial], float | None]:
    """Per trial, SR averaged over the scenarios every finished trial evaluated."""
    tasks, _ = sr_matrices(res)
    return lambda t: float(np.mean([t.eval_value(s, "SR") for s in tasks])) if tasks else None


def claim_ablation(res: Results, variant: str, base: str, reps: int) -> Tested:
    """Our ablation: ``variant`` beats ``base`` in SR averaged over the evaluation scenarios."""
    out = Tested(f"our ablation: SR averaged over the evaluation scenarios per seed: "
                 f"SR({variant}) − SR({base}) > 0")
    out.untested = _require(res, [variant, base])
    if out.untested:
        return out
    score = mean_sr(res)
    check = _diff(per_trial(res.done(variant), score), per_trial(res.done(base), score),
                  f"mean SR {variant} − {base}", reps)
    if check is None:
        out.untested = "no scenario evaluated by every trial"
    out.checks += [check] if check else []
    return out


_TESTS: dict[str, Callable[[Results, int], Tested]] = {
    "highest-sr-env1": lambda r, n: claim_best(r, "SR", paper.ENVIRONMENT_I, n),
    "sr-declines-env1": lambda r, n: claim_declines(r, "E1", "E4", n),
    "smallest-drop-env1": lambda r, n: claim_smallest_drop(r, "E1", "E4", n),
    "lower-ar-env1": claim_lower_ar,
    "sr-declines-env2": lambda r, n: claim_declines(r, "E5", "E8", n),
    "smallest-drop-env2": lambda r, n: claim_smallest_drop(r, "E5", "E8", n),
    "highest-sr-env2": lambda r, n: claim_best(r, "SR", paper.ENVIRONMENT_II, n),
    "lowest-cr-env2": lambda r, n: claim_best(r, "CR", paper.ENVIRONMENT_II, n),
    "faster-convergence": claim_faster,
    # the mean target raises TD3's estimate (first) and that makes it more accurate (second)
    "no-underestimation": lambda r, n: _all_of(claim_bias_order(r, "itd3", "td3", n),
                                               claim_bias_order(r, "td3", "itd3", n, absolute=True)),
    "no-overestimation": lambda r, n: claim_bias_order(r, "ddpg", "itd3", n),
    "ablation-mean-target": lambda r, n: claim_ablation(r, "td3-mean", "td3", n),
    "ablation-per": lambda r, n: claim_ablation(r, "td3-per", "td3", n),
}


def verdicts(res: Results, reps: int = 2000) -> dict[str, Tested]:
    """Every claim of :data:`uavpath.experiments.paper.CLAIMS` tested on ``res``, by claim id."""
    return {c.id: _TESTS[c.id](res, reps) for c in paper.CLAIMS}


def section_verdicts(doc: Doc, ctx: Context, tested: dict[str, Tested]) -> None:
    """One row per claim: the paper's words, what we tested, the numbers and the verdict."""
    doc.heading("Verdicts on the paper's claims")
    doc.para("Each comparison is an interval (95% bootstrap over seeds) of a difference that the claim "
             "says is positive: it **holds** if the whole interval is above 0, **does not hold** if the "
             "whole interval is below 0, and is **not resolved** otherwise (more seeds would narrow it). "
             "A claim holds if all its comparisons hold and does not hold if any does not; with 1 seed "
             "there is no interval and nothing is resolved. The intervals are not corrected for "
             "multiple comparisons: a claim of 12 comparisons that 'does not hold' because of one of "
             "them is weaker evidence than one whose every comparison goes against it, so every "
             "comparison is listed. The paper's own difference is in parentheses. "
             "Rows marked *ours* are ablations this project adds, not claims of the paper.")
    rows = []
    for c in paper.CLAIMS:
        t = tested[c.id]
        numbers = [ch.text(t.digits) for ch in t.checks] + [f"note: {n}" for n in t.notes]
        rows.append([f"`{c.id}`" + ("" if c.paper else " (ours)"), [f"“{c.quote}”", f"({c.where})"],
                     t.tested, numbers or ["–"], f"**{t.verdict}**"])
    doc.table(["claim", "paper's words", "what we tested", "numbers", "verdict"], rows, left=5)


def _summary(tested: dict[str, Tested]) -> str:
    counts: dict[str, int] = {}
    for t in tested.values():
        v = t.verdict
        label = next((k for k in ("not resolved", "not tested") if v.startswith(k)), v)
        counts[label] = counts.get(label, 0) + 1
    order = ("holds", "does not hold", "not resolved", "not tested")
    return ", ".join(f"{counts[k]} {k}" for k in order if k in counts)


# =========================================================================== entry point


def build(results_dir: str | Path, out_dir: str | Path | None = None, reps: int = 2000) -> Doc:
    """The report of ``results_dir`` as a :class:`Doc`; its figures are written under ``<out>/figures/``."""
    res = load(results_dir)
    out = Path(out_dir) if out_dir is not None else res.dir
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(res, out, colours(res.algos), reps)
    tested = verdicts(res, reps)
    doc = Doc(f"Benchmark report: {res.bench.get('name') or res.dir.name}")
    ours = sum(not c.paper for c in paper.CLAIMS)
    doc.para(f"Results folder `{res.dir}`. Verdicts on {len(tested) - ours} claims of the paper and {ours} "
             f"ablations of ours: {_summary(tested)} (details in the last section).")
    section_header(doc, ctx)
    section_tables(doc, ctx)
    section_aggregate(doc, ctx)
    section_training(doc, ctx)
    section_trajectories(doc, ctx)
    section_time_to_threshold(doc, ctx)
    section_q_bias(doc, ctx)
    section_verdicts(doc, ctx, tested)
    return doc


def write(results_dir: str | Path, out_dir: str | Path | None = None, reps: int = 2000) -> tuple[Path, Path]:
    """Write ``report.md`` and a self-contained ``report.html`` for a benchmark results folder.

    Args:
      results_dir: the ``--out`` folder of ``uavpath benchmark``.
      out_dir: where to write the report and its ``figures/``; default ``results_dir``.
      reps: bootstrap replicates of every interval.

    Returns:
      The paths of ``report.md`` and ``report.html``.

    Raises:
      ReportError: ``results_dir`` has no readable ``benchmark.json``.
    """
    out = Path(out_dir) if out_dir is not None else Path(results_dir)
    doc = build(results_dir, out, reps)
    md, page = out / "report.md", out / "report.html"
    files.atomic_write_text(md, doc.markdown())
    files.atomic_write_text(page, doc.html(out))
    return md, page
