# The paper's claims as checks on reproduce's metrics (hilctl/campaign/claims.py).
# check: runs ("case/run"; several = every one must hold, the worst is reported), metric and window of
# metrics.json (per-joint values: the worst joint), relation, and either a bound or a ``versus`` run.
# A claim with ``not_rerunnable`` gives why instead of a check.

claims:
  - id: fig2-small-error
    source: "Sec. 6, Fig. 2"
    claim: "Both methods track q_d with a small error (<= 0.05 rad) after about 0.5 s"
    check: {runs: [nominal/proposed-x0, nominal/robust], metric: max_abs_error_rad, window: 0.5-2, relation: "<=", bound: 0.05}
  - id: fig4-torque-inside-tau-n
    source: "Sec. 6, Fig. 4; Theorem 3"
    claim: "The proposed controller's torque is small: inside tau_N = 40 Nm (observer started at 0, as written)"
    check: {runs: [nominal/proposed-x0], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 40}
  - id: fig4-torque-inside-tau-n-q0
    source: "Sec. 6, Fig. 4 (SPEC 14 start)"
    claim: "Same, with the observer started at the first measurement (this project's default)"
    check: {runs: [nominal/proposed], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 40}
  - id: fig4-robust-overshoots
    source: "Sec. 6, Fig. 4"
    claim: "The robust baseline overshoots in torque: its peak exceeds the proposed controller's"
    check: {runs: [nominal/robust], metric: max_abs_torque_cmd_nm, window: all, relation: ">", versus: nominal/proposed-x0}
  - id: fig3-weights-settle
    source: "Sec. 6, Fig. 3"
    claim: "||W||_F settles to a constant (moves < 10 % of its peak over the last third of the run)"
    check: {runs: [nominal/proposed-x0], metric: nn_norm_drift, window: all, relation: "<=", bound: 0.1}
  - id: velocity-estimate
    source: "Sec. 4, Theorem 1"
    claim: "The ESO's velocity estimate converges (RMS error <= 0.01 rad/s from 2 s)"
    check: {runs: [nominal/proposed-x0], metric: velocity_error_rms_rad_s, window: 2-10, relation: "<=", bound: 0.01}
  - id: fig5-robust-unstable
    source: "Sec. 6, Fig. 5"
    claim: "Under mismatch and disturbance the robust controller no longer stabilises (|e| >= 1 rad)"
    check: {runs: [non-ideal/robust], metric: max_abs_error_rad, window: last, relation: ">=", bound: 1.0}
  - id: fig5-proposed-bounded
    source: "Sec. 6, Fig. 5"
    claim: "The proposed controller keeps the error small (<= 0.1 rad) in the non-ideal case as written"
    check: {runs: [non-ideal/proposed], metric: max_abs_error_rad, window: last, relation: "<=", bound: 0.1}
  - id: fig7-proposed-inside-limit
    source: "Sec. 6, Fig. 7"
    claim: "The proposed controller's torque stays within +-40 Nm in the non-ideal case (commanded)"
    check: {runs: [non-ideal/proposed], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 40}
  - id: fig7-robust-bang-bang
    source: "Sec. 6, Fig. 7"
    claim: "The robust baseline switches between +40 and -40 Nm (at the limit >= 50 % of the time)"
    check: {runs: [non-ideal/robust], metric: fraction_at_limit, window: all, relation: ">=", bound: 0.5}
  - id: fig6-weights-do-not-settle
    source: "Sec. 6, Fig. 6"
    claim: "||W||_F does not settle in the non-ideal case (moves > 10 % of its peak over the last third)"
    check: {runs: [non-ideal/proposed], metric: nn_norm_drift, window: all, relation: ">", bound: 0.1}
  - id: mismatch-tracks
    source: "Sec. 6, abstract"
    claim: "Robust to the 50 % mismatch and the disturbance: small error (<= 0.05 rad), masses-only x1.5"
    check: {runs: [masses-only/proposed], metric: max_abs_error_rad, window: last, relation: "<=", bound: 0.05}
  - id: mismatch-beats-robust
    source: "Sec. 6, conclusion"
    claim: "Under the (feasible) mismatch the proposed controller's cost J is below the robust baseline's"
    check: {runs: [masses-only/proposed], metric: mean_cost_J_rad, window: last, relation: "<", versus: masses-only/robust}
  - id: exp-smaller-error-than-pid
    source: "Sec. 7, Figs. 9-10"
    claim: "Experiment: smaller tracking errors than PID"
    check: {runs: [experiment/proposed], metric: max_abs_error_rad, window: last, relation: "<", versus: experiment/pid}
  - id: exp-smoother-torque-than-pid
    source: "Sec. 7, Figs. 11-12"
    claim: "Experiment: smoother torque than PID (RMS torque rate)"
    check: {runs: [experiment/proposed], metric: torque_slew_rms_nm_s, window: all, relation: "<", versus: experiment/pid}
  - id: exp-torque-inside-constraint
    source: "Sec. 7, Figs. 11-12"
    claim: "Experiment: the torque stays inside the input constraint tau_N = 10 Nm"
    check: {runs: [experiment/proposed], metric: max_abs_torque_cmd_nm, window: all, relation: "<=", bound: 10}
  - id: exp-error-above-simulation
    source: "Sec. 7, Fig. 13"
    claim: "Experiment errors are larger than in simulation (sensor noise)"
    check: {runs: [experiment/proposed], metric: max_abs_error_rad, window: last, relation: ">", versus: nominal/proposed-x0}
  - id: exp-real-arm
    source: "Sec. 7, Figs. 9-13"
    claim: "The measured curves of the Kinova Gen2 (joints 2 and 3, through ROS)"
    not_rerunnable: "needs the real arm; the experiment case reruns its settings in simulation (kinova-gen2 profile ready)"
  - id: ref38-as-published
    source: "Sec. 6, ref. 38"
    claim: "The comparisons with the controller of ref. 38 as published"
    not_rerunnable: "ref. 38 could not be found; every robust number is the stand-in's (SPEC 4)"
