# E-Stop (RT paper, VI-A): always active; halts execution on the first sample
# that shows the emergency stop pressed. exec.halt skips the selection window.
description: The emergency stop is not pressed.
activation: always
monitoring:
  function: fact
  state: "observed: not estop"
reaction:
  trigger: [exec.halt]
parameters:
  default:
    debounce_s: 0.0
