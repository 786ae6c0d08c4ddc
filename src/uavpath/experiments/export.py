"""A run's greedy policy as an ONNX graph, for flying it without JAX.

``uavpath export RUN_DIR --onnx policy.onnx`` runs :func:`export_run`. The graph maps
``observation (N, n) float32`` to ``action (N, 4) float32`` (``N`` a dynamic batch axis; ``n``
36, 50 with ``lidar_rate``, 53 with ``obs_position`` too: the manifest's ``input.shape``, and its
``env`` the options that give it, ``gymnasium.make(id, **manifest["env"])``) and computes exactly
the action ``algo.act(agent, obs, key, explore=False)`` gives: ``tanh`` of the actor MLP for the
TD3 family (``ddpg``, ``td3``, ``itd3`` and the ablations), ``tanh`` of the mean head for
``sac``, the mean clipped to [-1, 1] of the actor on the normalised observation for ``ppo``
(its running statistics folded into the graph). The graph is traced from that JAX function by
``jax2onnx`` (the weights become initializers), checked by ``onnx.checker``, and run by ``onnxruntime`` on
:data:`CHECK_OBSERVATIONS` random observations before anything is written: an export whose
actions differ from JAX's by more than :data:`TOLERANCE` is refused.

A recurrent policy (``ppo-gru``, :mod:`uavpath.agents.ppo_gru`) carries its memory in and
out: the graph maps ``(observation (N, n), hidden (N, H))`` to ``(action (N, 4), next_hidden
(N, H))``, ``hidden`` zeros at each episode's first step and ``next_hidden`` fed back at the next.
It is checked on :data:`CHECK_STEPS` steps of :data:`CHECK_OBSERVATIONS` / :data:`CHECK_STEPS`
episodes, its state fed back, against JAX's actions and states.

Beside the ``.onnx`` file, ``<name>.onnx.json`` records the algorithm, the run, the env steps
trained, the env options the observation needs, the observation and action layouts, the input
and output names, the opset, the
SHA-256 of the ``.onnx`` file and the versions that wrote it. Both files are written
atomically (:func:`uavpath.files.atomic_writer`).

``onnx``, ``onnxruntime`` and ``jax2onnx`` are the ``export`` extra
(``pip install "uavpath[export]"``), imported only when exporting.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavpath import files
from uavpath.agents import learners
from uavpath.experiments import checkpoint, config, evaluate, rollout, rundir, shipped
from uavpath.validate import UserError, extra_hint
from uavpath.world import env as core
from uavpath.world.observation import ObsLayout

OPSET = 17  # every operator used (Gemm, Add, Max, Split, Tanh) is older; ONNX Runtime >= 1.13 runs it
INPUT_NAME, OUTPUT_NAME = "observation", "action"
STATE_INPUT, STATE_OUTPUT = "hidden", "next_hidden"  # a recurrent policy's memory, in and out
BATCH_AXIS = "N"
CHECK_OBSERVATIONS = 1000  # random observations the exported graph is checked on
CHECK_STEPS = 5  # a recurrent graph's: 200 episodes of 5 steps, its state fed back
TOLERANCE = 1e-5  # largest |ONNX − JAX| accepted on them
MANIFEST_FORMAT = "uavpath-onnx-policy"
INSTALL_HINT = extra_hint("export")

ACTION_LAYOUT = ["forward", "right", "up", "rotation"]  # each in [-1, 1] (eq. 21)


class ExportError(UserError):
    """An export that cannot be made: the extra is missing, or the graph is not faithful."""


def _require() -> tuple[Any, Any, Any]:
    """``(onnx, onnxruntime, jax2onnx)``, or an :class:`ExportError` naming the extra."""
    try:
        import jax2onnx
        import onnx
        import onnxruntime
    except ImportError as exc:
        missing = f" (missing: {exc.name})" if exc.name else ""
        raise ExportError(
            f"exporting to ONNX needs the 'export' extra{missing}; install it with: {INSTALL_HINT}"
        ) from None
    return onnx, onnxruntime, jax2onnx


def greedy_function(agent_cfg, agent):
    """``obs (N, obs_size) -> action (N, action_size)``: the deterministic policy of ``agent``;
    of a recurrent one ``(obs, hidden (N, H)) -> (action, next_hidden)``."""
    policy = rollout.Greedy(agent_cfg, agent)
    if policy.recurrent:
        def step(obs: jax.Array, hidden: jax.Array) -> tuple[jax.Array, jax.Array]:
            hidden, action = policy.step(hidden, obs)
            return action, hidden

        return step
    algo = learners.of(agent_cfg).module
    key = jax.random.PRNGKey(0)  # unused without exploration

    def greedy(obs: jax.Array) -> jax.Array:
        return algo.act(agent, obs, key, explore=False)

    return greedy


def onnx_model(greedy, obs_size: int = core.OBS_SIZE, doc: str = "", state_size: int = 0):
    """The ONNX ``ModelProto`` of ``greedy: obs (N, obs_size) -> action (N, 4)`` (e.g.
    :func:`greedy_function`), checked by ``onnx.checker``; with ``state_size`` H of
    ``greedy: (obs, hidden (N, H)) -> (action, next_hidden)``."""
    onnx, _, jax2onnx = _require()
    inputs, outputs = [(BATCH_AXIS, obs_size)], [OUTPUT_NAME]
    if state_size:
        inputs, outputs = [*inputs, (BATCH_AXIS, state_size)], [*outputs, STATE_OUTPUT]
    model = jax2onnx.to_onnx(
        greedy, inputs, opset=OPSET, model_name="uavpath_policy",
        input_names=[INPUT_NAME, STATE_INPUT][: len(inputs)], output_names=outputs,
    )
    model.doc_string = doc
    onnx.checker.check_model(model, full_check=True)
    return model


def run_onnx(model_bytes: bytes, obs: np.ndarray) -> np.ndarray:
    """Actions of a serialised policy graph for ``obs (N, obs_size)``, by ONNX Runtime on CPU."""
    _, ort, _ = _require()
    session = ort.InferenceSession(model_bytes, providers=["CPUExecutionProvider"])
    return session.run([OUTPUT_NAME], {INPUT_NAME: np.asarray(obs, np.float32)})[0]


def run_onnx_steps(model_bytes: bytes, obs: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A recurrent graph run by ONNX Runtime on CPU over ``obs (K, N, obs_size)``, from ``hidden
    (N, H)``, each step's ``next_hidden`` fed back: ``(actions (K, N, 4), hidden states (K, N, H))``."""
    _, ort, _ = _require()
    session = ort.InferenceSession(model_bytes, providers=["CPUExecutionProvider"])
    actions, states = [], []
    for x in obs:
        action, hidden = session.run([OUTPUT_NAME, STATE_OUTPUT], {
            INPUT_NAME: np.asarray(x, np.float32), STATE_INPUT: np.asarray(hidden, np.float32)})
        actions.append(action)
        states.append(hidden)
    return np.stack(actions), np.stack(states)


