"""Scenario files apply in any namespace, and ``scenario.load_params`` reads what rclpy gives the
nodes: every shipped config and a file using every section form, compared with real rclpy
parameter overrides (in-process nodes) in several namespaces; a plant process under
``__ns:=/uav1`` runs the scenario."""

import math
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import Streams

from pitch_sim.base.validation import ParameterError
from pitch_sim.core.scenario import Scenario, load_params

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = sorted((ROOT / "config").glob("*.yaml"))
NAMESPACES = ("/", "/uav1", "/fleet/uav2")

#: Every section form rcl knows, overlapping, so the order of application matters.
FORMS = """
/**:
  ros__parameters: {damping: 9.0, kd: 9.0}
plant:
  ros__parameters: {inertia: 2.0}
/**/plant:
  ros__parameters: {damping: 1.0, input: {type: step, magnitude: 3.0}}
/*/plant:
  ros__parameters: {stiffness: 5.0}
uav1:
  plant:
    ros__parameters: {theta0: 0.25}
/fleet/uav2/plant:
  ros__parameters: {q0: -0.5}
/**/pd_controller:
  ros__parameters: {kp: 7.0}
"""


def rclpy_overrides(path, namespace, node_name):
    """The parameters rclpy gives ``node_name`` in ``namespace`` from the params file ``path``."""
    import rclpy
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context, args=["--ros-args", "-r", f"__ns:={namespace}", "--params-file", str(path)])
    try:
        node = Node(node_name, context=context, automatically_declare_parameters_from_overrides=True,
                    start_parameter_services=False)
        values = {name: node.get_parameter(name).value for name in node._parameters
                  if name not in ("use_sim_time", "start_type_description_service")}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return values


@pytest.mark.parametrize("namespace", NAMESPACES)
@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_shipped_scenarios_apply_in_any_namespace_as_load_params_reads_them(path, namespace):
    plant, controller = load_params(path, namespace)
    assert plant == rclpy_overrides(path, namespace, "plant")
    assert plant["duration"] > 0 and plant["dt"] == 0.001
    if controller is not None:
        assert controller == rclpy_overrides(path, namespace, "pd_controller")
    assert (controller is not None) == path.stem.startswith("pd")
    assert path.read_text().count("\n/**/plant:\n") == 1


@pytest.mark.parametrize("namespace", NAMESPACES)
def test_every_section_form_matches_rclpy_in_file_order(tmp_path, namespace):
    path = tmp_path / "forms.yaml"
    path.write_text(FORMS)
    plant, controller = load_params(path, namespace)
    assert plant == rclpy_overrides(path, namespace, "plant")
    assert controller == rclpy_overrides(path, namespace, "pd_controller")
    expected = {"/": {"damping": 1.0, "inertia": 2.0},
                "/uav1": {"damping": 1.0, "stiffness": 5.0, "theta0": 0.25},
                "/fleet/uav2": {"damping": 1.0, "q0": -0.5}}[namespace]
    assert {k: plant[k] for k in expected} == expected
    assert controller == {"kp": 7.0, "kd": 9.0, "damping": 9.0}


def test_a_file_without_a_plant_section_for_the_namespace_is_refused(tmp_path):
    path = tmp_path / "root_only.yaml"
    path.write_text("/plant:\n  ros__parameters: {damping: 1.0}\n")
    assert load_params(path)[0] == {"damping": 1.0}
    with pytest.raises(ParameterError, match=r"no section for the plant node in namespace /uav1 "
                                             r"\(e.g. '/\*\*/plant: ros__parameters:'\)"):
        load_params(path, "/uav1")


def test_written_scenarios_use_the_any_namespace_form_and_round_trip(tmp_path):
    scenario = Scenario.from_yaml(ROOT / "config" / "pd.yaml")
    path = tmp_path / "written.yaml"
    path.write_text(scenario.to_yaml())
    assert path.read_text().startswith("/**/plant:\n")
    for namespace in NAMESPACES:
        plant, controller = load_params(path, namespace)
        assert plant == rclpy_overrides(path, namespace, "plant")
        assert controller == {k: v for k, v in scenario.controller_params().items() if not math.isinf(v)}
    again = Scenario.from_yaml(path)
    assert again.plant_params() == scenario.plant_params()


