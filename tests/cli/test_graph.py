"""The process graph: the shipped file holds together, and each kind of mistake is named."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import graph
from cli.main import app
from common.errors import ConfigError
from common.topics import SERVICES

runner = CliRunner()
GOOD = """
processes:
  router: {command: $python -m services.router, priority: 10}
  twin:
    command: $python -m services.twin
    subscribes: [executor/joint_command, operator/injection]
    publishes: [{twin/observed: ObservedState}]
  executor:
    command: $python -m services.executor
    subscribes: [twin/observed, twin/health]
    publishes: [executor/joint_command]
external:
  operator: {publishes: [operator/injection]}
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "graph.yaml"
    path.write_text(text)
    return path


def problems_of(text: str, tmp_path: Path) -> list[str]:
    return graph.problems(graph.load(write(tmp_path, text)))


def test_shipped_graph_loads_and_holds_together():
    shipped = graph.check(graph.load(graph.DEFAULT_GRAPH))
    assert set(shipped.processes) == set(SERVICES)


def test_shipped_graph_starts_the_router_first():
    shipped = graph.load()
    router = shipped.processes["router"].priority
    assert all(router < p.priority for name, p in shipped.processes.items() if name != "router")


def test_recorder_subscribes_to_everything():
    assert graph.load().processes["recorder"].subscribes == [graph.ALL]


def test_a_sound_graph_has_no_problems(tmp_path):
    assert problems_of(GOOD, tmp_path) == []


def test_dangling_input_names_the_process_and_topic(tmp_path):
    text = GOOD.replace(
        "subscribes: [twin/observed, twin/health]", "subscribes: [twin/observed, planner/plan]"
    )
    (problem,) = problems_of(text, tmp_path)
    assert "executor" in problem and "'planner/plan'" in problem and "no process" in problem


def test_input_from_an_external_source_is_not_dangling(tmp_path):
    text = GOOD.replace(
        "operator: {publishes: [operator/injection]}", "operator: {publishes: [operator/answer]}"
    )
    (problem,) = problems_of(text, tmp_path)
    assert problem.startswith("twin subscribes to 'operator/injection'")


def test_topic_outside_the_catalogue_is_refused_with_a_suggestion(tmp_path):
    text = GOOD.replace("[executor/joint_command]", "[executor/joint_comand]")
    found = problems_of(text, tmp_path)
    assert any("'executor/joint_comand'" in p and "did you mean 'executor/joint_command'" in p for p in found)


def test_publishing_under_another_service_is_refused(tmp_path):
    text = GOOD.replace(
        "publishes: [executor/joint_command]", "publishes: [executor/joint_command, planner/plan]"
    )
    (problem,) = problems_of(text, tmp_path)
    assert "executor publishes 'planner/plan'" in problem and "its own name" in problem


def test_stated_type_must_match_the_catalogue(tmp_path):
    text = GOOD.replace("{twin/observed: ObservedState}", "{twin/observed: Plan}")
    (problem,) = problems_of(text, tmp_path)
    assert "twin/observed" in problem and "Plan" in problem and "ObservedState" in problem


def test_one_topic_per_item(tmp_path):
    text = GOOD.replace(
        "{twin/observed: ObservedState}", "{twin/observed: ObservedState, twin/health: Health}"
    )
    assert any("one topic per item" in p for p in problems_of(text, tmp_path))


def test_typo_in_a_field_names_the_file_and_field(tmp_path):
    path = write(tmp_path, GOOD.replace("subscribes: [twin/observed", "subscribe: [twin/observed"))
    with pytest.raises(ConfigError, match=r"graph\.yaml: processes\.executor: .*unknown field `subscribe`"):
        graph.load(path)


def test_bad_value_names_the_process_and_field(tmp_path):
    path = write(tmp_path, GOOD.replace("priority: 10", "restart: sometimes"))
    with pytest.raises(
        ConfigError, match=r"processes\.router: Invalid enum value 'sometimes' - at `\$\.restart`"
    ):
        graph.load(path)


