# The study's PD loop (Kp = 4, Kd = 1) rejecting the step moment U0 = 1 N·m at t = 2 s, flown
# like a small UAV: a MEMS gyro, a few ms of bus delay, a hobby servo and moderate turbulence.
# Sources of the numbers (doc/flight.md has the arithmetic):
#   gyro: the ADIS16448 values of the Gazebo/PX4 IMU model (rotors_simulator gazebo_imu_plugin):
#     noise density 3.394e-4 rad/s/√Hz -> 1.07e-2 rad/s per 1 kHz sample; random walk
#     3.8785e-5 rad/s/√s; turn-on bias σ 8.7e-3 rad/s (taken as the bias).
#   θ: an attitude estimate good to ~0.1° (2e-3 rad); 16-bit samples at ±2000 °/s: 1.07e-3 rad/s/LSB.
#   bus: 2 ms from the IMU to the controller; servo: 50 Hz PWM frames (10 ms mean wait),
#     τ = 20 ms lag, 0.1 s/60° over a ±5 N·m range (100 N·m/s).
#   air: MIL-HDBK-1797 Dryden, moderate turbulence at low altitude (σ_w = 1.5 m/s,
#     L_w = h = 15.24 m at 50 ft), V = 20 m/s; M_w = 0.2 N·m per m/s of vertical gust.
/**/plant:
  ros__parameters:
    inertia: 1.0
    damping: 0.5
    stiffness: 2.0
    dt: 0.001
    duration: 6.0
    input:
      type: step
      time: 2.0
      magnitude: 1.0
    seed: 1
    sensor:
      theta_noise: 0.002
      q_noise: 0.0107
      q_bias: 0.0087
      q_bias_walk: 3.8785e-05
      quantization: 0.00107
      delay_steps: 2
    actuator:
      delay_steps: 10
      time_constant: 0.02
      rate_limit: 100.0
    air:
      gust_intensity: 1.5
      gust_length: 15.24
      airspeed: 20.0
      gust_moment: 0.2
/**/pd_controller:
  ros__parameters:
    kp: 4.0
    kd: 1.0
    theta_ref: 0.0
    moment_limit: 5.0
