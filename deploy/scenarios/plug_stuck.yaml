# The plug that does not come out: its release force is beyond what the
# gripper can pull, and the fingers slip off it (from about 65 N). The hand's
# lag drops as they do, but the plug is still seen in its socket: no release
# for the disconnect RT, and no in_hand slip either (a seated plug is not
# in_hand's business). The disconnect monitor times out 1.5 s into the pull,
# while it runs, and its timeout ladder runs: symb.replan grasps and pulls
# again, that pull times out too and climbs to teleop.error; the run answers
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
