# Task 2 of the RT paper (VI-C): placing a bottle on a coaster.
# The bottle's observed start pose is off by up to 2 cm along the approach (a
# perception error, so the plan grasps it off-centre; the twin drops the bias
# once the hand touches the bottle) and the coaster slides aside while the
# robot grasps. in_hand and object_localization trigger, their reactions are
# merged, and the bottle lands on the coaster where it now is.
name: coaster
description: A biased bottle pose and a coaster moved during the grasp; one merged reaction places it.
scene: coaster
seed: 0
mode: reactive
perturbations:
  - name: bottle seen off along the approach
    what:
      type: PerceptionBias
      object: bottle
      offset: {position: [0.02, 0.0, 0.0]}    # world frame: the approach is +x
    when: {before_plan: true}
    vary:
      what.offset.position.x: [-0.02, 0.02]
  - name: coaster moved during the grasp
    what: {type: MoveObject, object: coaster, delta: [0.0, 0.05, 0.0], slide_s: 0.3}
    when:
      after: {action: pick, step: close, event: started}
    vary:
      what.delta.y: [0.03, 0.06]
success:
  outcome: [success, "bottle_coaster_distance_m <= 0.02"]
  plan: finished
expect:
  rts: [in_hand, object_localization]
  policies: [geom.adapt]
timeout_s: 60
plot: {object: bottle, point: [0.0, 0.0, -0.10]}   # the bottom centre of the bottle
