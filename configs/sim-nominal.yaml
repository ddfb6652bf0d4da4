description: >-
  Default. The paper's nominal case (section 6): the proposed ESO + RBF-NN controller at 1 kHz
  realtime against the virtual arm in its own process over the kernel-socket virtual CAN bus, 20 s.

deployment:
  name: sim-nominal
  rate_hz: 1000
  duration_s: 20

# the arm and (in sim) the plant of the nominal case, described here once: the other sim profiles
# extend this one and say only what they change (docs/profiles.md, "extends")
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

# section 6 gains; k = (3, 3, 1) and B_f = 50 per SPEC 3 items 1 and 3
controller:
  kind: eso-rbf
  K1: [1.8, 1.8]
  K2: [49.8, 49.8]
  alpha: 11
  beta: 1.5
  iota: [0.5, 0.5]
  tau_n_nm: 40
  gamma: 30
  rho: 0.001
  p: 1.5
  n_neurons: 30
  theta: 0.7
  l: 130
  eso_gains: [3, 3, 1]
  b_f: 50
  # X1-hat(0) = q(0): the paper's X1-hat(0) = 0 gives a 80-106 Nm transient (SPEC 3 item 14)
  observer_init: first-measurement

# the simulation's sensor is ideal: the controller sees the measured q
filter: {enabled: false}

watchdogs:
  torque_bound: {policy: clamp}
  torque_slew: {policy: warn, torque_slew_nm_per_s: 20000}
  joint_limit: {policy: trip, margin_rad: 0.0}
  velocity_limit: {policy: warn}
  tracking_error: {policy: trip, tracking_error_rad: 1.0}
  link_loss: {policy: trip}
  overrun: {policy: warn, overrun_k_in_a_row: 5}
  non_finite: {policy: trip}
  drive_fault: {policy: trip}

recorder:
  out_dir: logs
  can: false

# best effort: refused settings are reported as warnings, the run goes on. The loop thread runs
# SCHED_FIFO 80 and the arm process (the drives' firmware) 81, both blocking once a cycle, both on
# CPU 1 with their other threads (a stalled vCPU then stops both, not one: docs/profiles.md,
# "realtime"); the recorder stays at normal priority, unpinned. Idle CPUs poll while the run holds
# its CPU wake-up latency request at 0 (a halted vCPU wakes late: SYNC-to-feedback p99 0.78x, measured)
realtime: {sched_fifo: true, priority: 80, mlockall: true, cpu_affinity: [1], cpu_latency_us: 0}

sim:
  mass_scale: 1.0
  length_scale: 1.0
  # the paper's q(0); q_d(0) = [0, 1]
  q0_rad: [0.5, 0.5]
  disturbance: null
  sensor_noise: {position_std_rad: 0.0}
  seed: 0
