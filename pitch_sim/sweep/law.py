"""The controller's law compiled for the sweep kernel, for one member: ``PDController.moment``
operation for operation, branch-free (``pd_law``), and its form for Ki = 0 (``pd_only``)."""

from numba import njit


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def pd_law(kp, kd, ref, ffm, ki, lim, ibound, y, v, z, gap):
    """PDController.moment operation for operation, written branch-free: (u, integral). With
    Ki = 0 the integral stays 0 and adds +0.0; a zero feed-forward moment adds +0.0."""
    error = ref - y
    u = kp * error - kd * v
    u = u + ffm
    s = u + ki * z
    saturated = abs(s) >= lim and s * error > 0
    z_new = z + error * gap
    z_new = -ibound if -ibound > z_new else z_new   # min(max(z, −bound), bound)
    z_new = ibound if ibound < z_new else z_new
    z = z_new if (ki != 0.0 and not saturated) else z
    u = u + ki * z
    u = lim if u > lim else (-lim if u < -lim else u)
    return u, z


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def pd_only(par, r, y, v):
    """``pd_law`` of member r with Ki = 0 (the integral stays 0 and adds +0.0, kept)."""
    u = par[6, r] * (par[8, r] - y) - par[7, r] * v
    u = u + par[9, r]
    u = u + 0.0
    lim = par[11, r]
    return lim if u > lim else (-lim if u < -lim else u)
