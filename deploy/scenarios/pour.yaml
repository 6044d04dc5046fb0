# Task 1 of the RT paper (VI-B): pouring granulate into the payload unit.
# The container ends up offset in the hand after the grasp (the paper offsets
# the expected position; here the twin displaces the real one, which the
# monitors see the same way). in_hand triggers under the pour's tight
# tolerance and the pour is adapted (or replanned); the granules land in the
# target. Without reactions the pour misses.
name: pour
description: The container sits offset in the hand after the grasp; the pour is adapted to it.
scene: pour
seed: 0
mode: reactive
perturbations:
  - name: container offset in the hand
    what:
      type: ObjectInHandOffset
      object: container
      offset: {position: [0.0, 0.0, 0.015]}   # hand frame, m
    when:
      after: {action: pick, step: close}      # the grasp has closed
      delay_s: 0.3
    vary:
      what.offset.position.z: [0.01, 0.02]
      when.delay_s: [0.1, 0.6]
success:
  outcome: ["fraction >= 0.9"]
  plan: finished
expect:
  rts: [in_hand]
  policies: [geom.adapt]
timeout_s: 60
plot: {object: container, point: [0.0, 0.0, 0.045]}   # the container's rim
