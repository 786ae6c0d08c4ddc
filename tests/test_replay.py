"""Replay buffers: circular storage, PER sampling law (chi-square), weights, priorities, β."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavpath.agents import replay
from uavpath.validate import ConfigError

OBS, ACT = 3, 2


def transitions(values):
    """A batch of transitions whose every field encodes ``values`` (n,)."""
    v = jnp.asarray(values, jnp.float32)
    return replay.Transition(
        obs=jnp.repeat(v[:, None], OBS, 1),
        action=jnp.repeat(v[:, None], ACT, 1),
        reward=v,
        next_obs=jnp.repeat(v[:, None], OBS, 1) + 0.5,
        terminated=v > 100,
    )


EXAMPLE = jax.tree.map(lambda x: x[0], transitions([0.0]))


def jitted(rb):
    """The buffer's functions compiled (eager dispatch of the tree updates is slow)."""
    return replay.Replay(rb.init, jax.jit(rb.add), jax.jit(rb.sample, static_argnums=2), jax.jit(rb.update))


def filled(rb, n):
    return rb.add(rb.init(EXAMPLE), transitions(np.arange(n)))


def draw(rb, state, n_batches=400, batch=500, seed=0):
    """``n_batches × batch`` sampled indices and weights."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n_batches)
    _, idx, w = jax.jit(jax.vmap(lambda k: rb.sample(state, k, batch)))(keys)
    return np.asarray(idx).ravel(), np.asarray(w)


def chi2_critical(df, z=3.090232):
    """Upper 0.999 quantile of χ²(df) by the Wilson–Hilferty cube approximation."""
    return df * (1 - 2 / (9 * df) + z * math.sqrt(2 / (9 * df))) ** 3


def chi2_stat(idx, probs):
    counts = np.bincount(idx, minlength=len(probs))
    expected = len(idx) * np.asarray(probs)
    return float(np.sum((counts - expected) ** 2 / expected))


def test_chi2_critical_matches_table():
    # Tabulated 0.999 quantiles: df 5 → 20.515, df 10 → 29.588, df 30 → 59.703.
    for df, table in ((5, 20.515), (10, 29.588), (30, 59.703)):
        assert chi2_critical(df) == pytest.approx(table, rel=0.02)


def test_uniform_is_circular():
    rb = jitted(replay.uniform(capacity=5))
    state = filled(rb, 7)  # slots hold 5, 6, 2, 3, 4
    assert int(state.size) == 5 and int(state.pos) == 2 and int(state.added) == 7
    np.testing.assert_array_equal(state.data.reward, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(state.data.next_obs[:, 0], [5.5, 6.5, 2.5, 3.5, 4.5])
    batch, idx, w = rb.sample(state, jax.random.PRNGKey(0), 64)
    np.testing.assert_array_equal(batch.reward, state.data.reward[idx])
    np.testing.assert_array_equal(w, 1.0)


def test_uniform_samples_only_filled_slots():
    rb = replay.uniform(capacity=16)
    idx, _ = draw(rb, filled(rb, 3), n_batches=20)
    assert set(idx) == {0, 1, 2}


def test_proportional_frequencies_chi_square():
    alpha = 0.7
    rb = jitted(replay.prioritized(capacity=12, alpha=alpha))  # 12 → 16 leaves: padding must stay unused
    state = filled(rb, 10)
    td = np.array([0.1, 2.0, 0.5, 0.0, 1.0, 3.0, 0.2, 0.7, 1.5, 0.05], np.float32)
    state = rb.update(state, jnp.arange(10), jnp.asarray(td))
    p = (td + 1e-6) ** alpha
    probs = p / p.sum()
    idx, _ = draw(rb, state)
    assert idx.max() < 10
    assert chi2_stat(idx, probs) < chi2_critical(len(probs) - 1)
    # The same test rejects a law that is only slightly off (α = 0.6 instead of 0.7).
    q = (td + 1e-6) ** 0.6
    assert chi2_stat(idx, q / q.sum()) > chi2_critical(len(probs) - 1)


def test_importance_weights_hand_computed():
    rb = jitted(replay.prioritized(capacity=4, alpha=1.0, beta=0.5, beta_steps=10**6))
    state = rb.update(filled(rb, 4), jnp.arange(4), jnp.array([1.0, 2.0, 3.0, 4.0]))
    _, idx, w = rb.sample(state, jax.random.PRNGKey(3), 64)
    p = np.array([1.0, 2.0, 3.0, 4.0]) + 1e-6
    beta = 0.5 + 0.5 * 4 / 10**6  # four transitions added so far
    raw = (4 * p[np.asarray(idx)] / p.sum()) ** -beta  # eq. 12: (N · P(j))^-β
    np.testing.assert_allclose(w, raw / raw.max(), rtol=1e-5)
    assert float(np.max(w)) == 1.0


def test_beta_anneals_linearly_to_one():
    rb = jitted(replay.prioritized(capacity=4, alpha=1.0, beta=0.2, beta_steps=100))

    def weights_after(n_added):
        state = rb.update(filled(rb, 4), jnp.arange(4), jnp.array([1.0, 1.0, 1.0, 3.0]))
        state = state._replace(added=jnp.asarray(n_added, jnp.int32))
        # Sample enough that both a p = 1 and the p = 3 item appear: w(p=1) / w(p=3) = 3^β.
        _, idx, w = rb.sample(state, jax.random.PRNGKey(0), 256)
        idx, w = np.asarray(idx), np.asarray(w)
        return w[idx == 0][0] / w[idx == 3][0]

    for added, beta in ((0, 0.2), (50, 0.6), (100, 1.0), (1000, 1.0)):
        assert weights_after(added) == pytest.approx(3.0**beta, rel=1e-4)


def test_new_items_get_running_max_priority():
    alpha = 0.5
    rb = jitted(replay.prioritized(capacity=8, alpha=alpha, eps=0.01))
    state = filled(rb, 3)
    np.testing.assert_allclose(state.priority[:3], 1.0)  # nothing seen yet: p = 1
    state = rb.update(state, jnp.array([0, 1]), jnp.array([-3.0, 0.5]))  # |δ| is used
    np.testing.assert_allclose(state.priority[:3], [3.01, 0.51, 1.0], rtol=1e-6)
    state = rb.update(state, jnp.array([0]), jnp.array([0.1]))  # the max is a running max
    state = rb.add(state, transitions([7.0]))
    assert float(state.priority[3]) == pytest.approx(3.01)
    assert float(state.tree[8 + 3]) == pytest.approx(3.01**alpha)


_tree_set, _tree_find = jax.jit(replay.tree_set), jax.jit(replay.tree_find)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 9), st.floats(0.0, 100.0)), min_size=1, max_size=30))
def test_sum_tree_stays_consistent(writes):
    tree = jnp.zeros(32)
    for i, v in writes:
        tree = _tree_set(tree, jnp.array([i]), jnp.array([v], jnp.float32))
    t = np.asarray(tree)
    for node in range(1, 16):
        assert t[node] == pytest.approx(t[2 * node] + t[2 * node + 1], rel=1e-5, abs=1e-5)
    leaves = t[16:]
    mass = jnp.linspace(0.0, t[1], 101)[:-1]
    found = np.asarray(_tree_find(tree, mass))
    assert np.all(leaves[found] > 0) or t[1] == 0


def _binary_refresh(leaves: np.ndarray) -> np.ndarray:
    """A sum tree built level by level in float32, the layout tree_set documents."""
    n = len(leaves)
    tree = np.zeros(2 * n, np.float32)
    tree[n:] = leaves
    for node in range(n - 1, 0, -1):
        tree[node] = tree[2 * node] + tree[2 * node + 1]
    return tree


@pytest.mark.parametrize("n_leaves", [2, 8, 128, 2048])  # depths 1, 3, 7 (4 + 3), 11 (4 + 4 + 3)
def test_blocked_sum_tree_against_brute_force(n_leaves):
    rng = np.random.default_rng(n_leaves)
    leaves = rng.uniform(0, 5, n_leaves).astype(np.float32) * (rng.uniform(size=n_leaves) > 0.4)
    leaves[-1] = 0.0  # an empty last slot: rounding past the end must not land on it
    tree = _tree_set(jnp.zeros(2 * n_leaves), jnp.arange(n_leaves), jnp.asarray(leaves))
    np.testing.assert_array_equal(np.asarray(tree), _binary_refresh(leaves))  # bit-identical sums
    idx = rng.integers(0, n_leaves, 64)  # with duplicates
    values = rng.uniform(0, 5, 64).astype(np.float32)
    tree = _tree_set(tree, jnp.asarray(idx), jnp.asarray(values))
    t = np.asarray(tree)
    np.testing.assert_array_equal(t, _binary_refresh(t[n_leaves:]))
    for i in np.unique(idx):
        assert t[n_leaves + i] in values[idx == i]
    # Every mass lands in the leaf whose prefix-sum interval holds it (exact cumsum as reference,
    # masses kept 1e-4 of the total away from interval ends so rounding cannot decide).
    cdf = np.cumsum(t[n_leaves:].astype(np.float64))
    mass = rng.uniform(0, cdf[-1], 4000)
    gap = np.min(np.abs(mass[:, None] - cdf[None, :]), axis=1)
    mass = mass[gap > 1e-4 * cdf[-1]]
    found = np.asarray(_tree_find(tree, jnp.asarray(mass, jnp.float32)))
    np.testing.assert_array_equal(found, np.searchsorted(cdf, mass, side="right"))
    # Masses at or past the total (float rounding) go to the last non-empty leaf, never an empty one.
    edge = np.asarray(_tree_find(tree, jnp.asarray([t[1], t[1] * (1 + 1e-6), np.nextafter(t[1], 0)])))
    assert np.all(t[n_leaves + edge] > 0)


def test_rank_based_frequencies_and_order():
    alpha = 0.7
    rb = jitted(replay.rank_based(capacity=10, alpha=alpha))
    state = filled(rb, 8)
    td = np.array([0.3, 5.0, 0.1, 2.0, 0.9, 0.05, 1.2, 0.6], np.float32)
    state = rb.update(state, jnp.arange(8), jnp.asarray(td))
    rank = np.empty(8)
    rank[np.argsort(-td)] = np.arange(1, 9)  # eq. 11: rank 1 is the largest |δ|
    p = rank**-alpha
    idx, _ = draw(rb, state)
    assert idx.max() < 8
    assert chi2_stat(idx, p / p.sum()) < chi2_critical(7)
    counts = np.bincount(idx, minlength=8)
    np.testing.assert_array_equal(np.argsort(-counts), np.argsort(-td))


def test_rank_based_weights():
    rb = jitted(replay.rank_based(capacity=4, alpha=1.0, beta=1.0))
    state = rb.update(filled(rb, 3), jnp.arange(3), jnp.array([1.0, 3.0, 2.0]))
    _, idx, w = rb.sample(state, jax.random.PRNGKey(1), 128)
    rank = np.array([3, 1, 2])[np.asarray(idx)]
    prob = (1 / rank) / (1 + 1 / 2 + 1 / 3)
    raw = 1 / (3 * prob)
    np.testing.assert_allclose(w, raw / raw.max(), rtol=1e-5)


def test_make_and_config_validation():
    assert replay.make(replay.ReplayConfig("rank", capacity=4)).init(EXAMPLE).tree.shape == (0,)
    assert replay.make(replay.ReplayConfig("prioritized", capacity=5)).init(EXAMPLE).tree.shape == (16,)
    with pytest.raises(ConfigError, match="replay.kind"):
        replay.ReplayConfig("greedy")
    with pytest.raises(ConfigError, match="replay.alpha"):
        replay.ReplayConfig(alpha=1.5)
    with pytest.raises(ConfigError, match="replay.capacity"):
        replay.ReplayConfig(capacity=0)


# --- n-step returns ---------------------------------------------------------------------
def interleaved_episodes(n_envs, vector_steps, seed):
    """What a training loop writes: one row per environment per vector step, each env running
    episodes of random lengths that end terminated or truncated. Returns the rows in write order
    and, per row, (env, episode id, step within the env's stream): the reference's bookkeeping."""
    rng = np.random.default_rng(seed)
    rows, where = [], []
    streams = [[] for _ in range(n_envs)]
    state = [dict(obs=rng.normal(size=OBS), left=int(rng.integers(1, 7)), ep=0) for _ in range(n_envs)]
    for _ in range(vector_steps):
        for e, s in enumerate(state):
            s["left"] -= 1
            ended = s["left"] == 0
            terminated = ended and bool(rng.integers(2))
            next_obs = rng.normal(size=OBS)  # the true next (or final) observation
            rows.append((s["obs"], rng.normal(size=ACT), rng.normal(), next_obs, terminated))
            where.append((e, s["ep"], len(streams[e])))
            streams[e].append((len(rows) - 1, s["ep"], terminated))
            if ended:  # autoreset: the next row starts from a fresh observation
                s.update(obs=rng.normal(size=OBS), left=int(rng.integers(1, 7)), ep=s["ep"] + 1)
            else:
                s["obs"] = next_obs
    return rows, where, streams


@pytest.mark.parametrize("n_envs, capacity, n", [(3, 40, 4), (2, 64, 1), (2, 64, 3), (1, 17, 3), (4, 50, 6)])
def test_n_step_returns_match_a_walk_over_each_environments_episodes(n_envs, capacity, n):
    """``replay.n_step`` against the definition, computed from episode bookkeeping the buffer
    never sees: Σ γ^k r_k over the next steps of the same episode (at most n, only rows already
    written), bootstrapped from the last one's next_obs with γ^m unless it terminated. The buffer
    has wrapped (capacity not a multiple of the env count in three cases) or is part filled."""
    gamma, vector_steps = 0.9, 23
    rows, where, streams = interleaved_episodes(n_envs, vector_steps, seed=n_envs + n)
    rb = replay.uniform(capacity)
    state = rb.init(EXAMPLE)
    f32 = lambda x: jnp.asarray(np.asarray(x), jnp.float32)  # noqa: E731
    for v in range(vector_steps):
        block = rows[v * n_envs:(v + 1) * n_envs]
        state = rb.add(state, replay.Transition(*(f32([r[i] for r in block]) for i in range(4)),
                                                jnp.asarray([r[4] for r in block])))
    slots = np.arange(min(capacity, len(rows)))  # the filled slots
    written = slots if len(rows) <= capacity else len(rows) - capacity + (slots - len(rows)) % capacity
    batch = jax.tree.map(lambda buf: buf[slots], state.data)
    got = jax.jit(replay.n_step, static_argnums=(3, 5))(state, batch, jnp.asarray(slots), n, gamma, n_envs)
    for slot, r in zip(slots, written, strict=True):
        e, ep, k0 = where[r]
        ret, m, last = 0.0, 0, r
        for row, row_ep, _ in streams[e][k0:k0 + n]:
            if row_ep != ep:
                break
            ret, m, last = ret + gamma**m * rows[row][2], m + 1, row
            if rows[row][4]:
                break
        np.testing.assert_allclose(got.reward[slot], ret, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got.next_obs[slot], rows[last][3], rtol=1e-6)
        assert bool(got.terminated[slot]) == rows[last][4]
        np.testing.assert_allclose(got.discount[slot], gamma**m, rtol=1e-6)
        np.testing.assert_allclose(got.obs[slot], rows[r][0], rtol=1e-6)  # the start is kept
    assert got.discount.min() < gamma ** (n - 1) + 1e-6 if n > 1 else True


def test_bootstrap_discount_defaults_to_the_configs_gamma():
    one = jax.tree.map(lambda x: x[:2], transitions([1.0, 2.0]))
    assert replay.bootstrap_discount(one, 0.99) == 0.99
    d = jnp.asarray([0.5, 0.25])
    assert replay.bootstrap_discount(one._replace(discount=d), 0.99) is d


def test_n_step_stops_at_the_write_cursor_even_where_stale_rows_look_continuous():
    """A UAV hovering in place sees the same observation at every step, so the rows of the
    buffer's previous lap, just past the cursor, look like its continuation: only rows written
    after the sampled one may extend it."""
    rb = replay.uniform(10)
    still = jnp.zeros((14, OBS))
    state = rb.add(rb.init(EXAMPLE), replay.Transition(still, jnp.zeros((14, ACT)), jnp.arange(14.0), still,
                                                       jnp.zeros(14, bool)))
    idx = jnp.asarray([3, 2, 4])  # the newest row (the cursor is at 4), the one before, the oldest
    got = replay.n_step(state, jax.tree.map(lambda b: b[idx], state.data), idx, 3, 0.5, 1)
    np.testing.assert_allclose(got.reward, [13.0, 12 + 0.5 * 13, 4 + 0.5 * 5 + 0.25 * 6])
    np.testing.assert_allclose(got.discount, [0.5, 0.25, 0.125])


