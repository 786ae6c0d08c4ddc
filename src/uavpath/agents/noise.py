"""Temporally correlated ("colored") exploration noise: Gaussian sequences with a power-law spectrum.

Eberhard, Hollenstein, Pinneri and Martius (2023, "Pink noise is all you need: colored noise
exploration in deep reinforcement learning", ICLR) replace the white noise an off-policy
learner explores with by a sequence whose power spectral density falls as ``1 / f^β``: β = 0
is white noise (every step independent), β = 2 red noise (a random walk's spectrum, close to
Ornstein–Uhlenbeck), β = 1 pink noise in between. Each step's value is still N(0, 1), so the
exploring policy's per-step action distribution is unchanged; only successive steps are
correlated, which makes sustained moves (a long climb, a dodge held for seconds) far more
likely than white noise makes them.

:func:`powerlaw` draws such sequences in the frequency domain (Timmer and König 1995, "On
generating power law noise", A&A 300, the algorithm of the ``colorednoise`` package the
paper uses): independent Gaussian real and imaginary parts scaled by ``f^(−β/2)``, an inverse
real FFT, and a division by the expected standard deviation. The training loop
(:mod:`uavpath.agents.loop`) draws one sequence per environment and action value at every
episode start and reads it step by step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array


def _scales(beta: float, steps: int) -> tuple[np.ndarray, float]:
    """Per-frequency amplitude ``f^(−β/2)`` (the lowest frequency floored at ``1/steps``) and
    the standard deviation the inverse FFT of such a spectrum has, which the output divides
    by: ``((steps // 2 + 1,), σ)``."""
    f = np.fft.rfftfreq(steps)
    f[0] = 1.0 / steps  # the mean's bin: as the lowest frequency, so β > 0 stays finite
    scale = f ** (-beta / 2.0)
    w = scale[1:].copy()
    w[-1] *= (1 + steps % 2) / 2.0  # the Nyquist bin of an even length is real: half its weight
    sigma = 2.0 * np.sqrt(np.sum(w**2)) / steps
    return scale, float(sigma)


def powerlaw(key: Array, beta: float, shape: tuple[int, ...]) -> Array:
    """Gaussian sequences along the last axis of ``shape`` with power spectral density ∝ 1/f^β.

    Args:
      key: PRNG key.
      beta: the spectrum's exponent, a Python float ≥ 0 (static): 0 white, 1 pink, 2 red.
      shape: ``(..., steps)``, ``steps ≥ 2``; every sequence along the last axis is independent.

    Returns:
      float32 array of ``shape``; each entry has mean 0 and, in expectation over draws,
      variance 1 (Timmer and König's normalisation: a single sequence's sample variance
      fluctuates, more for larger β, whose power sits in the lowest frequencies).
    """
    *batch, steps = shape
    if steps < 2:
        raise ValueError(f"need at least 2 steps per sequence, got {steps}")
    scale, sigma = _scales(beta, steps)
    n_freq = scale.shape[0]
    k_re, k_im = jax.random.split(key)
    re = jax.random.normal(k_re, (*batch, n_freq)) * scale
    im = jax.random.normal(k_im, (*batch, n_freq)) * scale
    # The DC bin (and an even length's Nyquist bin) of a real signal's spectrum is real: no
    # imaginary part, and √2 on the real part to keep that bin's power.
    real_bins = [0] + ([n_freq - 1] if steps % 2 == 0 else [])
    im = im.at[..., real_bins].set(0.0)
    re = re.at[..., real_bins].multiply(np.sqrt(2.0))
    return (jnp.fft.irfft(re + 1j * im, n=steps, axis=-1) / sigma).astype(jnp.float32)
