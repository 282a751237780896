"""``pitch-sim run``: run a scenario through real ROS processes (plant, controller) over DDS.

Prints the same metrics table as ``pitch-sim simulate`` and max |θ_ros − θ_offline|, the
self-check that a lockstep run reproduces the offline engine. Isolated by default:
localhost-only discovery, domain from --domain, else ROS_DOMAIN_ID, else one picked and printed.
``--discovery subnet --external pd_controller`` runs across hosts: the controller (or the
recorder) is started on another machine and the plant waits for it. Every process loads the
Fast DDS profile config/fastdds.xml unless FASTRTPS_DEFAULT_PROFILES_FILE names another ('none':
Fast DDS's defaults).
"""

import math
import re
import sys
import tempfile
import time
from pathlib import Path

from ..base.validation import ParameterError
from ..core import parameters

#: The self-check line ``main`` prints (benchmarks and tests read their numbers with it).
SELF_CHECK = re.compile(r"max \|θ_ros − θ_offline\| = (?P<deviation>\S+) rad over (?P<states>\d+) states; "
                        r"(?P<steps>\d+) steps in (?P<wall>\S+) s wall \(\S+ steps/s\); timeouts (?P<timeouts>\d+)")


def add_arguments(parser):
    from ..runs.plan import STALL

    from .simulate import add_scenario_arguments

    add_scenario_arguments(parser)
    parser.add_argument("--domain", type=int, default=None,
                        help="ROS_DOMAIN_ID for the processes (default: environment, else picked)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default=None,
                        help="plant mode (default: the scenario's, lockstep)")
    parser.add_argument("--real-time-factor", dest="real_time_factor", type=float, default=None)
    parser.add_argument("--timeout", type=float, default=None, help="wall seconds before giving up (default: no limit; a run in which no state "
                        f"arrives for {STALL:g} s is given up)")
    parser.add_argument("--out", default=None, help="also write trajectory.csv, metrics.json, figures here")
    parser.add_argument("--no-plots", action="store_true", help="with --out: skip the figures")
    parser.add_argument("--record", default=None, metavar="LOG.mcap",
                        help="MCAP log of the run (default: logs/<scenario>_<UTC time>.mcap); never overwritten")
    parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
    parser.add_argument("--composed", action="store_true",
                        help="compose plant, controller and recorder in this process (same nodes and "
                             "topics, no process hop: several times faster in lockstep)")
    parser.add_argument("--live", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                        help="also start live_view: the loop's topics on a Foxglove WebSocket server, "
                             "ws://localhost:PORT (default 8765); every message with --mode realtime, "
                             f"the plant's {parameters.LOCKSTEP_VIEW_RATE:g} Hz display copy in lockstep (the loop keeps its speed)")
    network = parser.add_argument_group("across hosts (doc/nodes.md, 'Over a network')")
    network.add_argument("--discovery", choices=("localhost", "subnet"), default="localhost",
                         help="localhost: this machine only (default); subnet: also nodes on other hosts "
                              "of the local network (multicast; ROS_STATIC_PEERS for unicast peers)")
    network.add_argument("--external", default="", metavar="NODE[,NODE]",
                         help="nodes started on another host (pd_controller, recorder): waited for, "
                              "not started here")


def write_params_file(args, path):
    """The scenario file with the command-line overrides applied, every plant parameter kept."""
    import yaml

    from ..core.scenario import params_document
    from .simulate import scenario_params

    _, plant_values, controller_values = scenario_params(args)
    path.write_text(yaml.safe_dump(params_document(plant_values, controller_values), sort_keys=False))


def start_viewer(port, domain, discovery, max_rate=0.0):
    """live_view as a child process of this run (its own process group, dies with it); waits until
    it serves, so it sees the run from its first step. ``max_rate``: its parameter (0: every message)."""
    import os
    import subprocess

    from ..nodes.stop import PARENT_ENV, held_in_children
    from ..runs.plan import node_module, ros_environment

    env = {**ros_environment(domain, discovery), PARENT_ENV: str(os.getpid())}
    out = tempfile.TemporaryFile()
    with held_in_children():  # (a stop during its start-up waits for its handler: nodes.stop)
        proc = subprocess.Popen([*node_module("live_view"), "-p", f"port:={port}", "-p", f"max_rate:={max_rate!r}"],
                                env=env, stdout=out,
                                stderr=subprocess.STDOUT, process_group=0)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and proc.poll() is None:
        out.seek(0)
        text = out.read().decode(errors="replace")
        if "serving" in text:
            shown = "every message" if not max_rate else f"states and moment from the plant's display copy at {max_rate:g} Hz"
            print(f"live_view: Foxglove WebSocket on ws://localhost:{port}, {shown} (open it in Foxglove; layout: "
                  "share/pitch_sim/layouts/pitch_sim.foxglove.json)", flush=True)
            return proc, out
        time.sleep(0.05)
    out.seek(0)
    said = [line for line in out.read().decode(errors="replace").splitlines() if "error" in line.lower()]
    proc.kill()
    raise ParameterError("--live", port, f"live_view did not start ({said[-1].strip() if said else 'no answer in 30 s'})")


