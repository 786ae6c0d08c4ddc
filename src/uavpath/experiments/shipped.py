"""The best agent, shipped in the package: a trained actor and the manifest that says what it is.

``uavpath evaluate|render|show --policy best`` fly it, ``uavpath export best --onnx F`` writes
it as ONNX. It lives in ``uavpath/experiments/policies/best/`` (package data):

* ``actor.npz``: the actor MLP, ``layer{i}.w (in, out)`` and ``layer{i}.b (out,)`` in float32.
  Of a TD3-family learner π(s) = tanh(MLP(s)) (:func:`uavpath.agents.networks.actor_apply`); of
  ``sac`` the last layer gives (μ, raw log σ) and π(s) = tanh(μ(s)), SAC's greedy action
  (:func:`uavpath.agents.sac.act`), so both are π(s) = tanh(MLP(s)[:4]) with ReLU layers. Of
  ``ppo`` also ``obs_mean`` and ``obs_var (obs_size,)``, its running observation statistics,
  and π(s) = clip(MLP(x), −1, 1) with tanh layers on x = :func:`uavpath.agents.ppo.normalize`
  (s), the mean of its Gaussian (:func:`uavpath.agents.ppo.act`, greedy). A recurrent policy
  (``ppo-gru``) is not shipped: it has no ``obs -> action`` face;
* ``manifest.json``: the preset, the run's config, ``env`` (the env options the actor is flown
  with: the config's, less :data:`TRAINING_ONLY`), the training command and commit, the seed
  and env steps, the evaluation table it was shipped with, the versions that wrote it and the
  SHA-256 of ``actor.npz``; and
  ``sha256``, the SHA-256 of every other field (sorted, compact JSON: :func:`seal`), so that
  no field (say ``env.lidar_range``, which changes what the actor sees) changes unnoticed.

:func:`ship` writes both from a run folder and its ``uavpath evaluate --json`` file
(``research/presets/ship.py``); :func:`load` reads them back and refuses files that do not match
their manifest (hash, layer shapes, observation size), a manifest whose hash does not match,
of a version not in :data:`READS`, or lacking a field, with a one-line :class:`ShippedError`.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavpath import baselines, files
from uavpath.agents import PRESETS, learners, networks, ppo
from uavpath.experiments import evaluate, rundir
from uavpath.validate import UserError
from uavpath.world import env as core
from uavpath.world.config import EnvConfig

DIR = Path(__file__).resolve().parent / "policies" / "best"
WEIGHTS, MANIFEST = "actor.npz", "manifest.json"
FORMAT = "uavpath-shipped-policy"
VERSION = 3  # 2: the manifest carries the SHA-256 of its own fields; 3: a ppo actor may be shipped
READS = (2, 3)  # a version-2 manifest is of a tanh(MLP) actor, read as before
STATS = ("obs_mean", "obs_var")  # a ppo actor's observation statistics in actor.npz
# Env options of training only, which no observation holds (ppo's asymmetric critic): the
# manifest's config keeps them, its ``env`` (what the actor is flown with) does not.
TRAINING_ONLY = ("critic_obstacles",)
# The fields load reads, with their types; a manifest lacking one is refused naming it.
REQUIRED = {"algo": str, "config": dict, "env": dict, "obs_size": int, "env_steps_trained": int,
            "files": {WEIGHTS: {"sha256": str}}}  # the manifest's shape (uavpath.files.check_shape)


class ShippedError(UserError):
    """A shipped policy that cannot be written or read: an evaluation of another run, missing
    or damaged files, weights that do not match their manifest."""


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Actor:
    """The greedy policy as a rollout policy, ``obs (E, obs_size) -> action (E, 4)``:
    π(s) = tanh(MLP(s)[:4]), or with ``obs_stats`` (a ppo actor) clip(MLP(normalize(s)), −1, 1)."""

    params: Any  # list of {"w": (in, out), "b": (out,)}
    obs_stats: ppo.RunningStats | None = None  # a ppo actor's observation statistics

    def __call__(self, obs: jax.Array) -> jax.Array:
        if self.obs_stats is not None:  # ppo.act's greedy branch, on the same functions
            mean = ppo.policy_mean({"actor": self.params}, ppo.normalize(self.obs_stats, obs))
            return jax.numpy.clip(mean, -1.0, 1.0)
        # The whole last layer, then its first 4 outputs: SAC's act computes μ the same way, so
        # the shipped actor flies exactly as its run did (a 4-column matmul may round differently).
        return jax.numpy.tanh(networks.mlp_apply(self.params, obs)[..., : core.ACTION_SIZE])


def _learner(algo: Any, source: Path) -> learners.Learner:
    """The learner of learner preset ``algo`` (``uavpath.agents.PRESETS``); a
    :class:`ShippedError` naming ``source`` for another name."""
    if not isinstance(algo, str) or algo not in PRESETS:
        raise ShippedError(f"{source}: field 'algo' must name a learner preset ({', '.join(PRESETS)}), "
                           f"got {algo!r}")
    return learners.of(PRESETS[algo])


@dataclass(frozen=True)
class Shipped:
    """A loaded shipped policy: the actor, the env options it was trained with, its manifest."""

    actor: Actor
    env: dict[str, Any]  # EnvConfig overrides (e.g. lidar_rate): fly it only with these
    manifest: dict[str, Any]

    def make_params(self, scenario: Any) -> core.EnvParams:
        """The params of ``scenario`` with the options the actor's observation needs."""
        return core.make_params(scenario, **self.env)


