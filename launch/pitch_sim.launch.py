"""The pitch loop from one scenario file: plant, controller (PD, an outside one, or none) and recorder.

    ros2 launch pitch_sim pitch_sim.launch.py                                # shipped scenario pd
    ros2 launch pitch_sim pitch_sim.launch.py scenario:=step_c0.5            # open loop (no controller)
    ros2 launch pitch_sim pitch_sim.launch.py scenario:=/path/to/my.yaml mode:=realtime
    ros2 launch pitch_sim pitch_sim.launch.py namespace:=uav1 record:=true output:=uav1.mcap
    ros2 launch pitch_sim pitch_sim.launch.py controller:=external           # your controller closes the loop
    ros2 launch pitch_sim pitch_sim.launch.py mode:=realtime stay_up:=true   # live tuning: steps until Ctrl-C
    ros2 launch pitch_sim pitch_sim.launch.py mode:=realtime stay_up:=true live:=true   # ... watched in Foxglove

``scenario`` is a path or the name of a shipped scenario (share/pitch_sim/config/NAME.yaml); a
scenario that does not exist or has no plant section stops the launch with an error naming it.
``controller``: ``auto`` (PD when the file has a pd_controller section, else open loop), ``pd``,
``external`` (the plant waits for an outside controller on pitch/moment) or ``none`` (open loop).
With ``record:=true`` the recorder writes ``output`` and the plant waits for it too, so the log
holds every state. The launch ends when the plant finishes a finite scenario (it exits once
every subscriber acknowledged the last state) and says so; ``stay_up:=true`` keeps it up.
"""

import os

from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

CONTROLLERS = ("auto", "pd", "external", "none")
ARGUMENTS = (
    ("scenario", "pd", "Scenario: a params file path, or a shipped name (pd, pd_noisy, pd_track, step_c0.5, ...)"),
    ("controller", "auto", "auto (pd if the scenario has a pd_controller section, else none), pd, "
                           "external (wait for an outside controller on pitch/moment) or none (open loop)"),
    ("mode", "", "Plant mode: lockstep or realtime ('' = the scenario's, default lockstep)"),
    ("namespace", "", "Namespace of the loop's nodes and topics (e.g. uav1; /clock stays global)"),
    ("record", "false", "Start the recorder (the plant waits for it, so every state is logged)"),
    ("output", "", "Recorder output .mcap ('' = pitch_sim_<UTC time>.mcap in the working folder)"),
    ("use_sim_time", "false", "Controller follows the /clock published by the plant"),
    ("publish_clock", "true", "Plant publishes /clock (with several loops: only one of them)"),
    ("stay_up", "false", "Keep the nodes up after the plant finished a finite scenario; in realtime "
                         "mode without a duration: step until stopped (live tuning)"),
    ("duration", "", "Simulated time to run [s]: '' = the scenario's, 0 = until stopped"),
    ("live", "false", "Start live_view: the loop's topics on a Foxglove WebSocket server (ws://localhost:<live_port>)"),
    ("live_port", "8765", "Port of live_view's server"),
    ("live_rate", "auto", "live_view's max_rate [Hz]: auto = every message in realtime mode, the plant's 60 Hz "
                          "display copy of the states and moment in lockstep (the loop keeps its speed); "
                          "0 = every message"),
    ("end_with_plant", "true", "Stop every node when the plant ends (the fleet launch sets false and ends when "
                               "every vehicle's plant ended)"),
)


def _flag(context, name):
    value = LaunchConfiguration(name).perform(context).strip().lower()
    if value not in ("true", "false"):
        raise RuntimeError(f"{name}:={value!r} is invalid: must be true or false")
    return value == "true"


