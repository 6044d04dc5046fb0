# Object Localization (RT paper, VI-A): an object the plan works with, and that
# no hand holds, is where the plan believes it is. Same monitoring function and
# the same ladder as in_hand: only the activation and the state differ.
description: A free object the plan relies on is where the plan expects it.
activation: "expected: pose(?object) and expected: not bound(?object, ?_hand)"
monitoring:
  function: pose_deviation
  state: object_pose(?object)
reaction:
  trigger: [geom.adapt, geom.replan, symb.replan, teleop.error]
parameters:
  default:
    position_m: 0.03
    orientation_rad: 0.5
    # 40 ms: the detection target is 50 ms from the first violating sample. The twin's default noise
    # (1 mm per axis on the object and on the hand) never stays past a tolerance for that long: the
    # no-perturbation controls of `rtamp campaign` show no trigger.
    debounce_s: 0.04
  actions:
    pour:
      params: {position_m: 0.015}
      args:
        - match: {r: narrow_bottle, "?object": narrow_bottle}
          params: {position_m: 0.006}
    # The coaster the bottle goes on: the twin wants the bottle within 1 cm of its
    # centre, so a coaster off by more than half that is corrected. A coaster
    # moved while the robot grasps is corrected once at the pick's 3 cm, while
    # it still slides; the rest of its move shows when the place begins.
    place:
      args:
        - match: {"?object": coaster}
          params: {position_m: 0.005}
