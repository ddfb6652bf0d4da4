description: >-
  Baseline on the nominal case: the experiment's PID (P 3.5, I 0.5, D 4.1) with gravity
  compensation on Kalman-filtered positions, 1 kHz realtime against the virtual arm, 20 s.

# sim-nominal (its arm, plant and link) under the PID baseline
extends: sim-nominal

deployment: {name: sim-pid}

# the experiment's PID (section 7) on the Kalman-filtered position, plus Go(q) (SPEC 5)
controller:
  kind: pid
  kp: 3.5
  ki: 0.5
  kd: 4.1
  gravity_compensation: true

# constant-velocity Kalman filter per joint (SPEC 5)
filter: {enabled: true, sigma_a_rad_s2: 2.0, sigma_q_rad: 0.001, initial_velocity_std_rad_s: 1.0}

watchdogs:
  tracking_error: {policy: warn}
