"""Write docs/settings.md, the reference of every setting, from the config dataclasses.

    python tools/settings_reference.py            # rewrite docs/settings.md
    python tools/settings_reference.py --check    # exit 1 if it is out of date

Run it from any folder with uavpath importable (``.venv/bin/python`` of an editable install).

Each table lists a dataclass's fields in source order: its name, type and default (read with
:func:`dataclasses.fields`) and its description: the comment on the field's line and the block
of comments right above it; a field with neither, right after one with a block, belongs to that
block's group; the few fields whose source says nothing are described in :data:`NOTES`.
``tests/test_docs.py`` fails when the file differs from what this script writes, or when a field
has no description, so a changed dataclass and its reference cannot drift apart.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import io
import json
import re
import sys
import textwrap
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "settings.md"

# Descriptions of the fields whose source carries no comment, keyed "Class.field".
NOTES = {
    "RunConfig.algo": "the learner: a preset name of `uavpath.agents.PRESETS` (`uavpath train --algo`)",
    "RunConfig.scenario": "a scenario name (E0-E8), a scenario TOML file, or a comma-separated mixture "
                          "(`E1,E8,E8`: a name listed twice gets twice the environments)",
    "RunConfig.seed": "training worlds, initial weights and exploration; the test flies the worlds of "
                      "seed + 1 000 000, validation those of seed + 2 000 000",
    "RunConfig.n_envs": "environments stepped side by side (a multiple of the mixture's length)",
    "RunConfig.progress": "show a progress bar (`--no-progress` turns it off)",
    "TD3Config.noise_clip": "clip of the target policy smoothing noise (0 with `policy_noise` 0)",
    "tau": "Polyak rate of the target networks (eq. 8; Table 1)",
    "gamma": "discount factor (Table 1)",
    "actor_lr": "Adam learning rate of the actor (Table 1)",
    "critic_lr": "Adam learning rate of the critics (Table 1)",
    "batch_size": "minibatch size (Table 1)",
    "hidden": "hidden layer widths of the actor and the critics (the paper gives none)",
    "replay": "the replay buffer: the `[agent.replay]` table, or just its `kind` as a string",
    "SACConfig.alpha_lr": "Adam learning rate of the entropy temperature",
    "SACConfig.init_alpha": "initial entropy temperature",
    "SACConfig.learning_starts": "uniform random actions, and no updates, before this env step",
    "ReplayConfig.alpha": "priority exponent α of P(i) = p_i^α / Σ p^α (eq. 10)",
    "ReplayConfig.beta": "importance-sampling exponent β at the start (eq. 12); it grows linearly to 1",
    "ReplayConfig.beta_steps": "added transitions over which β grows to 1",
    "ReplayConfig.eps": "ε of the priority p = |δ| + ε",
    "EnvConfig.lidar_sees_ground": "the ground (z = 0) stops the downward rays like an obstacle",
}


def field_comments(cls: type) -> dict[str, str]:
    """``{field: description}`` from the comments of ``cls``'s source and :data:`NOTES`."""
    source = textwrap.dedent(inspect.getsource(cls))
    lines = source.splitlines()
    inline = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT and lines[tok.start[0] - 1].lstrip() != tok.string:
            inline[tok.start[0]] = tok.string.lstrip("#").strip()
    body = ast.parse(source).body[0].body
    out, group = {}, None
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            group = None
            continue
        name, above, i = node.target.id, [], node.lineno - 2
        while i >= 0 and lines[i].lstrip().startswith("#"):
            above.insert(0, lines[i].lstrip().lstrip("#").strip())
            i -= 1
        if above:
            group = name
        elif i >= 0 and not lines[i].strip():
            group = None
        note = NOTES.get(f"{cls.__name__}.{name}", NOTES.get(name, ""))
        own = " ".join([*above, inline.get(node.lineno, "")]).strip()
        out[name] = own or note or (f"see `{group}`" if group and group != name else "")
    return out


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "required"
    if dataclasses.is_dataclass(value):
        return f"`{type(value).__name__}()`"
    return f"`{_toml(value)}`"


def _toml(value: object) -> str:
    """``value`` as a TOML file writes it (``None``: unset)."""
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def _cell(text: str) -> str:
    return re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text).replace("``", "`").replace("|", "\\|")


