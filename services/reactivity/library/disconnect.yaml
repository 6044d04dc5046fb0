# Disconnect (RT paper, III-D, VI-D): an explicit monitor, started and stopped
# by the pull step that names it (Step.monitors: [disconnect]), with bindings
# from the executor's MonitorCommand: the pull's arguments (a, p, s) and its
# hand. While the plug holds, the hand lags its command along the pull (the
# paper's Δx, the plug scene's x); when the plug comes free the lag drops, and
# the step completes early. The lag drops too when the fingers slip off a plug
# that stays in (one held harder than the gripper can pull): a drop counts only
# once the plug is observed out of its socket. If none comes within timeout_s
# (or before the step ends), the timeout ladder handles the failed
# disconnection: a new plan, and if its pull fails again, the operator.
description: The plug leaves its socket during the pull.
activation: explicit
monitoring:
  function: signal_drop
  state: "ee_lag(?hand, x) and observed: not connected(?p, ?s)"
reaction:
  trigger: [step.complete]
  timeout: [symb.replan, teleop.error]
  # A plug the gripper can pull (the fingers slip at about 65 N) is out 0.3 to 0.6 s into the pull
  # (20 to 45 N); by 1.5 s it is stuck. The pull itself lasts 2.5 s: the timeout comes while it runs,
  # so the plan is still there to react on (the pull is its last step).
  timeout_s: 1.5
parameters:
  # Along the pull the OpenArm's hand lags its command about 1.3 mm in a free pull (after the release)
  # and 2.1 to 6.5 mm just before a plug of 20 to 45 N lets go. The observed hand position is noisy
  # (1 mm a sample): the lag is smoothed first, so noise makes no peak. Drops while the plug is in
  # never count, so the threshold only has to sit between the two: the step ends 0.09 to 0.13 s after
  # the release, the plug 6 to 12 mm out.
  default:
    min_peak: 0.0018
    drop_fraction: 0.4
    smooth_s: 0.05
    debounce_s: 0.02
