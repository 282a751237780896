"""Lockstep across a lossy link: steps/s, timeouts and exactness of ``pitch-sim run`` with the
controller on another host, under 0/1/5 % loss each way at 2 ms and 20 ms one-way delay, with
Fast DDS's default reliability timing ("before") and config/fastdds.xml ("after"), side by side
in one run; plus both on one host (shared memory, no relay) for the profile's cost there.

    sudo .venv/bin/python bench/network.py [--steps 400 --steps-slow 100] [--domain 65]
        [--recorder] [--variant NAME:ELEMENT=SECONDS[,ELEMENT=SECONDS]] [--write FILE]

Hosts are network namespaces on one bridge (pitch_sim.netlab); the plant's link goes through
the user-space relay (delay, seeded loss), its counters give the frames per step each way. Each
run is what a user types: on the plant's host ``pitch-sim run pd --discovery subnet --external
pd_controller --no-record`` (plant + collector + offline self-check), on the controller's host
``python -m pitch_sim.nodes.pd_controller``; ``--recorder`` adds a recorder on a third host (a
second reader of states and commands). steps/s = steps / the plant's wall time from its start to
its finish. ``--variant`` adds a profile column: config/fastdds.xml with Fast DDS timing elements
set (writer: heartbeatPeriod, nackResponseDelay; reader: heartbeatResponseDelay), e.g.
``respond-at-once:heartbeatResponseDelay=0``. Needs root.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pitch_sim.base.resources import config_path  # noqa: E402
from pitch_sim.commands.run import SELF_CHECK  # noqa: E402
from pitch_sim.netlab import hosts  # noqa: E402
from pitch_sim.netlab.relay import parse_seconds  # noqa: E402
from pitch_sim.runs.plan import node_command, recorder_params, ros_environment  # noqa: E402
from pitch_sim.runs.processes import stop_process  # noqa: E402

SHIPPED = ROOT / "config" / "fastdds.xml"
NS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"
ELEMENTS = {"heartbeatPeriod": "data_writer", "nackResponseDelay": "data_writer",
            "heartbeatResponseDelay": "data_reader"}


def variant_profile(spec, folder):
    """(name, path) of config/fastdds.xml with the timing elements of ``spec`` set."""
    name, _, settings = spec.partition(":")
    ET.register_namespace("", NS)
    tree = ET.parse(SHIPPED)
    profiles = tree.getroot().find(f"{{{NS}}}profiles")
    for setting in settings.split(","):
        element, _, value = setting.partition("=")
        if element not in ELEMENTS:
            raise SystemExit(f"bench/network.py: error: --variant {spec!r}: {element!r} is not one of "
                             f"{', '.join(ELEMENTS)}")
        kind = ELEMENTS[element]
        endpoint = profiles.find(f"{{{NS}}}{kind}")
        if endpoint is None:
            endpoint = ET.SubElement(profiles, f"{{{NS}}}{kind}", profile_name=f"pitch_sim_{kind}",
                                     is_default_profile="true")
        times = endpoint.find(f"{{{NS}}}times")
        if times is None:
            times = ET.SubElement(endpoint, f"{{{NS}}}times")
        node = times.find(f"{{{NS}}}{element}")
        if node is not None:
            times.remove(node)
        node = ET.SubElement(times, f"{{{NS}}}{element}")
        seconds = parse_seconds(value)
        ET.SubElement(node, f"{{{NS}}}sec").text = str(int(seconds))
        ET.SubElement(node, f"{{{NS}}}nanosec").text = str(int(round((seconds % 1) * 1e9)))
    path = Path(folder) / f"{name}.xml"
    tree.write(path, xml_declaration=True, encoding="UTF-8")
    return name, str(path)


def run_once(lab_hosts, domain, steps, profile):
    """One pitch-sim run, the controller (and recorder) on other hosts: (steps/s, timeouts, max |Δθ|)."""
    plant_host, control_host, logger_host = lab_hosts
    env = ros_environment(domain, "subnet" if plant_host else "localhost", profile)
    scenario = config_path("pd")
    run_argv = [sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--duration", f"{steps * 0.001:g}",
                "--theta0", "0.2", "--input-time", "0.01", "--domain", str(domain), "--no-record", "--timeout", "900"]
    helpers = []  # on one host pitch-sim run starts the controller itself
    with tempfile.TemporaryDirectory() as tmp:
        if plant_host is not None:
            external = "pd_controller,recorder" if logger_host else "pd_controller"
            run_argv = plant_host.command(run_argv + ["--discovery", "subnet", "--external", external])
            helpers.append(subprocess.Popen(control_host.command(node_command("pd_controller", scenario)),
                                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT))
            if logger_host:
                helpers.append(subprocess.Popen(logger_host.command(node_command(
                    "recorder", scenario, recorder_params(Path(tmp) / "run.mcap", scenario))),
                    env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT))
        try:
            out = subprocess.run(run_argv, env=env, capture_output=True, text=True, timeout=1200)
        finally:
            for proc in reversed(helpers):
                stop_process(proc)
    match = SELF_CHECK.search(out.stdout)
    if not match:  # (a node's exit code at SIGINT alone does not void the measurement)
        raise RuntimeError(f"pitch-sim run failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    return int(match["steps"]) / float(match["wall"]), int(match["timeouts"]), float(match["deviation"])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="lockstep steps per run at 2 ms delay")
    parser.add_argument("--steps-slow", type=int, default=100, help="lockstep steps per run at 20 ms delay")
    parser.add_argument("--domain", type=int, default=65)
    parser.add_argument("--seed", type=int, default=1, help="relay RNG seed")
    parser.add_argument("--recorder", action="store_true", help="a recorder on a third host")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME:ELEMENT=SECONDS,...",
                        help="an extra profile column (repeatable)")
    parser.add_argument("--delays", default="2ms,20ms", help="one-way delays to measure")
    parser.add_argument("--no-local", action="store_true", help="skip the one-host row")
    parser.add_argument("--write", default=None, help="also write the table (markdown) to this file")
    args = parser.parse_args()
    reason = hosts.unavailable()
    if reason:
        print(f"bench/network.py: error: {reason}", file=sys.stderr)
        return 2
    tmp = tempfile.TemporaryDirectory()
    profiles = {"before": "none", "after": str(SHIPPED)}
    profiles.update(variant_profile(spec, tmp.name) for spec in args.variant)
    load_start = os.getloadavg()
    rows = []

    def measure(label, steps, lab_hosts=(None, None, None)):
        link = lab_hosts[0].link if lab_hosts[0] else None
        row = {"link": label, "steps": steps}
        for name, profile in profiles.items():
            before = link.stats() if link else None
            rate, timeouts, deviation = run_once(lab_hosts, args.domain, steps, profile)
            after = link.stats() if link else None
            per_step = tuple(sum(after[d][k] - before[d][k] for k in ("forwarded", "dropped")) / steps
                             for d in ("a>b", "b>a")) if link else None
            row[name] = (rate, timeouts, deviation, per_step)
            print(f"{label:>20} {name:>16}: {rate:8.1f} steps/s, timeouts {timeouts:3d}, max |Δθ| {deviation:.3g} rad"
                  + (f", frames/step {per_step[0]:.1f} out {per_step[1]:.1f} in" if per_step else ""), flush=True)
        rows.append(row)

    if not args.no_local:
        measure("one host, no relay", args.steps * 10)
    for delay in (parse_seconds(d) for d in args.delays.split(",")):
        steps = args.steps if delay < 0.01 else args.steps_slow
        with hosts.Lab(prefix=f"bn{os.getpid() % 10000}") as lab:
            plant = lab.add_host("plant", delay=delay, impaired=True, seed=args.seed)
            lab_hosts = (plant, lab.add_host("control"), lab.add_host("logger") if args.recorder else None)
            for loss in (0.0, 0.01, 0.05):
                plant.link.set(loss=loss)
                measure(f"{delay * 1e3:g} ms, {loss:.0%} loss", steps, lab_hosts)
    load_end = os.getloadavg()

    names = list(profiles)
    head = " | ".join(f"{n}: steps/s | {n}: timeouts | {n}: exact | {n}: frames/step out, in" for n in names)
    lines = [f"| link (one-way delay, loss each way) | steps | {head} | after / before steps/s |",
             "|---|---:|" + "---:|---:|---:|---:|" * len(names) + "---:|"]
    for row in rows:
        cells = []
        for n in names:
            rate, timeouts, deviation, per_step = row[n]
            cells.append(f"{rate:,.1f} | {timeouts} | {'yes' if deviation == 0 else f'no ({deviation:.2g} rad)'} | "
                         + (f"{per_step[0]:.1f}, {per_step[1]:.1f}" if per_step else "—"))
        lines.append(f"| {row['link']} | {row['steps']} | " + " | ".join(cells)
                     + f" | {row['after'][0] / row['before'][0]:.2f} |")
    variants = "".join(f"\n- {spec}" for spec in args.variant)
    text = ("\n".join(lines) + f"\n\nexact: max |θ_ros − θ_offline| = 0 in pitch-sim run's self-check. "
            f"frames/step: relay frames (forwarded + dropped) per step, plant → network and back. "
            + ("A recorder on a third host. " if args.recorder else "")
            + (f"Variants of config/fastdds.xml:{variants}\n" if variants else "\n")
            + f"\nload average (1, 5, 15 min) at start {tuple(round(x, 2) for x in load_start)}, "
            f"at end {tuple(round(x, 2) for x in load_end)}\n")
    print()
    print(text)
    if args.write:
        Path(args.write).write_text(text)
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
