# The paper's claims as checks on reproduce's metrics (hilctl/campaign/claims.py).
# check: runs ("case/run"; several = every one must hold, the worst is reported), metric and window of
# metrics.json (per-joint values: the worst joint), relation, a bound or a ``versus`` run, and the
# reading the verdict rests on (sampled | zoh | continuous). ``conventions`` judge the claim again with
# runs swapped (a convention the paper leaves open); ``ill_posed`` says why a claim gets no verdict.
# A claim with ``not_rerunnable`` gives why instead of a check.

# YAML anchors the claims share (conventions, reasons)
shared:
  x0-q0: &x0-q0
    "X-hat1(0) = q(0) (SPEC 14)": {nominal/proposed-x0: nominal/proposed}
  w-subtracted-masses: &w-sub-masses
    "w subtracted (eq. 4)": {masses-only/proposed: masses-only/proposed-sub, masses-only/robust: masses-only/robust-sub}
  w-subtracted-as-written: &w-sub-written
    "w subtracted (eq. 4)": {non-ideal/proposed: non-ideal/proposed-sub, non-ideal/robust: non-ideal/robust-sub}
  as-written-infeasible: &infeasible "the as-written case is infeasible: tracking needs up to 46.6 Nm, gravity alone 43.2 Nm at q_d(0), above the 40 Nm limit (SPEC 13); the masses-only rows judge the claim"
  experiment-gains: &exp-gains "the experiment's gains violate condition (33) (alpha = 3, beta = 9 needs alpha > 23.75): the proposed controller does not track, so no comparison stands"