def table(cls: type, skip: tuple[str, ...] = ()) -> list[str]:
    """The Markdown table of ``cls``'s fields; :class:`ValueError` if one has no description."""
    notes = {}  # a field's comment is in the class that declares it: a base's, unless cls says its own
    for base in reversed([b for b in cls.__mro__ if dataclasses.is_dataclass(b)]):
        notes.update({k: v for k, v in field_comments(base).items() if v})
    rows = ["| setting | type | default | description |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        if not notes.get(f.name):
            raise ValueError(f"{cls.__name__}.{f.name} has no description: comment it in the source "
                             f"or add it to NOTES in {Path(__file__).name}")
        cells = [f"`{f.name}`", f"`{_cell(str(f.type))}`", _cell(_default(f)), _cell(notes[f.name])]
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def _doc(cls: type) -> str:
    return _cell(" ".join(inspect.cleandoc(cls.__doc__ or "").split()))


def documented() -> list[type]:
    """The config dataclasses the reference documents, in its order."""
    from uavpath.agents import learners
    from uavpath.agents.replay import ReplayConfig
    from uavpath.experiments.config import RunConfig
    from uavpath.world.config import EnvConfig

    return [RunConfig, *(learner.config for learner in learners.registered()), ReplayConfig, EnvConfig]


def stale_notes() -> list[str]:
    """Keys of :data:`NOTES` that name no field of a documented class (delete them)."""
    fields = {(cls.__name__, f.name) for cls in documented() for f in dataclasses.fields(cls)}
    names = {name for _, name in fields}
    return sorted(key for key in NOTES
                  if (tuple(key.split(".", 1)) not in fields if "." in key else key not in names))


def render() -> str:
    """The text of docs/settings.md."""
    from uavpath.agents import PRESETS, learners
    from uavpath.agents.replay import ReplayConfig
    from uavpath.experiments.config import RunConfig
    from uavpath.world.config import EnvConfig

    out = [
        "# Settings reference",
        "",
        "<!-- Generated by `python tools/settings_reference.py` from the config dataclasses; do not",
        "edit by hand. tests/test_docs.py fails when this file is out of date. -->",
        "",
        "Every setting of a run, in the tables of a `--config` TOML file (see [Training](training.md)):",
        "`[run]`, `[agent]` (with `[agent.replay]`) and `[env]`. A scenario TOML file takes the same",
        "`[env]` table. Python users pass the same names to the dataclasses named below.",
        "",
        f"## `[run]`: `{RunConfig.__module__}.{RunConfig.__qualname__}`",
        "",
        _doc(RunConfig),
        "",
        *table(RunConfig, skip=("agent", "env")),
        "",
        "`agent` and `env` are the `[agent]` and `[env]` tables below.",
    ]
    configs = [learner.config for learner in learners.registered()]
    for i, cls in enumerate(configs):
        names = ", ".join(f"`{n}`" for n, preset in PRESETS.items() if type(preset) is cls)
        # Siblings of one base (ppo-gru's and ppo's OnPolicyConfig): the second lists only the
        # fields it adds to the base the first one's table holds.
        base = next((b for b in cls.__mro__[1:] if dataclasses.is_dataclass(b)
                     and any(issubclass(c, b) for c in configs[:i])), None)
        first = None if base is None else next(c for c in configs[:i] if issubclass(c, base))
        inherited = () if base is None else tuple(f.name for f in dataclasses.fields(base))
        out += [
            "",
            f"## `[agent]` of {names}: `{cls.__module__}.{cls.__qualname__}`",
            "",
            _doc(cls),
            "The defaults are the class's; each preset name sets some of them (`uavpath.agents.PRESETS`).",
            *([] if base is None else [f"Every setting of `{base.__qualname__}` (in `{first.__qualname__}` "
                                       "above), with the same defaults, and:"]),
            "",
            *table(cls, skip=inherited),
        ]
    out += [
        "",
        f"## `[agent.replay]`: `{ReplayConfig.__module__}.{ReplayConfig.__qualname__}`",
        "",
        _doc(ReplayConfig),
        "",
        *table(ReplayConfig),
        "",
        f"## `[env]`: `{EnvConfig.__module__}.{EnvConfig.__qualname__}`",
        "",
        _doc(EnvConfig),
        "",
        *table(EnvConfig),
        "",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/settings.md is out of date")
    args = parser.parse_args(argv)
    text = render()
    status = 0
    if args.check and OUT.read_text(encoding="utf-8") != text:
        print(f"{OUT.relative_to(ROOT)} is out of date: run python tools/settings_reference.py",
              file=sys.stderr)
        status = 1
    elif not args.check:
        OUT.write_text(text, encoding="utf-8")
        print(f"wrote {OUT.relative_to(ROOT)}")
    if stale_notes():
        print(f"NOTES in {Path(__file__).name} names fields that are gone, delete them: "
              f"{', '.join(stale_notes())}", file=sys.stderr)
        status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
