"""The sampled closed loop as one linear map: RK4 plant steps, PD(+I) law, zero-order hold.

Plant step (``integrator.rk4_map``), h = Δt: x_{n+1} = Φ x_n + Γ u_n, x = [θ, q].
The law runs every m plant steps (``control_period`` m ≥ 1, T_c = m·h). At t_k = k·T_c it
reads x_k, advances its integral z_k = z_{k−1} + T_c (θ_ref − θ_k) and its command is held
for the next m steps (zero-order hold), with a constant input moment d added:

    u_k = Kp (θ_ref − θ_k) − Kd q_k + k_ff θ_ref + Ki z_k

Over one control period x_{k+1} = Φ^m x_k + Γ_m (u_k + d), Γ_m = Σ_{j<m} Φ^j Γ. With the
augmented state s_k = [θ_k, q_k, z_{k−1}] the loop is the exact linear map

    s_{k+1} = M s_k + N [θ_ref, d]ᵀ,

(the engine and the nodes follow it to rounding while the command is not saturated). When
Ki = 0 the integral does not act and its row is zero (eigenvalue 0), so the spectrum is the
PD loop's. The loop is stable iff the spectral radius ρ(M) < 1; its equilibrium (the final
value) is the continuous closed loop's DC gain: the fixed point of M equals it exactly,
because the RK4 map's fixed points are those of A x + B u = 0.

Every function broadcasts over arrays of parameters (batch shape ``...``): matrices come
back with shape (..., 3, 3). Units: SI, θ in rad, moments in N·m.
"""

import numpy as np

from ..base.validation import positive_int


def control_period_steps(value):
    """``control_period`` checked: plant steps per controller update, an integer >= 1."""
    return positive_int("control_period", value, "must be an integer >= 1 (plant steps per control update)")


#: ρ(M) ≤ 1 − STABILITY_MARGIN counts as stable (asymptotically, with rounding to spare).
STABILITY_MARGIN = 1e-12


def _broadcast(*values):
    return np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in values))


def plant_step_map(inertia, damping, stiffness, dt):
    """(Φ, Γ) of one RK4 step, shapes (..., 2, 2) and (..., 2): integrator.rk4_map batched."""
    inertia, damping, stiffness, dt = _broadcast(inertia, damping, stiffness, dt)
    shape = inertia.shape
    a = np.zeros(shape + (2, 2))
    a[..., 0, 1] = 1.0
    a[..., 1, 0] = -stiffness / inertia
    a[..., 1, 1] = -damping / inertia
    b = np.zeros(shape + (2,))
    b[..., 1] = 1.0 / inertia
    ha = dt[..., None, None] * a
    eye = np.broadcast_to(np.eye(2), ha.shape)
    ha2 = ha @ ha
    ha3 = ha2 @ ha
    phi = eye + ha + ha2 / 2 + ha3 / 6 + ha3 @ ha / 24
    gamma = dt[..., None] * ((eye + ha / 2 + ha2 / 6 + ha3 / 24) @ b[..., None])[..., 0]
    return phi, gamma


def held_map(phi, gamma, control_period):
    """(Φ^m, Γ_m = Σ_{j<m} Φ^j Γ) of m steps with the moment held (exact powers by squaring)."""
    m = control_period_steps(control_period)
    shape = phi.shape[:-2]
    affine = np.zeros(shape + (3, 3))
    affine[..., :2, :2] = phi
    affine[..., :2, 2] = gamma
    affine[..., 2, 2] = 1.0
    power = np.linalg.matrix_power(affine, m) if m > 1 else affine
    return power[..., :2, :2], power[..., :2, 2]


