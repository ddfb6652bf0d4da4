description: >-
  Baseline on the nominal case: the robust adaptive stand-in for the paper's reference 38
  (Slotine-Li adaptive + PD + tanh robust term, SPEC 4) fed by the same ESO, 1 kHz realtime, 20 s.

# sim-nominal (its arm, plant and link) under the robust adaptive baseline
extends: sim-nominal

deployment: {name: sim-robust}

# SPEC 4 gains; velocity from the same ESO as the proposed controller (fair comparison)
controller:
  kind: robust-adaptive
  kp: 10.6
  kd: 15.1
  kr: 0.002
  k_beta: 10
  gamma_q: 16.5
  gamma_z: 12.5
  velocity_source: eso
  l: 130
  eso_gains: [3, 3, 1]
  b_f: 50
  theta: 0.7
  beta: 1.5
  observer_init: first-measurement
