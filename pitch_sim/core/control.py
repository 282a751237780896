"""PD control law of eq. (4), with saturation, feed-forward and an optional integral term.

    u = Kp (θ_ref − θ) − Kd q + k_ff θ_ref + Ki ∫(θ_ref − θ) dt,   then |u| ≤ moment_limit

Derivative on the measured rate q (no derivative kick on θ_ref steps). Plain PD on the
plant leaves θ_ss = Kp θ_ref / (k + Kp); k_ff = k (``feedforward_stiffness``) removes it.
The integral is clamped to |Ki ∫e| ≤ integral_limit and frozen while the output saturates
in the direction of the error (conditional integration anti-windup).
"""

import math

from ..base.validation import ParameterError, finite, non_negative, positive_or_inf


class PDController:
    """Stateful PD(+I) law; ``moment(θ, q, dt)`` returns u [N·m]."""

    def __init__(self, kp=4.0, kd=1.0, theta_ref=0.0, moment_limit=math.inf,
                 feedforward_stiffness=0.0, ki=0.0, integral_limit=math.inf):
        self.configure(kp=kp, kd=kd, theta_ref=theta_ref, moment_limit=moment_limit,
                       feedforward_stiffness=feedforward_stiffness, ki=ki,
                       integral_limit=integral_limit)
        self.integral = 0.0

    def configure(self, **values):
        """Validate and set gains; all-or-nothing (on error nothing changes)."""
        checks = {
            "kp": finite, "kd": finite, "theta_ref": finite, "feedforward_stiffness": finite,
            "ki": non_negative, "moment_limit": positive_or_inf, "integral_limit": positive_or_inf,
        }
        clean = {}
        for name, value in values.items():
            if name not in checks:
                raise ParameterError(name, value, f"is not a controller parameter ({', '.join(checks)})")
            clean[name] = checks[name](name, value)
        for name, value in clean.items():
            setattr(self, name, value)

    def reset(self):
        """Clear the integral state."""
        self.integral = 0.0

    def moment(self, theta, q, dt=0.0):
        """Control moment u [N·m] for state (θ [rad], q [rad/s]); dt [s] advances the integral."""
        error = self.theta_ref - theta
        u = self.kp * error - self.kd * q
        if self.feedforward_stiffness != 0.0:
            u += self.feedforward_stiffness * self.theta_ref
        if self.ki != 0.0:
            u_i = self.ki * self.integral
            saturated = abs(u + u_i) >= self.moment_limit and (u + u_i) * error > 0
            if not saturated:
                self.integral += error * dt
                bound = self.integral_limit / self.ki
                self.integral = min(max(self.integral, -bound), bound)
            u += self.ki * self.integral
        if u > self.moment_limit:
            return self.moment_limit
        if u < -self.moment_limit:
            return -self.moment_limit
        return u

    def closed_loop(self, plant):
        """(ζ_cl, ω_n,cl [rad/s], θ_ss / θ_ref) of the PD loop, ignoring saturation and Ki."""
        k_cl = plant.stiffness + self.kp
        c_cl = plant.damping + self.kd
        wn = math.sqrt(k_cl / plant.inertia) if k_cl > 0 else math.nan
        zeta = c_cl / (2 * math.sqrt(plant.inertia * k_cl)) if k_cl > 0 else math.nan
        gain = (self.kp + self.feedforward_stiffness) / k_cl if k_cl != 0 else math.nan
        return zeta, wn, gain