def loop_map(inertia, damping, stiffness, dt, kp=0.0, kd=0.0, ki=0.0, control_period=1,
             feedforward_stiffness=0.0):
    """(M, N) of the sampled loop (module doc): M (..., 3, 3), N (..., 3, 2) for [θ_ref, d]."""
    inertia, damping, stiffness, dt, kp, kd, ki, kff = _broadcast(
        inertia, damping, stiffness, dt, kp, kd, ki, feedforward_stiffness)
    m = control_period_steps(control_period)
    phi, gamma = plant_step_map(inertia, damping, stiffness, dt)
    phi_m, gamma_m = held_map(phi, gamma, m)
    tc = m * dt
    acting = ki != 0.0
    # u_k = −(Kp + Ki T_c) θ_k − Kd q_k + Ki z_{k−1} + (Kp + k_ff + Ki T_c) θ_ref
    gain = np.stack([-(kp + ki * tc), -kd, ki], axis=-1)
    ref_gain = kp + kff + ki * tc
    shape = kp.shape
    big_m = np.zeros(shape + (3, 3))
    big_m[..., :2, :2] = phi_m
    big_m[..., :2, :] += gamma_m[..., :, None] * gain[..., None, :]
    big_m[..., 2, 0] = np.where(acting, -tc, 0.0)
    big_m[..., 2, 2] = np.where(acting, 1.0, 0.0)
    big_n = np.zeros(shape + (3, 2))
    big_n[..., :2, 0] = gamma_m * ref_gain[..., None]
    big_n[..., :2, 1] = gamma_m
    big_n[..., 2, 0] = np.where(acting, tc, 0.0)
    return big_m, big_n


def loop_eigenvalues(*args, **kwargs):
    """Eigenvalues of M, shape (..., 3) complex; arguments as ``loop_map``."""
    big_m, _ = loop_map(*args, **kwargs)
    return np.linalg.eigvals(big_m)


def spectral_radius(*args, **kwargs):
    """ρ(M) = max |eigenvalue of M|, shape (...): < 1 means the sampled loop is stable."""
    return np.max(np.abs(loop_eigenvalues(*args, **kwargs)), axis=-1)


def is_stable(*args, **kwargs):
    """ρ(M) ≤ 1 − STABILITY_MARGIN (bool array)."""
    return spectral_radius(*args, **kwargs) <= 1.0 - STABILITY_MARGIN


def dc_gain(inertia, damping, stiffness, kp=0.0, kd=0.0, ki=0.0, feedforward_stiffness=0.0):
    """(g_ref, g_d): equilibrium θ = g_ref·θ_ref + g_d·d of the continuous closed loop.

    Solves A_cl x = −B_cl w for the loop θ' = q, I q' = −k θ − c q + u + d, u the law
    above (Ki ∫(θ_ref − θ) as a third state when Ki ≠ 0). NaN where A_cl is singular
    (no unique equilibrium, e.g. k + Kp = 0 without an integral).
    """
    inertia, damping, stiffness, kp, kd, ki, kff = _broadcast(
        inertia, damping, stiffness, kp, kd, ki, feedforward_stiffness)
    shape = kp.shape
    acting = ki != 0.0
    a = np.zeros(shape + (3, 3))
    a[..., 0, 1] = 1.0
    a[..., 1, 0] = -(stiffness + kp) / inertia
    a[..., 1, 1] = -(damping + kd) / inertia
    a[..., 1, 2] = ki / inertia
    a[..., 2, 0] = np.where(acting, -1.0, 0.0)
    a[..., 2, 2] = np.where(acting, 0.0, 1.0)  # decoupled z' = z without an integral
    b = np.zeros(shape + (3, 2))
    b[..., 1, 0] = (kp + kff) / inertia
    b[..., 1, 1] = 1.0 / inertia
    b[..., 2, 0] = np.where(acting, 1.0, 0.0)
    det = np.linalg.det(a)
    singular = ~np.isfinite(det) | (np.abs(det) <= 1e-300)
    a = np.where(singular[..., None, None], np.eye(3), a)
    x = np.linalg.solve(a, -b)
    g_ref = np.where(singular, np.nan, x[..., 0, 0])
    g_d = np.where(singular, np.nan, x[..., 0, 1])
    return g_ref, g_d
