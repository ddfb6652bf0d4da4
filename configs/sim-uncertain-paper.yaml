description: >-
  The paper's non-ideal case as written, run to its end: masses and lengths x1.5, N(5, 5) Nm from
  15 s, saturation at 40 Nm. Relaxes: the joint-limit check (warns; the infeasible case leaves the
  workspace, sim-uncertain trips at about 1 s) and the tracking-error check (warns).

# sim-uncertain (its plant, noise and gains), run to its end
extends: sim-uncertain

deployment: {name: sim-uncertain-paper}

watchdogs:
  joint_limit: {policy: warn}
