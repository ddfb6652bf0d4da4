description: >-
  Baseline on the nominal case: the experiment's PID (P 3.5, I 0.5, D 4.1) with gravity
  compensation on Kalman-filtered positions, 1 kHz realtime against the virtual arm, 20 s.

deployment:
  name: sim-pid
  rate_hz: 1000
  duration_s: 20

arm:
  joints:
    - {name: shoulder, node_id: 1, torque_limit_nm: 40, position_min_rad: -3.14159, position_max_rad: 3.14159, velocity_limit_rad_s: 10}
    - {name: elbow, node_id: 2, torque_limit_nm: 40, position_min_rad: -3.14159, position_max_rad: 3.14159, velocity_limit_rad_s: 10}
  # the datasheet values the paper calls Kinova Gen2's (section 6)
  model: {kind: two-link, m1_kg: 1.7, m2_kg: 2.0, l1_m: 0.41, l2_m: 0.41, viscous_nms: 0.5, g_m_s2: 9.8}

# q_d = [sin 0.5t, cos 0.5t]
trajectory:
  amplitude_rad: [1.0, 1.0]
  omega_rad_s: [0.5, 0.5]
  phase_rad: [0.0, 1.5707963267948966]
  offset_rad: [0.0, 0.0]

# the virtual arm in its own process, on the kernel-socket virtual CAN bus in a 0700 directory of
# the deployment (bus: zenoh for the Zenoh bus with mutual TLS; --lockstep switches to the
# in-process arm on simulated time)
link:
  kind: sim-own-process
  bus: unix
  channel: hil0

driver:
  # two Python processes on a shared 2-core machine: a process may stall several ms now and then
  # (docs/profiles.md, "Link thresholds"); 15 silent SYNCs still end inside the drive watchdog's
  # 20 ms. A real arm keeps 3 and 10 (kinova-gen2).
  feedback_timeout_cycles: 15
  stale_feedback_cycles: 15
  max_seq_lag: 2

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
  torque_bound: {policy: clamp}
  torque_slew: {policy: warn, torque_slew_nm_per_s: 20000}
  joint_limit: {policy: trip, margin_rad: 0.0}
  velocity_limit: {policy: warn}
  tracking_error: {policy: warn, tracking_error_rad: 1.0}
  link_loss: {policy: trip}
  overrun: {policy: warn, overrun_k_in_a_row: 5}
  non_finite: {policy: trip}
  drive_fault: {policy: trip}

recorder:
  out_dir: logs
  can: false

# best effort: refused settings are reported as warnings, the run goes on. The loop thread runs
# SCHED_FIFO 80 and the arm process (the drives' firmware) 81, both blocking once a cycle, both on
# CPU 1 (a stalled vCPU then stops both, not one: docs/profiles.md, "realtime"); the recorder and
# every other thread stay at normal priority, unpinned
realtime: {sched_fifo: true, priority: 80, mlockall: true, cpu_affinity: [1]}

sim:
  mass_scale: 1.0
  length_scale: 1.0
  # the paper's q(0); q_d(0) = [0, 1]
  q0_rad: [0.5, 0.5]
  disturbance: null
  sensor_noise: {position_std_rad: 0.0}
  seed: 0
