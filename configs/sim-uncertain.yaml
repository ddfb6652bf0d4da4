description: >-
  The paper's non-ideal case as written (section 6): plant masses and lengths x1.5 against the
  datasheet model, Gaussian torque noise (mean 5, variance 5 Nm) from 15 s, saturation at 40 Nm.
  Infeasible by design (tracking needs up to 46.6 Nm): validate warns.

# sim-nominal (its arm, link and gains) against the non-ideal plant
extends: sim-nominal

deployment: {name: sim-uncertain}

controller:
  # B_f = 200 for the non-ideal case (SPEC 3 item 3)
  b_f: 200

watchdogs:
  tracking_error: {policy: warn}

# the plant of the non-ideal case, described here once (sim-uncertain-paper and
# sim-uncertain-mass extend it)
sim:
  mass_scale: 1.5
  length_scale: 1.5
  # tau_plant = sat(tau) + w, w ~ N(5, 5) per 1 ms step and joint (SPEC 3 item 16)
  disturbance: {kind: gaussian, mean_nm: 5.0, variance_nm2: 5.0, start_s: 15.0}
