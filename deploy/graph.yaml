# The process graph of one robot's stack: what runs, what it reads, what it writes.
#
# `rtamp up` generates the supervisord configuration from this file (into
# <run dir>/stack/supervisord.conf) and `cli.graph.check` refuses it if an input
# has no publisher, a topic is not in common/topics.py, a process publishes under
# another service's name, or a stated type disagrees with the catalogue.
#
# - command: a shell-like line; $python is rtamp's interpreter, $run_dir the run
#   directory; `--router` and `--robot` are appended from `rtamp up`;
# - priority: lower starts first and stops last (default 100; equal ones together),
#   so the router comes up before the services and goes down after them;
# - subscribes / publishes: topic ids "service/name" (key rt/<robot>/service/name),
#   optionally `{id: TypeName}` to state the type; every process also publishes
#   <name>/health, implicitly; "**" means every topic of the robot;
# - restart: always | on-failure | never (default always); startsecs: seconds up
#   before supervisord counts a start as good (default 1); env: extra variables;
# - swap a component with `rtamp up --swap twin='$python -m my.twin'`.

processes:
  router:
    command: $python -m services.router
    priority: 10

  recorder:
    command: $python -m services.recorder --set directory=$run_dir/recordings
      --set rotate_mb=256 --set rotate_s=3600 --set keep_mb=2000 --set keep_days=7
    subscribes: ["**"]

  twin:
    command: $python -m services.twin
    subscribes: [executor/joint_command, executor/gripper_command, executor/lease, operator/injection,
                 operator/episode, executor/tick_ack, reactivity/tick_ack, planner/tick_ack,
                 detector/tick_ack]
    publishes:
      - twin/observed: ObservedState
      - twin/world: WorldDescription
      - twin/injection_result: InjectionResult
      - twin/command_result: CommandResult
      - twin/outcome: Outcome
      - twin/geometry: RobotGeometry

  planner:
    command: $python -m services.planner
    subscribes: [operator/plan_request, executor/plan_request, twin/observed, twin/world,
                 reactivity/reaction]
    publishes:
      - planner/plan: Plan
      - planner/update: PlanUpdate
      - planner/plan_failure: PlanFailure
      - planner/policy_result: PolicyResult
      - planner/tick_ack: TickAck

  executor:
    command: $python -m services.executor
    subscribes: [planner/plan, planner/plan_failure, planner/update, planner/policy_result, twin/observed,
                 twin/world, twin/command_result, reactivity/reaction, reactivity/event, operator/answer,
                 operator/plan, detector/verdict]
    publishes:
      - executor/joint_command: JointTrajectorySegment
      - executor/gripper_command: GripperCommand
      - executor/lease: CommandLease
      - executor/expected: ExpectedState
      - executor/step_event: StepEvent
      - executor/plan_event: PlanEvent
      - executor/monitor_command: MonitorCommand
      - executor/update_result: PlanUpdateResult
      - executor/operator_request: OperatorRequest
      - executor/plan_request: PlanRequest
      - executor/tick_ack: TickAck

  reactivity:
    command: $python -m services.reactivity
    subscribes: [twin/observed, executor/expected, executor/step_event, executor/monitor_command,
                 executor/update_result, planner/policy_result, detector/verdict]
    publishes:
      - reactivity/reaction: ReactionRequest
      - reactivity/monitor_status: MonitorStatus
      - reactivity/event: ReactionEvent
      - reactivity/tick_ack: TickAck

  detector:
    command: $python -m services.detector
    subscribes: [planner/plan, planner/update, operator/plan, twin/observed, executor/expected,
                 executor/step_event, executor/plan_event]
    publishes:
      - detector/verdict: DetectorVerdict
      - detector/tick_ack: TickAck

external:
  operator:
    about: the rtamp command line and the scenario runner
    publishes:
      - operator/plan_request: PlanRequest
      - operator/injection: Injection
      - operator/answer: OperatorAnswer
      - operator/episode: EpisodeRequest
      - operator/plan: Plan
