"""Colored exploration noise: the sampler against its stated spectrum, and the loop's use of it."""

import dataclasses

import jax
import numpy as np
import pytest

from uavpath.agents import PRESETS, functional, loop, noise, sac
from uavpath.agents.replay import ReplayConfig
from uavpath.validate import ConfigError


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0])
@pytest.mark.parametrize("steps", [64, 65])
def test_powerlaw_has_the_power_spectrum_it_states(beta, steps):
    """Averaged over 4000 draws, every frequency bin's power |rfft(y)_k|² is the stated
    2 f_k^(−β) / σ² (the lowest bin at f = 1/steps) within 10 %, so the log-log slope of the
    spectrum is −β; σ is recomputed here from the spectrum, not taken from the module."""
    y = np.asarray(noise.powerlaw(jax.random.key(3), beta, (4000, steps)), np.float64)
    power = np.mean(np.abs(np.fft.rfft(y, axis=-1)) ** 2, axis=0)
    f = np.fft.rfftfreq(steps)
    f[0] = 1.0 / steps
    amplitude = f ** (-beta / 2)
    # Parseval over the full spectrum without the mean's bin, the even length's Nyquist bin once
    one_sided = amplitude[1:] ** 2 * np.where(np.arange(1, len(f)) == steps / 2, 0.5, 1.0) ** 2
    sigma = 2 * np.sqrt(one_sided.sum()) / steps
    np.testing.assert_allclose(power, 2 * amplitude**2 / sigma**2, rtol=0.1)
    slope = np.polyfit(np.log(f[1:-1]), np.log(power[1:-1]), 1)[0]
    assert abs(slope + beta) < 0.05


def test_white_powerlaw_is_independent_standard_normal_and_pink_is_correlated():
    white = np.asarray(noise.powerlaw(jax.random.key(0), 0.0, (500, 1024)))
    assert abs(white.mean()) < 0.01 and abs(white.var() - 1) < 0.01
    assert abs(np.mean(white[:, 1:] * white[:, :-1])) < 0.01
    pink = np.asarray(noise.powerlaw(jax.random.key(0), 1.0, (500, 1024)))
    lag1 = np.mean(pink[:, 1:] * pink[:, :-1]) / pink.var()
    assert 0.6 < lag1 < 0.9  # successive steps strongly correlated, but not a random walk
    with pytest.raises(ValueError, match="at least 2 steps"):
        noise.powerlaw(jax.random.key(0), 1.0, (3, 1))


def test_powerlaw_matches_the_colorednoise_package_in_distribution():
    """The ``colorednoise`` package (the reference the pink-noise paper uses) and ours draw from
    the same distribution: equal variance and lag-1 and lag-10 autocovariance, within sampling error."""
    cn = pytest.importorskip("colorednoise")
    for beta in (1.0, 2.0):
        ours = np.asarray(noise.powerlaw(jax.random.key(1), beta, (4000, 256)), np.float64)
        ref = cn.powerlaw_psd_gaussian(beta, (4000, 256), random_state=1)
        for lag in (0, 1, 10):
            a = np.mean(ours[:, lag:] * ours[:, : 256 - lag])
            b = np.mean(ref[:, lag:] * ref[:, : 256 - lag])
            assert abs(a - b) < 0.05 * b + 0.02, (beta, lag, a, b)


def test_the_loop_explores_with_each_episodes_own_sequence_and_redraws_it_when_the_episode_ends():
    """With ``noise_color > 0`` the carry holds one sequence per environment; step k of an
    episode acts with ``sac.act(..., noise=sequence[k])``, an environment whose episode ended
    gets a fresh sequence from the step's key and starts reading it at 0, and the others keep theirs."""
    cfg = dataclasses.replace(PRESETS["sac"], learning_starts=0, hidden=(16,), batch_size=4,
                              noise_color=1.0, replay=ReplayConfig("uniform", 64))
    env = functional.uavpath_env("E0", max_steps=3)
    carry = loop.init_carry(env, cfg, seed=0, n_envs=2)
    assert carry.noise.shape == (2, loop.NOISE_STEPS, env.action_size)
    assert loop.init_carry(env, dataclasses.replace(cfg, noise_color=0.0), 0, 2).noise is None

    for k in range(3):  # episodes of 3 steps: the third step ends both
        _, _, k_act, _, _ = jax.random.split(carry.key, 5)
        expected = sac.act(carry.agent, carry.obs, k_act, explore=True, noise=carry.noise[:, k])
        after, _ = loop.train_chunk(env, cfg, carry, 1)
        stored = np.asarray(after.replay.data.action)[2 * k: 2 * k + 2]
        np.testing.assert_allclose(stored, np.asarray(expected), rtol=1e-6, atol=1e-6)
        if k < 2:
            np.testing.assert_array_equal(np.asarray(after.noise), np.asarray(carry.noise))
        carry_before, carry = carry, after
    fresh = loop.colored_noise(jax.random.fold_in(k_act, 1), cfg, 2, env.action_size)
    # the loop's FFT ran jitted, this one eagerly: equal to float rounding
    np.testing.assert_allclose(np.asarray(carry.noise), np.asarray(fresh), rtol=1e-5, atol=1e-5)
    assert not np.allclose(np.asarray(carry.noise), np.asarray(carry_before.noise))
    assert np.all(np.asarray(carry.episode_length) == 0)


def test_noise_color_is_validated():
    for value in (-0.5, 4.5, float("nan"), "pink"):
        with pytest.raises(ConfigError, match="field 'noise_color'"):
            sac.SACConfig(noise_color=value)
