# Disconnect (RT paper, III-D, VI-D): an explicit monitor, started and stopped
# by the pull step that names it (Step.monitors: [disconnect]), with bindings
# from the executor's MonitorCommand (at least `hand`). While the plug holds,
# the hand lags its command; when the plug comes free the lag drops, and the
# step completes early. If no drop comes before the step ends or timeout_s
# passes, the timeout ladder handles the failed disconnection.
description: The plug leaves its socket during the pull.
activation: explicit
monitoring:
  function: signal_drop
  state: ee_lag(?hand)
reaction:
  trigger: [step.complete]
  timeout: [symb.replan, teleop.error]
  timeout_s: 8.0
parameters:
  # The OpenArm's hand lags its command about 2 mm in a free pull, and 3 to 7 mm just before a plug
  # of 20 to 45 N (the plug scene's range) lets go; it then falls back to the free lag. The observed
  # hand position is noisy (1 mm a sample): the lag is smoothed first, so noise makes no peak.
  default:
    min_peak: 0.0028
    drop_fraction: 0.45
    smooth_s: 0.05
    debounce_s: 0.02
