# Task 3 of the RT paper (VI-D): disconnecting a plug. Its release force
# varies; the explicit disconnect RT, started by the pull step, sees the hand
# catch up with its command when the plug comes free (about 0.1 s after, the
# plug 6 to 12 mm out) and ends the pull there (step.complete) instead of
# pulling on.
name: plug
description: The plug's release force varies; the disconnect RT ends the pull at the release.
scene: plug
seed: 0
mode: reactive
perturbations:
  - name: release force
    what: {type: SetReleaseForce, plug: plug, force_n: 30.0}
    when: {before_plan: true}
    vary:
      what.force_n: [20.0, 45.0]
success:
  outcome: [plug_disconnected]
  plan: finished
expect:
  rts: [disconnect]
  policies: [step.complete]
timeout_s: 40
plot: {object: plug}
