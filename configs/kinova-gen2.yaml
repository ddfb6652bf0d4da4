description: >-
  A real 2-joint arm (Kinova Gen2 joints 2 and 3, as in the paper's section 7) on socketcan can0
  at 100 Hz with the experiment's gains (K1 2, K2 6, beta 9, alpha 3, l 200, tau_N 10 Nm).
  Validated in CI, never run there.

deployment:
  name: kinova-gen2
  rate_hz: 100
  duration_s: 60

arm:
  joints:
    - {name: joint2, node_id: 2, torque_limit_nm: 10, position_min_rad: 0.0, position_max_rad: 3.0, velocity_limit_rad_s: 1.0}
    - {name: joint3, node_id: 3, torque_limit_nm: 10, position_min_rad: -1.5, position_max_rad: 1.5, velocity_limit_rad_s: 1.0}
  # Kinova's torque mode compensates gravity in the actuators (SPEC 5), so the host's nominal
  # model has none: with g = 9.8 the trajectory would need 20.7 Nm, beyond tau_N = 10 Nm
  model: {kind: two-link, m1_kg: 1.7, m2_kg: 2.0, l1_m: 0.41, l2_m: 0.41, viscous_nms: 0.5, g_m_s2: 0.0}

# q_d = [sin 0.5t + 1.5, sin 0.5t]; q(0) = q_d(0) = [1.5, 0]
trajectory:
  amplitude_rad: [1.0, 1.0]
  omega_rad_s: [0.5, 0.5]
  phase_rad: [0.0, 0.0]
  offset_rad: [1.5, 0.0]

# the real arm on the host's SocketCAN interface
link:
  kind: can
  bus: {interface: socketcan, channel: can0, bitrate: 1000000, fd: false}

driver:
  feedback_timeout_cycles: 3
  stale_feedback_cycles: 10
  max_seq_lag: 2
  heartbeat_timeout_s: 0.35

# section 7 gains; alpha 3 with beta 9 violates (33) (validate warns; the paper ran it anyway)
controller:
  kind: eso-rbf
  K1: [2.0, 2.0]
  K2: [6.0, 6.0]
  alpha: 3
  beta: 9
  iota: [0.5, 0.5]
  tau_n_nm: 10
  gamma: 30
  rho: 0.001
  p: 1.5
  n_neurons: 30
  theta: 0.7
  l: 200
  eso_gains: [3, 3, 1]
  b_f: 50
  # X1-hat(0) = q(0) = [1.5, 0] as in the experiment
  observer_init: first-measurement
  # at 100 Hz l*T = 2: RK4 sub-steps keep the ESO stable (SPEC 3 item 17)
  substeps: auto

# the encoders are noisy: Kalman filter in front of the ESO
filter: {enabled: true, sigma_a_rad_s2: 2.0, sigma_q_rad: 0.001, initial_velocity_std_rad_s: 1.0}

# a real arm: limit first, trip on anything unexplained
watchdogs:
  torque_bound: {policy: clamp}
  torque_slew: {policy: clamp, torque_slew_nm_per_s: 200}
  joint_limit: {policy: trip, margin_rad: 0.05}
  velocity_limit: {policy: clamp}
  tracking_error: {policy: trip, tracking_error_rad: 0.3}
  link_loss: {policy: trip}
  overrun: {policy: trip, overrun_k_in_a_row: 3}
  non_finite: {policy: trip}
  drive_fault: {policy: trip}

recorder:
  out_dir: logs
  can: true

realtime: {sched_fifo: true, priority: 80, mlockall: true, cpu_affinity: [1]}
