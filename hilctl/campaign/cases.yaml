# The paper's cases as runs of the shipped profiles (``hilctl reproduce``). Each run is a profile plus
# --set overrides; ``presets`` are named override lists. Run keys are "case/run" in claims.yaml.

presets:
  # the paper's nominal case has no actuator limit: the joints' limits go to the largest torque the
  # drive emulator accepts (327 Nm; the frames carry 327.67), which host clamp and drive then never reach; tau_N = 40 Nm stays
  # the controller's NN budget. The tracking-error watchdog only warns, so the transient is shown.
  no-saturation:
    - arm.joints.0.torque_limit_nm=327
    - arm.joints.1.torque_limit_nm=327
    - watchdogs.tracking_error.policy=warn
  # a run that leaves the workspace (infeasible case, violated gain conditions): record, don't stop
  run-through:
    - watchdogs.joint_limit.policy=warn
    - watchdogs.tracking_error.policy=warn
  robust-b200:
    - "controller={kind: robust-adaptive, b_f: 200}"
  # eq. (4) puts T_d on the left of M qddot + ... + T_d = tau: the plant gets sat(tau) - w
  subtract-w:
    - sim.disturbance.sign=subtract

cases:
  nominal:
    title: "Nominal (section 6): exact model, no disturbance, no saturation"
    figures:
      - {number: "2", quantity: error, runs: [proposed-x0, proposed, robust]}
      - {number: "4", quantity: torque, runs: [proposed-x0, proposed, robust]}
      - {number: null, quantity: cost}
    runs:
      proposed-x0:
        label: "proposed, x-hat(0) = 0 (as written)"
        profile: sim-nominal
        presets: [no-saturation]
        set: [controller.observer_init=zero]
      proposed:
        label: "proposed, x-hat(0) = q(0) (SPEC 14)"
        profile: sim-nominal
        presets: [no-saturation]
      robust:
        label: "robust adaptive (stand-in for ref. 38)"
        profile: sim-robust
        presets: [no-saturation]
      proposed-iota0:
        label: "proposed, iota = 0 (model-based special case, sec. 8)"
        profile: sim-nominal
        presets: [no-saturation]
        set: ["controller.iota=[0, 0]"]
        readings: [zoh, continuous]
      proposed-alpha8:
        label: "proposed, alpha = 8 (Remark 10: smaller alpha, better convergence)"
        profile: sim-nominal
        presets: [no-saturation]
        set: [controller.alpha=8]
        readings: [zoh, continuous]
  nominal-100s:
    title: "Nominal over 100 s (Fig. 3: ||W||_F's convergence)"
    figures:
      - {number: "3", quantity: nn_norm}
    runs:
      proposed-x0:
        label: "proposed, x-hat(0) = 0 (as written), 100 s"
        profile: sim-nominal
        presets: [no-saturation]
        set: [controller.observer_init=zero]
        readings: [zoh, continuous]
        duration_s: 100
  non-ideal:
    title: "Non-ideal as written: m, l x1.5, N(5, 5) Nm from 15 s, 40 Nm saturation (infeasible)"
    figures:
      - {number: "5", quantity: error, runs: [proposed, robust]}
      - {number: "6", quantity: nn_norm, runs: [proposed, robust]}
      - {number: "7", quantity: torque, runs: [proposed, robust]}
    runs:
      proposed:
        label: "proposed"
        profile: sim-uncertain
        presets: [run-through]
      robust:
        label: "robust adaptive (stand-in for ref. 38)"
        profile: sim-uncertain
        presets: [run-through, robust-b200]
      proposed-sub:
        label: "proposed, w subtracted (eq. 4)"
        profile: sim-uncertain
        presets: [run-through, subtract-w]
        readings: [zoh, continuous]
      robust-sub:
        label: "robust adaptive, w subtracted (eq. 4)"
        profile: sim-uncertain
        presets: [run-through, robust-b200, subtract-w]
        readings: [zoh, continuous]
  masses-only:
    title: "Masses-only x1.5 (feasible reading of the mismatch), same noise and saturation"
    figures:
      - {number: null, quantity: error, runs: [proposed, robust]}
      - {number: null, quantity: torque, runs: [proposed, robust]}
      - {number: null, quantity: cost}
    runs:
      proposed:
        label: "proposed"
        profile: sim-uncertain-mass
      robust:
        label: "robust adaptive (stand-in for ref. 38)"
        profile: sim-uncertain-mass
        presets: [robust-b200]
      proposed-sub:
        label: "proposed, w subtracted (eq. 4)"
        profile: sim-uncertain-mass
        presets: [subtract-w]
        readings: [zoh, continuous]
      robust-sub:
        label: "robust adaptive, w subtracted (eq. 4)"
        profile: sim-uncertain-mass
        presets: [robust-b200, subtract-w]
        readings: [zoh, continuous]
  experiment:
    title: "Experiment settings (section 7) in simulation: 100 Hz, 1 mrad encoder noise, Kalman filter"
    figures:
      - {number: "9-10", quantity: error}
      - {number: "11-12", quantity: torque}
      - {number: "13", quantity: velocity_error}
    runs:
      proposed:
        label: "proposed, experiment gains"
        profile: sim-pid-100hz
        presets: [run-through]
        set: ["controller={kind: eso-rbf, K1: [2, 2], K2: [6, 6], alpha: 3, beta: 9, l: 200, tau_n_nm: 10}"]
        readings: [sampled, zoh]
      pid:
        label: "PID + Kalman filter + gravity"
        profile: sim-pid-100hz
        presets: [run-through]
        readings: [sampled, zoh]
      proposed-noiseless:
        label: "proposed, experiment gains, ideal sensor"
        profile: sim-pid-100hz
        presets: [run-through]
        set:
          - "controller={kind: eso-rbf, K1: [2, 2], K2: [6, 6], alpha: 3, beta: 9, l: 200, tau_n_nm: 10}"
          - sim.sensor_noise.position_std_rad=0
        readings: [sampled, zoh]
