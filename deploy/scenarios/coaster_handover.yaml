# The last trial of task 2 (RT paper, VI-C): the coaster is moved beyond the
# reach of the arm that holds the bottle (to where the coaster_handover scene
# puts it). geom.adapt and geom.replan are not applicable; symb.replan hands
# the bottle over to the other arm, which places it.
name: coaster_handover
description: The coaster is moved out of the holding arm's reach; a handover places the bottle.
scene: coaster
seed: 0
mode: reactive
perturbations:
  - name: coaster moved out of the right arm's reach
    what: {type: MoveObject, object: coaster, delta: [-0.02, 0.37, 0.0], slide_s: 0.1}
    when:
      after: {action: pick, step: close, event: started}
    vary:
      what.delta.y: [0.34, 0.40]
success:
  outcome: [success]
  plan: finished
expect:
  rts: [object_localization]
  policies: [symb.replan]
timeout_s: 90
plot: {object: bottle, point: [0.0, 0.0, -0.10]}
