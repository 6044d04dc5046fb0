# The emergency stop (the RT paper's E-Stop RT): pressed in the middle of a
# motion, it halts the robot (exec.halt, latched); after it is released the
# halted step resumes and the task completes.
name: estop
description: The e-stop is pressed mid-motion and released; the robot halts, then completes the task.
scene: coaster
seed: 0
mode: reactive
perturbations:
  - name: e-stop pressed
    what: {type: SetEStop, pressed: true}
    when: {at_s: 2.0}                # in the middle of the reach to the bottle
    vary:
      when.at_s: [1.5, 3.5]
  - name: e-stop released
    what: {type: SetEStop, pressed: false}
    when: {at_s: 3.5}
    vary:
      when.at_s: [4.0, 5.0]
success:
  outcome: [success]
  plan: finished
expect:
  rts: [estop]
  policies: [exec.halt]
timeout_s: 60
plot: {object: bottle, point: [0.0, 0.0, -0.10]}
