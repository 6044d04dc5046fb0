# The plug that does not come out: its release force is beyond what the
# gripper can pull. The disconnect RT sees no release before the pull ends, so
# its timeout ladder runs (symb.replan, then teleop.error); the run answers
# the operator request with abort, and the plug stays in.
name: plug_stuck
description: A stuck plug; the disconnect RT's timeout ladder escalates to the operator.
scene: plug
seed: 0
mode: reactive
perturbations:
  - name: stuck plug
    what: {type: SetReleaseForce, plug: plug, force_n: 200.0}
    when: {before_plan: true}
success:
  outcome: ["not plug_disconnected"]
  plan: aborted
expect:
  rts: [disconnect]
  policies: [symb.replan, teleop.error]
operator: abort
timeout_s: 40
plot: {object: plug}