def test_unknown_top_level_section_is_named(tmp_path):
    with pytest.raises(ConfigError, match="unknown field `proceses`"):
        graph.load(write(tmp_path, GOOD.replace("processes:", "proceses:")))


def test_check_raises_one_error_naming_the_file_and_every_problem(tmp_path):
    text = GOOD.replace("[twin/observed, twin/health]", "[twin/observed, planner/plan, detector/verdict]")
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=r"graph\.yaml: the graph does not hold together") as info:
        graph.check(graph.load(path), path)
    assert "'planner/plan'" in str(info.value) and "'detector/verdict'" in str(info.value)


def test_swap_replaces_only_that_command(tmp_path):
    g = graph.swapped(graph.load(write(tmp_path, GOOD)), {"twin": "$python -m tests.fakes.twin"})
    assert g.processes["twin"].command == "$python -m tests.fakes.twin"
    assert g.processes["twin"].publishes == [{"twin/observed": "ObservedState"}]
    assert g.processes["executor"].command == "$python -m services.executor"


def test_swapping_an_unknown_process_lists_the_processes(tmp_path):
    with pytest.raises(
        ConfigError, match="cannot swap twn: the graph's processes are router, twin, executor"
    ):
        graph.swapped(graph.load(write(tmp_path, GOOD)), {"twn": "x"})


def test_program_argv_fills_variables_and_appends_router_and_robot():
    node = graph.Process(command="$python -m services.recorder --set directory=$run_dir/recordings")
    argv = graph.program_argv(
        "recorder", node, python="/venv/bin/python", run_dir=Path("/runs/a b"), router="tcp/h:1", robot="r2"
    )
    assert argv == [
        "/venv/bin/python",
        "-m",
        "services.recorder",
        "--set",
        "directory=/runs/a b/recordings",
        "--router",
        "tcp/h:1",
        "--robot",
        "r2",
    ]


def test_unknown_variable_in_a_command_is_named():
    with pytest.raises(ConfigError, match=r"process twin: command .*\$pyhton"):
        graph.program_argv(
            "twin",
            graph.Process(command="$pyhton -m x"),
            python="p",
            run_dir=Path("/r"),
            router="e",
            robot="r",
        )


def test_graph_show_lists_each_input_with_its_publisher_and_how_it_travels():
    done = runner.invoke(app, ["graph", "show"], env={"COLUMNS": "200"})
    assert done.exit_code == 0, done.output
    lease = next(line for line in done.output.splitlines() if "executor/lease (from executor)" in line)
    assert line_cells(lease)[:2] == ["twin", "in"] and "safety: block, real-time, express" in lease
    assert any("operator/plan (from operator)" in line for line in done.output.splitlines())


def test_graph_show_dot_draws_one_edge_per_reader_of_a_topic():
    done = runner.invoke(app, ["graph", "show", "--dot"])
    assert done.exit_code == 0, done.output
    assert done.output.startswith("digraph stack {")
    assert '"executor" -> "twin" [label="lease (CommandLease)" color="red" penwidth=2];' in done.output
    assert '"twin" -> "planner" [label="observed (ObservedState)" style="dashed"];' in done.output


def test_graph_show_refuses_a_graph_that_does_not_hold_together(tmp_path):
    done = runner.invoke(
        app, ["graph", "show", "--graph", str(write(tmp_path, GOOD.replace("twin/observed", "twin/x")))]
    )
    assert done.exit_code == 2 and "not in the topic catalogue" in done.output


def line_cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip("│ ").split("│")]


@pytest.mark.parametrize(
    "module", ["services.executor.service", "services.reactivity.service", "services.detector.service"]
)
def test_a_services_inputs_in_code_are_its_subscriptions_in_the_shipped_graph(module):
    """Until one runtime takes each process's inputs from the graph, the two lists must not drift."""
    service = importlib.import_module(module)
    name = module.split(".")[1]
    stated = {use.id for use in graph.uses(graph.load().processes[name].subscribes)}
    assert {topic.id for topic in service.INPUTS} == stated