def stop_viewer(viewer):
    """Stop live_view (SIGINT) and print its account of what it served."""
    from ..runs.processes import stop_process

    proc, out = viewer
    stop_process(proc)
    out.seek(0)
    for line in out.read().decode(errors="replace").splitlines():
        if "[live_view]" in line and ("received" in line or " shown " in line):
            print("live_view: " + line.split("]: ", 1)[-1])


def next_moment(traj, offline):
    """moment[N] of the run's trajectory, the engine's convention (README, sampling): u_N, the moment
    the step after the last state would apply over [t_N, t_{N+1}), as ``simulate`` writes it. The
    ROS run never takes that step; in lockstep its moments are a function of the scenario and the
    states and commands alone, so when every state (true and measured) and every command equals
    the offline engine's, u_N is the engine's. Otherwise (real time, a deviation) the last applied
    moment u_{N−1}, held."""
    import numpy as np

    def same(a, b, last=True):
        return a.size == b.size and np.array_equal(a if last else a[:-1], b if last else b[:-1])

    def measured(t):  # the state the controller saw (the true one with an ideal sensor)
        return (t.theta if t.theta_measured is None else t.theta_measured,
                t.q if t.q_measured is None else t.q_measured)

    exact = (same(traj.theta, offline.theta) and same(traj.q, offline.q)
             and all(same(a, b) for a, b in zip(measured(traj), measured(offline)))
             and (traj.command is None or offline.command is None or same(traj.command, offline.command, last=False)))
    return float(offline.moment[-1]) if exact else float(traj.moment[-2])


def record_line(record, problem, recorder_failed):
    """What the run says of its log: recorded (whole), recorded but incomplete (the run stopped
    or failed, or the recorder did), or not written at all (stopped before the recorder made it):
    never 'recorded' for a file that is not there."""
    if not record.exists():
        return f"no log: {record} was not written (the run ended before the recorder created it)"
    if recorder_failed or problem:
        why = "the recorder failed" if recorder_failed else "the run did not finish"
        return f"recorded {record}, incomplete: {why} (pitch-sim analyze {record} reads what it holds)"
    return f"recorded {record} (pitch-sim analyze {record})"


def check_options(args):
    """The options that need no scenario, checked before anything starts (one line, exit 2)."""
    if args.no_record and args.record:
        raise ParameterError("--record", args.record, "cannot be used with --no-record (record, or do not)")
    if args.live is not None and not 0 < args.live <= 65535:
        raise ParameterError("--live", args.live, "must be a TCP port in [1, 65535]")
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ParameterError("--timeout", args.timeout, "must be a number of wall seconds > 0")
    if args.real_time_factor is not None and not (math.isfinite(args.real_time_factor)
                                                  and 0.0 <= args.real_time_factor <= 1e6):
        raise ParameterError("--real-time-factor", args.real_time_factor,
                             "must be in [0, 1e6] (0: as fast as possible in lockstep, 1 in real time)")


