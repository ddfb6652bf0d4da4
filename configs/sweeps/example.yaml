# A small campaign (2 x 2 points x 2 seeds, 2 s each): steady tracking error of the paper's controller
# over the plant's mass scale and the mean of a torque disturbance acting from t = 0.
#   hilctl sweep configs/sweeps/example.yaml [--jobs N] [--cluster local|tcp://HOST:8786]
name: example
profile: sim-nominal
reading: sampled
duration_s: 2.0
settle_s: 1.0
set:
  - "sim.disturbance={kind: gaussian, mean_nm: 0.0, variance_nm2: 5.0, start_s: 0.0}"
  - controller.b_f=200
grid:
  sim.mass_scale: [1.0, 1.5]
  sim.disturbance.mean_nm: [0.0, 5.0]
seeds: [0, 1]
maps:
  - {x: sim.mass_scale, y: sim.disturbance.mean_nm, metric: steady_rmse_rad}
