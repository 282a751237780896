"""``pitch-sim study [NAME ...]``: regenerate the study's figures, tables and report.md/metrics.json."""

import sys
import time
from pathlib import Path

from ..studies import STUDIES


def add_arguments(parser):
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"studies to run (default: all): {', '.join(STUDIES)}")
    parser.add_argument("--out", default="out/study", help="output folder (default: out/study)")
    parser.add_argument("--quick", action="store_true",
                        help="reduced grids and coarser steps (for tests and previews)")
    parser.add_argument("--via-ros", action="store_true",
                        help="also run the damping and step-vs-pd scenarios through the ROS node loop "
                             "and compare their metrics with the offline ones")
    parser.add_argument("--composed", action="store_true",
                        help="with --via-ros: compose the nodes in one process instead of one process each")
    parser.add_argument("--domain", "--domain-id", dest="domain_id", type=int, default=None,
                        help="ROS_DOMAIN_ID for --via-ros (default: ROS_DOMAIN_ID or one from the PID)")


def run_studies(names, out, quick=False, echo=print):
    """Run the named studies (all if empty) into ``out``; return their StudyResults."""
    from ..base import outputs
    from ..studies import study_module
    from ..studies.common import Progress

    modules = [(name, study_module(name)) for name in names or list(STUDIES)]  # every name before any runs
    outputs.folder(out)
    results = []
    for name, module in modules:
        echo(f"[{name}] {module.TITLE}")
        start = time.monotonic()
        result = module.run(out, quick=quick, progress=Progress(name))
        result.seconds = time.monotonic() - start
        for line in result.printed:
            echo(f"  {line}")
        for table in result.tables:
            echo("  " + table.caption)
            echo("\n".join("    " + row for row in table.text().splitlines()))
        for line in result.reading:
            echo(f"  {line}")
        echo(f"  ({result.seconds:.1f} s; figures: {', '.join(result.figures)})")
        results.append(result)
    return results


def main(args):
    from ..studies import report

    from ..studies import study_module

    for name in args.names:  # every name and flag is checked before any study runs
        study_module(name)
    if args.via_ros or args.domain_id is not None:
        from ..runs.plan import pick_domain_id

        pick_domain_id(args.domain_id)
    out = Path(args.out)
    start = time.monotonic()
    results = run_studies(args.names, out, quick=args.quick)
    via_ros = None
    if args.via_ros:
        from ..studies import via_ros as ros_check

        layout = "composed in one process" if args.composed else "one process per node"
        print(f"[via-ros] damping and step-vs-pd scenarios through the node loop ({layout})")
        via_ros = ros_check.compare(out, domain_id=args.domain_id, progress=print, composed=args.composed)
    runtime = time.monotonic() - start
    paths = report.write(out, results, runtime=runtime, quick=args.quick, via_ros=via_ros)
    for path in paths:
        print(f"wrote {path}")
    found = report.discrepancies(results)
    if found:
        print(f"{len(found)} statements of the study differ from the numbers (see report.md)")
    print(f"total {runtime:.1f} s")
    if via_ros is not None and not via_ros.get("all_equal", False):
        print("via-ros: node-loop metrics differ from the offline ones", file=sys.stderr)
        return 1
    return 0
