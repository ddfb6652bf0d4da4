description: >-
  The non-ideal case with a feasible mismatch: plant masses x1.5 only (tracking needs at most
  31 Nm), the same torque noise from 15 s and saturation at 40 Nm (SPEC 3 item 13).

# sim-uncertain (its noise and gains) with the lengths left true
extends: sim-uncertain

deployment: {name: sim-uncertain-mass}

sim:
  length_scale: 1.0