def main(args):
    import numpy as np

    from ..analysis.tables import metrics_table
    from ..base import budget, dds, outputs
    from ..core.integrator import check_dt
    from ..nodes.stop import install
    from ..response.evaluation import evaluate
    from ..runs.loop import run_loop
    from ..runs.plan import check_network, pick_domain_id
    from ..sim.engine import simulate_scenario
    from .simulate import check_cost, load_scenario, write_outputs

    check_options(args)
    scenario = load_scenario(args)
    c = scenario.controller
    check_dt(scenario.plant, scenario.dt, c.kp if c else 0.0, c.kd if c else 0.0)
    if args.real_time_factor is not None:  # (the plant's rule, before any process starts)
        parameters.check_pacing(scenario.dt, args.real_time_factor, "--real-time-factor")
    out = outputs.folder(args.out) if args.out else None
    states = scenario.steps + 1
    budget.check_memory("duration", scenario.duration, states * (budget.RUN_STATE + budget.SIMULATE_STEP),
                        f"a run of {states:,} states through the nodes")
    if out is not None:
        check_cost(scenario, out)
    offline = simulate_scenario(scenario)
    extra = {}
    if args.mode:
        extra["mode"] = args.mode
    if args.real_time_factor is not None:
        extra["real_time_factor"] = args.real_time_factor
    domain = pick_domain_id(args.domain)
    external = check_network(args.discovery, (n.strip() for n in args.external.split(",") if n.strip()),
                             args.composed)
    dds.resolve()  # a missing profile file is an error before anything starts
    record = None if args.no_record or "recorder" in external else Path(args.record or time.strftime(
        f"logs/{scenario.name}_%Y%m%d_%H%M%S.mcap", time.gmtime()))
    if record is not None:
        if record.exists():
            raise ParameterError("record", str(record), "exists; the recorder never overwrites a log")
        outputs.target(record)  # its folder made; a symbolic link (a loop too) or a FIFO refused in one line
        budget.check_disk("record", str(record), record, states * 110, f"a log of {states:,} states")
    stop = install(stuck_after=120.0)  # SIGINT, SIGTERM, SIGHUP end the run cleanly (runs.processes)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{scenario.name}.yaml"
        write_params_file(args, path)
        print(f"scenario {scenario.name}: {'PD Kp=%g Kd=%g' % (c.kp, c.kd) if c else 'open loop'}, "
              f"dt={scenario.dt:g} s, T={scenario.duration:g} s, mode={extra.get('mode', 'lockstep')}; "
              f"ROS_DOMAIN_ID={domain}, {args.discovery} discovery"
              + (f", waiting for {', '.join(external)} on other hosts" if external else ""), flush=True)
        lockstep = extra.get("mode", "lockstep") == "lockstep"
        viewer = (start_viewer(args.live, domain, args.discovery, parameters.LOCKSTEP_VIEW_RATE if lockstep else 0.0)
                  if args.live is not None else None)
        try:
            result = run_loop(path, domain_id=domain, extra_plant_params=extra, timeout=args.timeout, record=record,
                              commands=out is not None,
                              composed=args.composed, discovery=args.discovery, external=external, stop=stop)
        finally:
            if viewer is not None:
                stop_viewer(viewer)
    traj = result.trajectory
    codes = ", ".join(f"{k}={v}" for k, v in result.returncodes.items()) or "none: no node had started"
    recorder_failed = result.returncodes.get("recorder", 0) != 0
    problem = result.problem(offline.t.size)
    if record is not None:
        print(record_line(record, problem, recorder_failed))
        for line in result.logs.get("recorder", "").splitlines():  # its own account of what it wrote
            if line.startswith("[recorder]"):
                print(line)
    said = [line for line in result.logs.get("recorder", "").splitlines() if "error:" in line]
    if recorder_failed and problem and said and not result.stopped_by:
        # The recorder failed first (e.g. no room for the log's header) and the run stopped with it:
        # its reason is the cause, not the states the run then did not collect.
        print(f"pitch-sim run: error: {said[-1].split('error:', 1)[1].strip()} (the run stopped with the recorder: "
              f"{problem})", file=sys.stderr)
        return 2
    if problem:
        print(f"pitch-sim run: error: {problem} (exit codes {codes})", file=sys.stderr)
        if not result.stopped_by:
            for name, log in result.logs.items():
                print(f"--- {name} ---\n{log}", file=sys.stderr)
        return 128 + result.stopped_by if result.stopped_by else 1
    if recorder_failed:
        print(f"pitch-sim run: error: the recording {record} is incomplete: "
              + (said[-1].split("error:", 1)[1].strip() if said else f"the recorder exited with code "
                 f"{result.returncodes['recorder']}"), file=sys.stderr)
        return 2
    traj.moment[-1] = next_moment(traj, offline)
    metrics = evaluate(scenario, traj)
    print(metrics_table({f"{scenario.name} (ros)": metrics.as_dict(),
                         f"{scenario.name} (offline)": evaluate(scenario, offline).as_dict()}))
    d = result.diagnostics
    wall = float(d.get("wall_time", "nan"))
    print(f"max |θ_ros − θ_offline| = {np.max(np.abs(traj.theta - offline.theta)):.3g} rad "
          f"over {traj.t.size} states; {d.get('steps', '?')} steps in {wall:.3g} s wall "
          f"({float(d.get('steps', 0)) / wall if wall > 0 else math.nan:,.0f} steps/s); "
          f"timeouts {d.get('command_timeouts', '?')}, rejected {d.get('commands_rejected', '?')}, "
          f"overruns {d.get('overruns', '?')}; exit codes {codes}")
    if out is not None:
        for written in write_outputs(scenario, traj, metrics, out, plots=not args.no_plots, label="ros"):
            print(f"wrote {written}")
    return 0 if all(code == 0 for code in result.returncodes.values()) else 1
