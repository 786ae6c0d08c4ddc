"""Print the table of every committed run and benchmark under results/: code commit and command.

    python research/runs.py > /tmp/runs.md      # the table of research/README.md

Each row reads ``run.json`` (a training run) or ``benchmark.json`` (a benchmark's results
folder; its trials' runs are not listed one by one): the commit of the code that made it
(``+dirty`` where the work tree had uncommitted changes) and the command as it was typed.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path


def row(path: Path, root: Path) -> str:
    record = json.loads(path.read_text())
    git = record.get("git") or {}
    commit = (git.get("commit") or "?")[:7] + ("+dirty" if git.get("dirty") else "")
    command = record.get("command") or []
    if command and command[0].endswith("uavpath"):
        command = ["uavpath", *command[1:]]
    text = shlex.join(command) if isinstance(command, list) else str(command)
    return f"| `{path.parent.relative_to(root)}` | {commit} | `{text}` |"


def main(root: Path = Path(".")) -> None:
    results = root / "results"
    benchmarks = sorted(results.rglob("benchmark.json"))
    inside = {b.parent for b in benchmarks}
    runs = [p for p in sorted(results.rglob("run.json")) if not inside & set(p.parents)]
    print("| folder | code commit | command |\n|---|---|---|")
    for path in sorted(benchmarks + runs):
        print(row(path, root))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("."))
