"""The pitch sensor: what the controller sees of the true state x_n = [θ_n, q_n] (ROS-free).

The measurement of step k is

    θ̃_k = Q(θ_k + σ_θ e_θ(k)),   q̃_k = Q(q_k + b_k + σ_q e_q(k)),
    b_0 = q_bias,  b_{k+1} = b_k + σ_b √Δt e_b(k)      (gyro bias and its random walk),

with e_·(k) the seeded standard normals of ``noise`` (streams sensor.theta, sensor.q,
sensor.q_bias_walk) and Q(x) = δ·round(x/δ) for a quantization step δ > 0 (identity for δ = 0).
The state published at step n is the measurement of step n − d (d = ``delay_steps``), and that
of step 0 while n < d. σ_θ [rad] and σ_q [rad/s] are standard deviations per sample, σ_b
[rad/s/√s] the bias random walk's intensity, δ [rad and rad/s].
"""

import math
from collections import deque

from .noise import NormalStream

#: The sensor's plant parameters (``sensor.<name>``), in table order.
NAMES = ("theta_noise", "q_noise", "q_bias", "q_bias_walk", "quantization", "delay_steps")


class Sensor:
    """The measurement chain above; ``measure`` is called once per step, in order."""

    def __init__(self, values, dt, seed):
        self.dt, self.seed = float(dt), int(seed)
        self.delay = int(values["sensor.delay_steps"])
        self.configure(values)
        self.reset()

    @staticmethod
    def wanted(values):
        """True when any sensor parameter differs from the ideal sensor (all zero)."""
        return any(values.get(f"sensor.{name}", 0) != 0 for name in NAMES)

    def configure(self, values):
        """Take new noise amplitudes and quantization (live); the bias, its walk and the delay
        line keep their state."""
        self.theta_noise = float(values["sensor.theta_noise"])
        self.q_noise = float(values["sensor.q_noise"])
        self.q_bias = float(values["sensor.q_bias"])
        self.walk = float(values["sensor.q_bias_walk"]) * math.sqrt(self.dt)
        self.quantization = float(values["sensor.quantization"])

    def reset(self):
        """Back to step 0: b = q_bias, an empty delay line, the streams from their start."""
        self._theta = NormalStream(self.seed, "sensor.theta")
        self._q = NormalStream(self.seed, "sensor.q")
        self._walk = NormalStream(self.seed, "sensor.q_bias_walk")
        self.bias = self.q_bias
        self.k = 0
        self._line = deque(maxlen=self.delay + 1)

    def _quantized(self, x):
        d = self.quantization
        if d > 0.0:
            k = x / d
            if math.isfinite(k):  # (not for a step below x's float resolution, 4.9e-324, nor x = ±inf, nan)
                return d * round(k)
        return x

    def measure(self, theta, q):
        """Take the true state of the next step k (0, 1, …) and return the published (θ̃, q̃):
        the measurement of step k − d (of step 0 while k < d)."""
        k = self.k
        th = theta + self.theta_noise * self._theta.at(k) if self.theta_noise else theta
        rate = q + self.bias
        if self.q_noise:
            rate += self.q_noise * self._q.at(k)
        if self.walk:
            self.bias += self.walk * self._walk.at(k)
        self._line.append((self._quantized(th), self._quantized(rate)))
        self.k = k + 1
        return self._line[0]
