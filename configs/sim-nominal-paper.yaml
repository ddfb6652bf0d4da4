description: >-
  The paper's nominal case exactly as written (section 6): X-hat1(0) = 0 and no actuator limit.
  Relaxes: the joints' torque limit (327 Nm, the frames' largest; the 80-106 Nm transient of the
  observer start is applied in full, SPEC 3 item 14) and the tracking-error check (warns).

# sim-nominal (its arm, plant, link and gains) with what this case changes
extends: sim-nominal

deployment: {name: sim-nominal-paper}

arm:
  # the frames' largest torque: no actuator limit
  joints:
    - {name: shoulder, node_id: 1, torque_limit_nm: 327, position_min_rad: -3.14159, position_max_rad: 3.14159, velocity_limit_rad_s: 10}
    - {name: elbow, node_id: 2, torque_limit_nm: 327, position_min_rad: -3.14159, position_max_rad: 3.14159, velocity_limit_rad_s: 10}

controller:
  # X1-hat(0) = 0 as the paper writes it (sim-nominal starts it at q(0), SPEC 3 item 14)
  observer_init: zero

watchdogs:
  tracking_error: {policy: warn}