claims:
  - id: fig2-proposed-reaches
    source: "Sec. 6, Fig. 2"
    claim: "The proposed controller reaches a small error (|e| <= 0.05 rad, then stays) by about 0.5 s (<= 0.75 s)"
    check: {runs: [nominal/proposed-x0], metric: settle_time_s, window: all, relation: "<=", bound: 0.75, reading: continuous}
    conventions: *x0-q0
  - id: fig2-robust-reaches
    source: "Sec. 6, Fig. 2"
    claim: "The robust baseline reaches a small error (|e| <= 0.05 rad, then stays) by about 0.5 s (<= 0.75 s)"
    check: {runs: [nominal/robust], metric: settle_time_s, window: all, relation: "<=", bound: 0.75, reading: continuous}
  - id: fig4-torque-inside-tau-n
    source: "Sec. 6, Fig. 4; Theorem 3"
    claim: "The proposed controller's torque is small: inside tau_N = 40 Nm without actuator limits"
    check: {runs: [nominal/proposed-x0], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 40, reading: continuous}
    conventions: *x0-q0
  - id: fig4-robust-overshoots
    source: "Sec. 6, Fig. 4"
    claim: "The robust baseline overshoots in torque: its peak exceeds the proposed controller's"
    check: {runs: [nominal/robust], metric: max_abs_torque_cmd_nm, window: all, relation: ">", versus: nominal/proposed-x0, reading: continuous}
    conventions: *x0-q0
  - id: fig4-transient-smooth
    source: "Sec. 6, Fig. 4"
    claim: "The proposed controller's transient torque is smoother than the robust baseline's (RMS torque rate, 0-0.5 s)"
    check: {runs: [nominal/proposed-x0], metric: torque_slew_rms_nm_s, window: 0-0.5, relation: "<", versus: nominal/robust, reading: continuous}
    conventions: *x0-q0
  - id: fig3-weights-settle
    source: "Sec. 6, Fig. 3"
    claim: "||W||_F settles to a constant over 100 s (moves < 5 % of its end value over the last 20 s)"
    check: {runs: [nominal-100s/proposed-x0], metric: nn_norm_drift, window: all, relation: "<=", bound: 0.05, reading: continuous}
  - id: velocity-estimate
    source: "Sec. 4, Theorem 1"
    claim: "The ESO's velocity estimate converges (RMS error <= 0.01 rad/s from 2 s)"
    check: {runs: [nominal/proposed-x0], metric: velocity_error_rms_rad_s, window: 2-10, relation: "<=", bound: 0.01, reading: continuous}
  - id: lemma1-chi-bounded
    source: "Sec. 5, Lemma 1"
    claim: "The auxiliary signal stays inside ||chi|| <= 1 (the gains satisfy (36))"
    check: {runs: [nominal/proposed-x0], metric: chi_norm_max, window: all, relation: "<=", bound: 1.0, reading: continuous}
    conventions: *x0-q0
  - id: theorem3-condition-37
    source: "Sec. 5, Theorem 3, condition (37)"
    claim: "The simulation gains satisfy condition (37), which bounds |tau| by tau_N"
    check: {runs: [nominal/proposed], metric: cond_37, window: conditions, relation: ">=", bound: 1, reading: continuous}
  - id: iota-model-based
    source: "Sec. 8 (iota remark)"
    claim: "With an exact nominal model, iota = 0 (model-based) tracks at least as well as iota = 0.5 (mean J, steady: the last window)"
    check: {runs: [nominal/proposed-iota0], metric: mean_cost_J_rad, window: last, relation: "<=", versus: nominal/proposed, reading: continuous}
  - id: alpha-remark
    source: "Sec. 5, Remark 10"
    claim: "Smaller alpha gives better error convergence: alpha = 8 tracks better than 11 (mean J, steady: the last window)"
    check: {runs: [nominal/proposed-alpha8], metric: mean_cost_J_rad, window: last, relation: "<", versus: nominal/proposed, reading: continuous}
  - id: fig5-robust-unstable
    source: "Sec. 6, Fig. 5"
    claim: "Under mismatch and disturbance the robust controller no longer stabilises (|e| >= 1 rad), as written"
    check: {runs: [non-ideal/robust], metric: max_abs_error_rad, window: last, relation: ">=", bound: 1.0, reading: continuous}
    conventions: *w-sub-written
    ill_posed: *infeasible
  - id: fig5-robust-unstable-masses
    source: "Sec. 6, Fig. 5"
    claim: "Same, masses-only x1.5 (feasible): the robust controller's error reaches 1 rad"
    check: {runs: [masses-only/robust], metric: max_abs_error_rad, window: last, relation: ">=", bound: 1.0, reading: continuous}
    conventions: *w-sub-masses
  - id: fig5-proposed-bounded
    source: "Sec. 6, Fig. 5"
    claim: "The proposed controller keeps the error small (<= 0.1 rad) in the non-ideal case as written"
    check: {runs: [non-ideal/proposed], metric: max_abs_error_rad, window: last, relation: "<=", bound: 0.1, reading: continuous}
    conventions: *w-sub-written
    ill_posed: *infeasible
  - id: fig7-proposed-inside-limit
    source: "Sec. 6, Fig. 7"
    claim: "The proposed controller's commanded torque stays within +-40 Nm in the non-ideal case as written"
    check: {runs: [non-ideal/proposed], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 40, reading: continuous}
    conventions: *w-sub-written
    ill_posed: *infeasible
  - id: fig7-proposed-inside-limit-masses
    source: "Sec. 6, Fig. 7"
    claim: "Same, masses-only x1.5: the commanded torque stays within +-40 Nm"
    check: {runs: [masses-only/proposed], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 40, reading: continuous}
    conventions: *w-sub-masses
  - id: fig7-robust-bang-bang
    source: "Sec. 6, Fig. 7"
    claim: "The robust baseline switches between +40 and -40 Nm (>= 1 switch per second), as written"
    check: {runs: [non-ideal/robust], metric: limit_switches_per_s, window: all, relation: ">=", bound: 1.0, reading: continuous}
    conventions: *w-sub-written
    ill_posed: *infeasible
  - id: fig7-robust-bang-bang-masses
    source: "Sec. 6, Fig. 7"
    claim: "Same, masses-only x1.5: the robust baseline switches between +40 and -40 Nm (>= 1 per second)"
    check: {runs: [masses-only/robust], metric: limit_switches_per_s, window: all, relation: ">=", bound: 1.0, reading: continuous}
    conventions: *w-sub-masses
  - id: fig6-weights-do-not-settle
    source: "Sec. 6, Fig. 6"
    claim: "||W||_F does not settle in the non-ideal case (moves > 5 % of its end value over the last 20 %)"
    check: {runs: [non-ideal/proposed], metric: nn_norm_drift, window: all, relation: ">", bound: 0.05, reading: continuous}
    conventions: *w-sub-written
    ill_posed: *infeasible
  - id: fig6-weights-do-not-settle-masses
    source: "Sec. 6, Fig. 6"
    claim: "Same, masses-only x1.5: ||W||_F still moves > 5 % over the last 20 % of the run"
    check: {runs: [masses-only/proposed], metric: nn_norm_drift, window: all, relation: ">", bound: 0.05, reading: continuous}
    conventions: *w-sub-masses
  - id: mismatch-tracks
    source: "Sec. 6, abstract"
    claim: "Robust to the 50 % mismatch and the disturbance: small error (<= 0.05 rad), masses-only x1.5"
    check: {runs: [masses-only/proposed], metric: max_abs_error_rad, window: last, relation: "<=", bound: 0.05, reading: continuous}
    conventions: *w-sub-masses
  - id: mismatch-beats-robust
    source: "Sec. 6, conclusion"
    claim: "Under the (feasible) mismatch the proposed controller's cost J is below the robust baseline's"
    check: {runs: [masses-only/proposed], metric: mean_cost_J_rad, window: last, relation: "<", versus: masses-only/robust, reading: continuous}
    conventions: *w-sub-masses
  - id: exp-smaller-error-than-pid
    source: "Sec. 7, Figs. 9-10"
    claim: "Experiment: smaller tracking errors than PID"
    check: {runs: [experiment/proposed], metric: max_abs_error_rad, window: last, relation: "<", versus: experiment/pid, reading: sampled}
    ill_posed: *exp-gains
  - id: exp-smaller-overshoot-than-pid
    source: "Sec. 7, Figs. 9-10"
    claim: "Experiment: smaller overshoot than PID (largest |e| after the error first crosses zero)"
    check: {runs: [experiment/proposed], metric: overshoot_rad, window: all, relation: "<", versus: experiment/pid, reading: sampled}
    ill_posed: *exp-gains
  - id: exp-smoother-torque-than-pid
    source: "Sec. 7, Figs. 11-12"
    claim: "Experiment: smoother torque than PID (RMS torque rate)"
    check: {runs: [experiment/proposed], metric: torque_slew_rms_nm_s, window: all, relation: "<", versus: experiment/pid, reading: sampled}
    ill_posed: *exp-gains
  - id: exp-torque-inside-constraint
    source: "Sec. 7, Figs. 11-12"
    claim: "Experiment: the torque stays inside the input constraint tau_N = 10 Nm"
    check: {runs: [experiment/proposed], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 10, reading: sampled}
    ill_posed: "cannot pass: the nominal model alone needs 20.7 Nm along the experiment's trajectory"
  - id: exp-error-from-sensor-noise
    source: "Sec. 7, Fig. 13"
    claim: "Experiment errors are larger because of sensor noise: 1 mrad noise raises the error over an ideal sensor"
    check: {runs: [experiment/proposed], metric: max_abs_error_rad, window: last, relation: ">", versus: experiment/proposed-noiseless, reading: sampled}
    ill_posed: *exp-gains
  - id: exp-real-arm
    source: "Sec. 7, Figs. 9-13"
    claim: "The measured curves of the Kinova Gen2 (joints 2 and 3, through ROS)"
    not_rerunnable: "needs the real arm; the experiment case reruns its settings in simulation (kinova-gen2 profile ready)"
  - id: ref38-as-published
    source: "Sec. 6, ref. 38"
    claim: "The comparisons with the controller of ref. 38 as published"
    not_rerunnable: "ref. 38 could not be found; every robust number is the stand-in's (SPEC 4)"