def jax_steps(greedy, obs: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`run_onnx_steps` by the JAX function ``greedy: (obs, hidden) -> (action, next_hidden)``."""
    def one(h, x):
        action, h = greedy(x, h)
        return h, (action, h)

    return jax.device_get(jax.jit(lambda h, xs: jax.lax.scan(one, h, xs)[1])(hidden, obs))


def random_observations(params: core.EnvParams, n: int, seed: int = 0) -> np.ndarray:
    """``n`` observations uniform in the observation space's bounds (hit flags 0 or 1)."""
    low, high = core.observation_bounds(params)
    rng = np.random.default_rng(seed)
    obs = rng.uniform(low, high, (n, low.size)).astype(np.float32)
    obs[:, :14] = rng.integers(0, 2, (n, 14))  # ξ_i are flags
    return obs


def check_faithful(model_bytes: bytes, greedy, obs: np.ndarray, state_size: int = 0) -> float:
    """``max |ONNX − JAX|`` over ``obs`` against ``greedy`` (the function the graph was traced
    from); an :class:`ExportError` above :data:`TOLERANCE`. With ``state_size``, over
    :data:`CHECK_STEPS` steps of ``len(obs) / CHECK_STEPS`` episodes from zero states, of the
    actions and the states."""
    if state_size:
        obs = obs.reshape(CHECK_STEPS, -1, obs.shape[-1])
        zeros = np.zeros((obs.shape[1], state_size), np.float32)
        steps = run_onnx_steps(model_bytes, obs, zeros), jax_steps(greedy, obs, zeros)  # ONNX's, JAX's
        got, want = (np.concatenate([a.reshape(-1) for a in pair]) for pair in steps)
    else:
        got = run_onnx(model_bytes, obs)
        want = np.asarray(jax.jit(greedy)(obs))
    if got.shape != want.shape or got.dtype != np.float32:
        raise ExportError(f"the ONNX graph gives {got.dtype} {got.shape}, JAX float32 {want.shape}")
    diff = float(np.max(np.abs(got - want)))
    if not diff <= TOLERANCE:  # NaN fails too
        raise ExportError(f"the ONNX graph's actions differ from JAX's by {diff:.3g} (> {TOLERANCE:g})")
    return diff


def manifest_path(onnx_path: str | Path) -> Path:
    """``policy.onnx`` → ``policy.onnx.json``."""
    p = Path(onnx_path)
    return p.with_name(p.name + ".json")


def _export(greedy, params: core.EnvParams, onnx_path: str | Path, doc: str,
            about: dict[str, Any], state_size: int = 0) -> dict[str, Any]:
    """Trace ``greedy``, check it on random observations, then write the graph and its
    manifest (``about`` first, then the layouts, check and versions); returns the manifest.
    ``state_size``: a recurrent ``greedy``'s hidden state size (:func:`onnx_model`)."""
    model = onnx_model(greedy, core.obs_size(params), doc=doc, state_size=state_size)
    data = model.SerializeToString()
    diff = check_faithful(data, greedy, random_observations(params, CHECK_OBSERVATIONS), state_size)
    onnx_path = Path(onnx_path)
    recurrent = {}
    if state_size:
        shape = {"shape": [BATCH_AXIS, state_size], "dtype": "float32"}
        recurrent = {"state": {"input": {"name": STATE_INPUT, **shape},
                               "output": {"name": STATE_OUTPUT, **shape},
                               "initial": "zeros at each episode's first step",
                               "carry": f"feed {STATE_OUTPUT} back as {STATE_INPUT} at the next step"}}
    manifest = {
        "format": MANIFEST_FORMAT,
        "version": 1,
        "file": onnx_path.name,
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
        **about,
        "policy": ("greedy: (next_hidden, action) = algo.act(agent, hidden, obs, key, explore=False)"
                   if state_size else "greedy: algo.act(agent, obs, key, explore=False)"),
        "input": {"name": INPUT_NAME, "shape": [BATCH_AXIS, core.obs_size(params)], "dtype": "float32",
                  "obs_frame": params.obs_frame,
                  "layout": ObsLayout.of(params).describe(params.obs_frame)},
        "output": {"name": OUTPUT_NAME, "shape": [BATCH_AXIS, core.ACTION_SIZE], "dtype": "float32",
                   "range": [-1.0, 1.0], "layout": ACTION_LAYOUT},
        **recurrent,
        "opset": OPSET,
        "check": {"observations": CHECK_OBSERVATIONS, **({"steps": CHECK_STEPS} if state_size else {}),
                  "max_abs_difference": diff, "tolerance": TOLERANCE},
        "versions": rundir.versions(("uavpath", "jax", "jax2onnx", "onnx", "onnxruntime")),
    }
    with files.atomic_writer(onnx_path, binary=True) as f:
        f.write(data)
    files.atomic_write_text(manifest_path(onnx_path), json.dumps(manifest, indent=2) + "\n")
    return manifest


def export_run(run_dir: str | Path, onnx_path: str | Path) -> dict[str, Any]:
    """Write the greedy policy of ``run_dir`` (its model-selected weights where it validated, else its
    last: :func:`evaluate.load_run`) to ``onnx_path`` and its manifest to
    ``onnx_path + ".json"``; returns the manifest.

    Raises :class:`ExportError` without the ``export`` extra or if the graph's actions differ
    from JAX's; ``checkpoint.CheckpointError`` / ``rundir.RunDirError`` for a run folder that
    cannot be loaded. Nothing is written unless the graph passed both checks.
    """
    _require()
    rundir.read_manifest(run_dir)  # a missing or foreign folder is named as such first
    if checkpoint.latest(run_dir) is None:
        raise ExportError(f"{run_dir}: no checkpoint to export (the run stopped before its first one)")
    cfg, agent_cfg, agent, meta = evaluate.load_run(run_dir)
    env_steps = meta.get("env_step")
    about = {"algo": cfg.algo, "run_dir": str(Path(run_dir).resolve()), "seed": cfg.seed,
             "scenario_trained_on": cfg.scenario, "env_steps_trained": env_steps,
             "checkpoint": meta["checkpoint"], "hidden": list(agent_cfg.hidden),
             "env": {k: v for k, v in cfg.env.items() if k not in shipped.TRAINING_ONLY}}
    state_size = agent_cfg.gru_size if learners.of(agent_cfg).recurrent else 0
    if state_size:
        about["gru_size"] = state_size
    doc = f"uavpath {cfg.algo} greedy policy of {run_dir} ({env_steps} env steps)"
    return _export(greedy_function(agent_cfg, agent), config.first_params(cfg), onnx_path, doc, about,
                   state_size)


def export_shipped(best, onnx_path: str | Path) -> dict[str, Any]:
    """:func:`export_run` for a loaded shipped policy (:func:`uavpath.experiments.shipped.load`);
    its manifest also records the shipped weights' SHA-256."""
    _require()
    m = best.manifest
    about = {"algo": m["algo"], "run_dir": None, "shipped": m["name"], "seed": m["seed"],
             "scenario_trained_on": m["config"]["scenario"], "env_steps_trained": m["env_steps_trained"],
             "hidden": m["hidden"], "weights_sha256": next(iter(m["files"].values()))["sha256"],
             "env": dict(best.env)}
    actor = best.actor

    def greedy(obs: jax.Array) -> jax.Array:  # a plain function: jax2onnx hashes what it traces
        return actor(obs)

    doc = f"uavpath shipped policy {m['name']} ({m['algo']}, {m['env_steps_trained']} env steps)"
    return _export(greedy, best.make_params("E1"), onnx_path, doc, about)