def _loop(context):
    from pitch_sim.base.resources import config_path, shipped_scenarios
    from pitch_sim.core.scenario import load_params
    from pitch_sim.runs.plan import controller_remaps, recorder_params

    arg = {name: LaunchConfiguration(name).perform(context).strip() for name, _, _ in ARGUMENTS}
    path = config_path(arg["scenario"])
    if not path.is_file():
        raise RuntimeError(f"scenario:={arg['scenario']!r} is invalid: no such file, nor a shipped scenario "
                           f"(shipped: {', '.join(shipped_scenarios())})")
    namespace = "/" + arg["namespace"].strip("/") if arg["namespace"].strip("/") else ""
    plant_values, controller_values = load_params(path, namespace or "/")
    controller = arg["controller"].lower()
    if controller not in CONTROLLERS:
        raise RuntimeError(f"controller:={controller!r} is invalid: must be one of {', '.join(CONTROLLERS)}")
    if controller == "auto":
        controller = "pd" if controller_values is not None else "none"
    if arg["mode"] not in ("", "lockstep", "realtime"):
        raise RuntimeError(f"mode:={arg['mode']!r} is invalid: must be lockstep or realtime")
    record, stay_up = _flag(context, "record"), _flag(context, "stay_up")
    closed = controller != "none"
    plant_overrides = {"command_publishers": 1 if closed else 0,
                       "state_subscribers": int(closed) + int(record),
                       "stay_up": stay_up, "publish_clock": _flag(context, "publish_clock"),
                       "linger": 0.0}  # the launch starts every subscriber it waits for
    if arg["mode"]:
        plant_overrides["mode"] = arg["mode"]
    mode = plant_overrides.get("mode", plant_values.get("mode", "lockstep"))
    if arg["duration"]:
        try:
            duration = float(arg["duration"])
        except ValueError:
            duration = float("nan")
        if not 0.0 <= duration <= 1e9:
            raise RuntimeError(f"duration:={arg['duration']!r} is invalid: must be a number of seconds in "
                               "[0, 1e9] (0 = until stopped)")
        plant_overrides["duration"] = duration
    elif stay_up and mode == "realtime":
        plant_overrides["duration"] = 0.0  # live tuning: the scenario's inputs, stepping until stopped
    # (a node whose launch process dies stops itself: ros2 launch's SIGTERM handler cancels the
    # launch without stopping its processes, "using SIGTERM can result in orphaned processes")
    from pitch_sim.nodes.stop import PARENT_ENV

    common = {"namespace": namespace, "output": "screen", "emulate_tty": True,
              "additional_env": {PARENT_ENV: str(os.getpid())}}
    plant = Node(package="pitch_sim", executable="plant", name="plant",
                 parameters=[str(path), plant_overrides], **common)
    until = plant_overrides.get("duration", plant_values.get("duration", 0.0))
    actions = [LogInfo(msg=f"pitch_sim: scenario {path}, controller {controller}, mode {mode}, "
                           + (f"duration {until:g} s" if until else "running until stopped")
                           + (f", namespace {namespace}" if namespace else "")), plant]
    if controller == "pd":
        remaps = list(controller_remaps(plant_values.get("control_period", 1)).items())
        actions.append(Node(package="pitch_sim", executable="pd_controller", name="pd_controller",
                            parameters=[str(path), {"use_sim_time": _flag(context, "use_sim_time")}],
                            remappings=remaps, **common))
    if record:
        actions.append(Node(package="pitch_sim", executable="recorder", name="recorder",
                            parameters=[recorder_params(arg["output"], path, closed)], **common))
    if _flag(context, "live"):
        if not arg["live_port"].isdigit() or not 0 <= int(arg["live_port"]) <= 65535:
            raise RuntimeError(f"live_port:={arg['live_port']!r} is invalid: must be a port number in [0, 65535]")
        actions.append(Node(package="pitch_sim", executable="live_view", name="live_view",
                            parameters=[{"port": int(arg["live_port"]), "max_rate": _live_rate(arg["live_rate"], mode)}],
                            **common))
    if _flag(context, "end_with_plant"):
        actions.append(RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=_plant_exited)))
    return actions


def _live_rate(text, mode):
    """live_view's max_rate for ``live_rate:=text`` (module ARGUMENTS)."""
    from pitch_sim.core.parameters import LOCKSTEP_VIEW_RATE

    if text == "auto":
        return LOCKSTEP_VIEW_RATE if mode == "lockstep" else 0.0
    try:
        rate = float(text)
    except ValueError:
        rate = float("nan")
    if not 0.0 <= rate <= 1000.0:
        raise RuntimeError(f"live_rate:={text!r} is invalid: must be auto or a rate in [0, 1000] Hz (0 = every message)")
    return rate


def _plant_exited(event, context):
    """The plant ended (a finite scenario, an error, or the launch is stopping): stop the other
    nodes and say why."""
    if context.is_shutdown:  # Ctrl-C (or another shutdown) came first: the plant was stopped
        return [LogInfo(msg="pitch_sim: the plant stopped with the launch")]
    if event.returncode == 0:
        text = "the plant finished the scenario; stopping the other nodes (stay_up:=true keeps them up)"
    else:
        text = f"the plant exited with code {event.returncode}; stopping the other nodes"
    return [LogInfo(msg=f"pitch_sim: {text}"), EmitEvent(event=Shutdown(reason=text))]


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text) for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_loop),
    ])
