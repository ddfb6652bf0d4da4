description: >-
  The paper's experiment settings (section 7) in simulation: 100 Hz, q_d = [sin 0.5t + 1.5, sin 0.5t],
  PID (P 3.5, I 0.5, D 4.1) + Kalman filter, 1 mrad encoder noise on the virtual arm, 20 s.

# sim-pid (its arm, plant, controller and filter) at the experiment's rate and trajectory
extends: sim-pid

deployment: {name: sim-pid-100hz, rate_hz: 100}

# q_d = [sin 0.5t + 1.5, sin 0.5t] (the experiment's, SPEC 2)
trajectory:
  phase_rad: [0.0, 0.0]
  offset_rad: [1.5, 0.0]

# a real arm's thresholds: at 100 Hz a process stall of several ms is under one period
driver:
  feedback_timeout_cycles: 3
  stale_feedback_cycles: 10

watchdogs:
  torque_slew: {torque_slew_nm_per_s: 2000}

sim:
  # the experiment's q(0) = q_d(0)
  q0_rad: [1.5, 0.0]
  # 1 mrad encoder noise
  sensor_noise: {position_std_rad: 0.001}
