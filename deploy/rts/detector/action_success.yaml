# Action Success (the second seed's sensing interface, as an RT): the failure
# detector's final verdict on each execution of an action says it succeeded.
# Opt-in: a stack without a detector does not load it (a scenario names this
# directory in its `library`, beside `shipped`; or `python -m
# services.reactivity --set "library=['deploy/rts/detector']"`).
#
# Meant for the executor's `verdicts: wait` with `on_failed_verdict: react`:
# after each action's last step the executor holds, and its expected state
# still reports that action, so `final_verdict` (the verdict judged at the end
# of an execution of the action the expected state reports; live ones never
# count) is the verdict on the action just finished. An execution that ends
# inside an action (the pick's approach, a `move`) is judged the same way when
# it ends. A failed action is planned again from the observed symbolic state
# (new action ids, so the failed verdict is not read again), then an operator
# is asked.
description: The detector judges each execution of the action a success when it ends.
activation: always
monitoring:
  function: learned_failure
  state: final_verdict
reaction:
  trigger: [symb.replan, teleop.error]
parameters:
  default:
    threshold: 0.5
    debounce_s: 0.0