def test_plant_process_in_a_namespace_runs_the_scenario(processes, ros):
    """``python -m pitch_sim.nodes.plant --ros-args -r __ns:=/uav1 --params-file config/pd.yaml``
    gets the file's parameters (open loop here, so it runs on its own) and publishes under /uav1."""
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python
    from sensor_msgs.msg import JointState

    from pitch_sim.nodes import topics

    node = rclpy.create_node("ns_probe", context=ros, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=ros)
    executor.add_node(node)
    states = []
    streams = Streams(node, [node.create_subscription(JointState, "/uav1/pitch/state",
                                                      lambda m: states.append(topics.from_state(m)), topics.qos(100000))])
    client = node.create_client(GetParameters, "/uav1/plant/get_parameters")
    plant = processes.node("plant", "-r", "__ns:=/uav1", "-p", "stay_up:=true",
                           params_file=ROOT / "config" / "step_c0.5.yaml")
    try:
        assert client.wait_for_service(timeout_sec=20), plant.log_path.read_text()
        future = client.call_async(GetParameters.Request(names=["input.type", "duration", "damping"]))
        assert streams.spin_until(executor, future.done, 20)
        assert [parameter_value_to_python(v) for v in future.result().values] == ["step", 6.0, 0.5]
        assert streams.spin_until(executor, lambda: len(states) >= 6001, 60), (len(states), plant.log_path.read_text())
        plant_values, _ = load_params(ROOT / "config" / "step_c0.5.yaml", "/uav1")
        offline = Scenario.from_params(plant_values)
        from pitch_sim.sim.engine import simulate_scenario
        theta = [s[1] for s in states[:6001]]
        assert theta == list(simulate_scenario(offline).theta)
    finally:
        executor.shutdown()
        node.destroy_node()


def test_two_namespaced_loops_with_one_clock_owner(processes, ros):
    """Several vehicles: /uav1 and /uav2 each run the scenario on their own topics; only /uav1
    publishes the global /clock (publish_clock:=false for the other)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from pitch_sim.nodes import topics
    from pitch_sim.sim.engine import simulate_scenario

    node = rclpy.create_node("fleet_probe", context=ros, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=ros)
    executor.add_node(node)
    states = {ns: [] for ns in ("/uav1", "/uav2")}
    streams = Streams(node, [node.create_subscription(JointState, f"{ns}/pitch/state",
                                                      lambda m, got=got: got.append(topics.from_state(m)),
                                                      topics.qos(100000)) for ns, got in states.items()])
    path = ROOT / "config" / "step_c0.5.yaml"
    for ns, clock in (("/uav1", "true"), ("/uav2", "false")):  # 3 s of the scenario (its step at 2 s) show it
        processes.node("plant", "-r", f"__ns:={ns}", "-p", f"publish_clock:={clock}", "-p", "stay_up:=true",
                       "-p", "duration:=3.0", params_file=path, name=f"plant{ns.replace('/', '_')}")
    try:
        assert streams.spin_until(executor, lambda: all(len(s) >= 3001 for s in states.values()), 60), \
            {ns: len(s) for ns, s in states.items()}
        clock_owners = {i.node_namespace for i in node.get_publishers_info_by_topic("/clock")}
        assert clock_owners == {"/uav1"}
        reference = list(simulate_scenario(replace(Scenario.from_yaml(path), duration=3.0)).theta)
        assert all([s[1] for s in got[:3001]] == reference for got in states.values())
    finally:
        executor.shutdown()
        node.destroy_node()


def test_the_readme_lists_every_shipped_scenario_where_it_lists_them():
    """README's shipped scenarios (Command line) and the launch file's `scenario` argument (Launch
    arguments) name every file of config/ but the DDS profile (step_c0.2 … step_c10 as a range)."""
    import re

    from pitch_sim.base.resources import shipped_scenarios

    readme = (ROOT / "README.md").read_text()
    names = set(shipped_scenarios())
    for where in ("Shipped scenarios:", "Launch arguments ("):
        text = readme[readme.index(where):][:900]
        listed = set(re.findall(r"`([a-z_][\w.]*)`", text))
        listed |= {n for n in names if n.startswith("step_c") and "`step_c0.2` … `step_c10`" in text}
        assert names <= listed, (where, sorted(names - listed))
