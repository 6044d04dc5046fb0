# In Hand (RT paper, sections III-A, IV, VI-A): the object in a hand sits where
# the plan put it. One monitor per `bound(?object, ?hand)` the plan expects,
# from the grasp to the release, comparing the object's observed pose in the
# hand's frame with the planned grasp transform. Not while the object is
# observed connected (a plug grasped in its socket): it is where the socket
# holds it, not where the hand carries it, and whether the pull frees it is
# the disconnect RT's business; the monitor starts once it comes out.
description: The pose of a held object in its hand matches the planned grasp.
activation: "expected: bound(?object, ?hand) and observed: not connected(?object, ?_socket)"
monitoring:
  function: pose_deviation
  state: in_hand(?object, ?hand)
reaction:
  trigger: [geom.adapt, geom.replan, symb.replan, teleop.error]
parameters:
  # Pick-and-place tolerates a sloppy grasp; pouring does not, and pouring into
  # a narrow bottle needs the tightest tolerance of all (paper, III-C). `args`
  # match the action's arguments by the domain's parameter names:
  # pour(?a ?c ?r) pours container c into receptacle r, place(?a ?o ?s) puts o on s.
  default:
    position_m: 0.03
    orientation_rad: 0.35
    # 40 ms: the detection target is 50 ms from the first violating sample. The twin's default noise
    # (1 mm per axis on the object and on the hand) never stays past a tolerance for that long: the
    # no-perturbation controls of `rtamp campaign` show no trigger.
    debounce_s: 0.04
  actions:
    pour:
      params: {position_m: 0.012, orientation_rad: 0.15}
      args:
        - match: {r: narrow_bottle}
          params: {position_m: 0.006, orientation_rad: 0.08}
        - match: {r: big_bowl}
          params: {position_m: 0.02}
    place:
      params: {position_m: 0.025}
      args:
        # The twin wants the bottle within 1 cm of the coaster's centre. A bottle grasped off-centre
        # along the approach (its start pose seen up to 2 cm off) pivots between the finger pads as it
        # is carried: its offset along the approach grows (9 to 12 mm in a carry, 12 to 20 mm by the
        # release) and so does its tilt. The offset alone stays under 15 mm until too late (the place
        # lands 12 mm off); the tilt passes 0.05 rad first (four times the noise of the observed
        # in-hand orientation), and the correction takes both. A bottle let go tilted also lands on its
        # edge and rocks: 3 mm at 0.03 rad, 11 mm at 0.09 rad.
        - match: {s: coaster}
          params: {position_m: 0.015, orientation_rad: 0.05}
