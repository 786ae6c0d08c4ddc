"""Does the critic know better than the actor? Fly a run's kept agent with critic-chosen actions.

For each observation, ``K`` candidates ``tanh(μ + σ·ε_k)`` of a SAC agent's policy (ε_0 = 0,
the greedy action; the others fixed N(0, 1) draws, so the policy stays deterministic) are
scored by ``min(Q₁, Q₂)`` and the best is flown, on the run's own test worlds (those of
``uavpath evaluate``). ``K = 1`` is the greedy policy.

    python research/presets/critic_choice.py results/best/sac-weighted-s0 --k 32 --episodes 500
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from uavpath.agents import sac
from uavpath.experiments import evaluate, rollout
from uavpath.world import env as core


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class CriticChoice:
    """``obs (E, O) -> action (E, A)``: the candidate with the highest ``min_i Q_i``."""

    agent: sac.TrainState
    eps: jax.Array  # (K, A)

    def __call__(self, obs: jax.Array) -> jax.Array:
        mean, log_std = sac.gaussian_params(self.agent.actor, obs)
        candidates = jnp.tanh(mean[:, None] + jnp.exp(log_std)[:, None] * self.eps[None])  # (E, K, A)
        e, k, a = candidates.shape
        q = sac.q_value(self.agent, jnp.repeat(obs, k, 0), candidates.reshape(e * k, a)).reshape(e, k)
        return candidates[jnp.arange(e), jnp.argmax(q, axis=1)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir")
    parser.add_argument("--k", type=int, default=32, help="candidates per step (1: greedy)")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--scenarios", default="E6,E8")
    args = parser.parse_args()
    cfg, agent_cfg, agent, _ = evaluate.load_run(args.run_dir)
    if cfg.algo != "sac":
        parser.error(f"{args.run_dir} is a {cfg.algo} run: critic choice samples a SAC policy")
    eps = jax.random.normal(jax.random.PRNGKey(0), (args.k, 4)).at[0].set(0.0)
    policy = rollout.Greedy(agent_cfg, agent) if args.k == 1 else CriticChoice(agent, eps)
    for name in args.scenarios.split(","):
        params = core.make_params(name, **cfg.env)
        key = rollout.scenario_key(cfg.seed + evaluate.EVAL_SEED_OFFSET, name)
        figures = rollout.summarize(rollout.rollout_episodes(policy, params, key, args.episodes))
        print(f"{name}: K {args.k}, SR {figures['SR']:.1f} %, CR {figures['CR']:.1f} %")


if __name__ == "__main__":
    main()
