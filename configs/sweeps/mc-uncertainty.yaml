# Monte-Carlo over the plant's mass and length uncertainty (the paper's mu_unc, each drawn on its own
# in [1.0, 1.5]) for the proposed controller and the robust stand-in, 40 Nm saturation, 10 s each:
# each controller's tracking error against the scale, mean and 95 % interval per bin.
#   hilctl sweep configs/sweeps/mc-uncertainty.yaml [--jobs N]
name: mc-uncertainty
profile: sim-nominal
reading: sampled
duration_s: 10.0
settle_s: 2.0
set:
  # an infeasible draw leaves the workspace: record it, don't stop it
  - watchdogs.joint_limit.policy=warn
  - watchdogs.tracking_error.policy=warn
grid:
  controller:
    - {kind: eso-rbf, b_f: 200}
    - {kind: robust-adaptive, b_f: 200}
random:
  n: 16
  seed: 0
  params:
    sim.mass_scale: {uniform: [1.0, 1.5]}
    sim.length_scale: {uniform: [1.0, 1.5]}
bands:
  - {x: sim.mass_scale, metric: steady_rmse_rad, group: controller, bins: 4}
  - {x: sim.length_scale, metric: steady_rmse_rad, group: controller, bins: 4}
