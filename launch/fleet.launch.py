"""Several vehicles: one pitch loop per namespace (uav1 … uavN), one clock owner, a recorder each.

    ros2 launch pitch_sim fleet.launch.py                                    # 2 vehicles, scenario pd
    ros2 launch pitch_sim fleet.launch.py vehicles:=3 record:=true output:=logs/fleet_
    ros2 launch pitch_sim fleet.launch.py mode:=realtime stay_up:=true       # live tuning of every vehicle

Each vehicle is ``pitch_sim.launch.py`` in its own namespace (``uav1``, ``uav2``, …): plant,
controller and, with ``record:=true``, a recorder writing ``<output>uavK.mcap``. Only ``uav1``'s
plant publishes the global ``/clock`` (``publish_clock:=false`` for the others); in lockstep
each loop steps at its own speed, so ``use_sim_time`` nodes follow uav1's time. The launch ends
when every vehicle's plant has ended a finite scenario (or on Ctrl-C). ``pitch-sim analyze`` of
one vehicle's log reads its namespace's loop; a log recording several (``topics`` of several
namespaces) lists them and takes ``--namespace``.
"""

from pathlib import Path

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, IncludeLaunchDescription, LogInfo,
                            OpaqueFunction, RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration

ARGUMENTS = (
    ("vehicles", "2", "Number of vehicles (namespaces uav1 … uavN), 1 … 20"),
    ("scenario", "pd", "Scenario of every vehicle: a params file path, or a shipped name"),
    ("controller", "auto", "As pitch_sim.launch.py: auto, pd, external or none"),
    ("mode", "", "Plant mode: lockstep or realtime ('' = the scenario's)"),
    ("record", "false", "A recorder per vehicle"),
    ("output", "", "Recorders write <output>uavK.mcap ('' = uavK.mcap in the working folder)"),
    ("stay_up", "false", "Keep the nodes up after the plants finished (realtime without duration: until stopped)"),
    ("duration", "", "Simulated time to run [s]: '' = the scenario's, 0 = until stopped"),
)


def _fleet(context):
    text = LaunchConfiguration("vehicles").perform(context).strip()
    if not text.isdigit() or not 1 <= int(text) <= 20:
        raise RuntimeError(f"vehicles:={text!r} is invalid: must be a whole number in [1, 20]")
    count = int(text)
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    single = str(Path(__file__).resolve().with_name("pitch_sim.launch.py"))
    actions = [LogInfo(msg=f"pitch_sim fleet: {count} vehicles (uav1 … uav{count}), /clock from uav1")]
    for k in range(1, count + 1):
        ns = f"uav{k}"
        launch_arguments = {"scenario": arg["scenario"], "controller": arg["controller"], "mode": arg["mode"],
                            "namespace": ns, "record": arg["record"], "output": f"{arg['output']}{ns}.mcap",
                            "stay_up": arg["stay_up"], "duration": arg["duration"],
                            "publish_clock": "true" if k == 1 else "false", "end_with_plant": "false"}
        actions.append(IncludeLaunchDescription(PythonLaunchDescriptionSource(single),
                                                launch_arguments=launch_arguments.items()))
    ended = []

    def plant_ended(event, _context):
        if getattr(event.action, "node_name", "").rsplit("/", 1)[-1] != "plant" or _context.is_shutdown:
            return None
        ended.append(event.returncode)
        if len(ended) < count:
            return [LogInfo(msg=f"pitch_sim fleet: {len(ended)} of {count} plants ended")]
        text = (f"every vehicle's plant finished ({count}); stopping the other nodes" if not any(ended)
                else f"the plants ended with exit codes {ended}; stopping the other nodes")
        return [LogInfo(msg=f"pitch_sim fleet: {text}"), EmitEvent(event=Shutdown(reason=text))]

    actions.append(RegisterEventHandler(OnProcessExit(on_exit=plant_ended)))
    return actions


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text) for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_fleet),
    ])