def _weights_bytes(params: Any, obs_stats: ppo.RunningStats | None = None) -> bytes:
    arrays = {}
    for i, layer in enumerate(params):
        arrays[f"layer{i}.w"] = np.asarray(layer["w"], np.float32)
        arrays[f"layer{i}.b"] = np.asarray(layer["b"], np.float32)
    if obs_stats is not None:
        arrays["obs_mean"] = np.asarray(obs_stats.mean, np.float32)
        arrays["obs_var"] = np.asarray(obs_stats.var, np.float32)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # type: ignore[arg-type]  # why: no key is allow_pickle; mypy can't tell
    return buffer.getvalue()


def _read_weights(data: bytes, obs_size: int, outputs: int, source: Path,
                  stats: bool = False) -> tuple[list[dict[str, np.ndarray]], ppo.RunningStats | None]:
    """The layers, and with ``stats`` (a ppo actor) its observation statistics, of ``data``."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except Exception as exc:  # a damaged zip or array header
        raise ShippedError(f"{source}: not a readable weights file ({exc})") from None
    obs_stats = None
    if stats:
        found = {k: arrays.pop(k, None) for k in STATS}
        for name, a in found.items():
            if a is None or a.dtype != np.float32 or a.shape != (obs_size,) or not np.all(np.isfinite(a)):
                got = "lacks it" if a is None else f"got {a.dtype} {a.shape}"
                raise ShippedError(f"{source}: a ppo actor needs {name}, finite float32 "
                                   f"({obs_size},) ({got})")
        if np.any(found["obs_var"] < 0):
            raise ShippedError(f"{source}: obs_var holds negative variances")
        obs_stats = ppo.RunningStats(found["obs_mean"], found["obs_var"], np.zeros((), np.float32))  # type: ignore[arg-type]  # why: numpy leaves, as mean and var
    n = len(arrays) // 2
    if n < 1 or sorted(arrays) != sorted(f"layer{i}.{p}" for i in range(n) for p in "wb"):
        raise ShippedError(f"{source}: expected arrays layer0.w, layer0.b, ..., got {sorted(arrays)}")
    layers, width = [], obs_size
    for i in range(n):
        w, b = arrays[f"layer{i}.w"], arrays[f"layer{i}.b"]
        out = outputs if i == n - 1 else w.shape[-1]
        if w.dtype != np.float32 or b.dtype != np.float32 or w.shape != (width, out) or b.shape != (out,):
            raise ShippedError(f"{source}: layer {i} is w {w.dtype} {w.shape}, b {b.dtype} {b.shape}; "
                               f"expected float32 ({width}, {out}) and ({out},)")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ShippedError(f"{source}: layer {i} holds NaN or infinite weights")
        layers.append({"w": w, "b": b})
        width = out
    return layers, obs_stats


def ship(run_dir: str | Path, evaluation: dict[str, Any], preset: str, out_dir: str | Path = DIR,
         note: str = "") -> dict[str, Any]:
    """Write the actor of ``run_dir`` (its model-selected weights where it validated, else its last:
    :func:`uavpath.experiments.evaluate.load_run`) and its manifest into ``out_dir``.

    ``evaluation`` is the ``uavpath evaluate --json`` result of that run's policy (its table
    goes into the manifest); ``preset`` names the config the run was trained from. Refuses an
    evaluation of another run. Both files are written atomically, weights first; returns the
    manifest.
    """
    cfg, agent_cfg, agent, meta = evaluate.load_run(run_dir)
    learner = learners.of(agent_cfg)
    if not learner.ships:
        why = ("a recurrent policy carries a memory, which the shipped format has no place for"
               if learner.recurrent else "the shipped format holds MLP actors only")
        raise ShippedError(f"{run_dir}: {cfg.algo}: {why}; export it with `uavpath export RUN --onnx` "
                           "instead")
    if evaluation.get("env_steps_trained") != meta.get("env_step") or evaluation.get("algo") != cfg.algo:
        raise ShippedError(f"the evaluation is of {evaluation.get('algo')} at "
                           f"{evaluation.get('env_steps_trained')} env steps, the run is {cfg.algo} at "
                           f"{meta.get('env_step')}")
    run = rundir.read_manifest(run_dir)
    if learner.normalises_obs:
        data = _weights_bytes(agent.params["actor"], agent.obs_stats)
    else:
        data = _weights_bytes(agent.actor)
    env = {k: v for k, v in cfg.env.items() if k not in TRAINING_ONLY}
    params = core.make_params(cfg.scenarios[0], **env)
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "name": "best",
        "note": note,
        "preset": preset,
        "algo": cfg.algo,
        "config": cfg.to_dict(),
        "env": env,
        "obs_size": core.obs_size(params),
        "action_size": core.ACTION_SIZE,
        "hidden": list(agent_cfg.hidden),
        "seed": cfg.seed,
        "env_steps_trained": meta.get("env_step"),
        "checkpoint": meta["checkpoint"],
        "command": run.get("command"),
        "git": run.get("git"),
        "trained": run.get("started"),
        "evaluation": {
            "eval_seed": evaluation.get("eval_seed"),
            "shield": evaluation.get("shield", False),
            "scenarios": {name: {k: s[k] for k in ("episodes", "SR", "CR", "LR", "AR")}
                          for name, s in evaluation["scenarios"].items()},
        },
        "files": {WEIGHTS: {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}},
        "versions": rundir.versions(),
    }
    manifest = seal(manifest)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with files.atomic_writer(out_dir / WEIGHTS, binary=True) as f:
        f.write(data)
    files.atomic_write_text(out_dir / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def _manifest_hash(manifest: dict[str, Any]) -> str:
    rest = {k: v for k, v in manifest.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(rest, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def seal(manifest: dict[str, Any]) -> dict[str, Any]:
    """``manifest`` with ``sha256`` set to the SHA-256 of its other fields (sorted, compact JSON)."""
    return {**{k: v for k, v in manifest.items() if k != "sha256"}, "sha256": _manifest_hash(manifest)}


def _check_manifest(manifest: Any, source: Path) -> None:
    """Refuse (one line each) a manifest of another format or version, whose ``sha256`` does not
    match its fields, or that lacks a field :func:`load` reads."""
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ShippedError(f"{source}: not a {FORMAT} manifest")
    if manifest.get("version") not in READS or isinstance(manifest.get("version"), bool):
        raise ShippedError(f"{source}: format version {manifest.get('version')!r}; this uavpath reads "
                           f"versions {', '.join(map(str, READS))} (ship the policy again with this version)")
    if manifest.get("sha256") != _manifest_hash(manifest):
        raise ShippedError(f"{source}: its fields do not match its SHA-256: the manifest was changed or "
                           "damaged (ship the policy again rather than editing it)")
    try:
        files.check_shape(manifest, REQUIRED, source)
    except files.DamagedFile as exc:  # names the file and the key
        raise ShippedError(str(exc)) from None


def load(directory: str | Path = DIR) -> Shipped:
    """The shipped policy in ``directory`` (default: the package's best agent)."""
    directory = Path(directory)
    try:
        manifest = files.read_json(directory / MANIFEST)
        data = (directory / WEIGHTS).read_bytes()
    except FileNotFoundError as exc:
        missing = Path(exc.filename).name
        raise ShippedError(f"no shipped policy in {directory}: {missing} is missing") from None
    except files.DamagedFile as exc:  # not JSON, or not an object
        raise ShippedError(str(exc)) from None
    _check_manifest(manifest, directory / MANIFEST)
    want = manifest["files"][WEIGHTS]["sha256"]
    got = hashlib.sha256(data).hexdigest()
    if got != want:
        raise ShippedError(f"{directory / WEIGHTS}: SHA-256 {got[:12]}… does not match the manifest's "
                           f"{want[:12]}…: the weights were changed or damaged")
    env = dict(manifest["env"])
    try:
        EnvConfig.from_dict(env)  # an unknown key or a bad value: one line naming it
        obs_size = core.obs_size(core.make_params("E1", **env))
    except ValueError as exc:  # a ConfigError
        raise ShippedError(f"{directory / MANIFEST}: {exc}") from None
    if manifest.get("obs_size") != obs_size:
        raise ShippedError(f"{directory / MANIFEST}: obs_size {manifest.get('obs_size')}, but its env "
                           f"options {env} give {obs_size}")
    learner = _learner(manifest["algo"], directory / MANIFEST)
    if learner.normalises_obs and manifest["version"] < 3:
        raise ShippedError(f"{directory / MANIFEST}: a {learner.name} actor (with observation statistics) "
                           f"needs format version 3, got {manifest['version']}")
    layers, obs_stats = _read_weights(data, obs_size, learner.actor_heads * core.ACTION_SIZE,
                                      directory / WEIGHTS, learner.normalises_obs)
    return Shipped(Actor(*jax.tree.map(jax.numpy.asarray, (layers, obs_stats))), env, manifest)


def evaluate_shipped(best: Shipped, scenarios: list[str], episodes: int = 2000, seed: int = 0,
                     progress: bool = False, shield: bool = False) -> dict[str, Any]:
    """:func:`uavpath.experiments.evaluate.evaluate_policy` for the shipped policy: the same
    worlds (those of a run of seed ``seed``), metrics and layout, with ``algo`` ``"best"``; with
    ``shield``, behind :func:`uavpath.baselines.shield`."""
    base = seed + evaluate.EVAL_SEED_OFFSET
    results: dict[str, Any] = {
        "run": None, "algo": "best", "trained_on": best.manifest["config"].get("scenario"),
        "env_steps_trained": best.manifest["env_steps_trained"],
        "checkpoint": best.manifest.get("checkpoint"), "eval_seed": base, "shield": shield,
        "scenarios": {},
    }
    for name in scenarios:
        params = best.make_params(name)
        policy = baselines.shield(best.actor, params) if shield else best.actor
        with evaluate.progress_bar(name, episodes, progress) as on_batch:
            acc = evaluate.rollout_episodes(policy, params, evaluate.scenario_key(base, name), episodes,
                                            on_batch=on_batch)
        results["scenarios"][name] = evaluate.summarize(acc)
    return results
