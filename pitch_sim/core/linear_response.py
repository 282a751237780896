"""The response of the sampled pitch axis x_{k+1} = Φ x_k + Γ u_k (x = [θ, q]) to an input sequence.

``response(phi, gamma, x0, u)`` gives x_0 … x_n for n inputs, as the step-by-step recursion
does, evaluated in blocks of ``BLOCK`` samples: inside a block, x_{jB+i+1} = Φ^{i+1} s_j +
Σ_{m≤i} Φ^{i−m} Γ u_{jB+m} (one matrix product over all blocks, with the block's Toeplitz matrix
of Φ^l Γ), and only the block starts s_{j+1} = Φ^B s_j + (forced part at the block's end) run
in sequence. The sums are the recursion's, in another order: the results agree with it to
rounding (≤ 1e-13 relative over 10⁴ samples in test/test_linear_response.py), and one simulation
of 6,001 / 60,001 / 600,001 samples takes 0.39× / 0.13× / 0.12× the time of the recursion in
Python (``bench/identify.py``; identification simulates the fitted model some 40 times per fit).
"""

import numpy as np

#: Samples per block: the matrix product grows with it, the sequential part shrinks (64: a
#: compromise between series of 10⁴ and 10⁶ samples; ``block`` is any size, the states the same).
BLOCK = 64


def response(phi, gamma, x0, u, block=BLOCK):
    """(n + 1, 2) array of the states x_0 … x_n = [θ, q] of x_{k+1} = Φ x_k + Γ u_k for the n
    inputs ``u`` (Φ: 2 × 2, Γ: 2, x0: 2; module doc)."""
    phi, gamma = np.asarray(phi, float), np.asarray(gamma, float)
    u = np.asarray(u, float).ravel()
    n = u.size
    x = np.empty((n + 1, 2))
    x[0] = x0
    if n == 0:
        return x
    b = max(1, min(int(block), n))
    powers = np.empty((b + 1, 2, 2))  # Φ^0 … Φ^b
    powers[0] = np.eye(2)
    for i in range(1, b + 1):
        powers[i] = phi @ powers[i - 1]
    impulse = powers[:b] @ gamma  # (b, 2): Φ^l Γ
    m = -(-n // b)
    inputs = np.zeros(m * b)
    inputs[:n] = u
    inputs = inputs.reshape(m, b)
    lag = np.arange(b)[:, None] - np.arange(b)[None, :]  # i − m
    toeplitz = np.where((lag >= 0)[..., None], impulse[np.clip(lag, 0, None)], 0.0)  # (b_i, b_m, 2)
    forced = (inputs @ toeplitz.transpose(1, 0, 2).reshape(b, 2 * b)).reshape(m, b, 2)
    # the block starts in sequence, in floats (a numpy call per block would cost more than the rest)
    p00, p01, p10, p11 = (float(v) for v in powers[b].ravel())
    s0, s1 = (float(v) for v in x[0])
    starts = []
    for e0, e1 in forced[:, b - 1, :].tolist():
        starts.append((s0, s1))
        s0, s1 = p00 * s0 + p01 * s1 + e0, p10 * s0 + p11 * s1 + e1
    x[1:] = (np.einsum("iab,jb->jia", powers[1:], np.array(starts)) + forced).reshape(-1, 2)[:n]
    return x
