"""``pitch-sim layouts``: the Foxglove and PlotJuggler layouts for the loop of a namespace."""

from pathlib import Path


def add_arguments(parser):
    parser.add_argument("--namespace", default="/", metavar="NS", help="the loop's namespace (default /; e.g. /uav1)")
    parser.add_argument("--out", default=".", help="folder to write pitch_sim.foxglove.json and "
                                                   "pitch_sim.plotjuggler.xml into (default: here)")


def main(args):
    from ..analysis.layouts import foxglove_layout, plotjuggler_layout
    from ..base import outputs

    from ..logs.loops import checked_namespace

    namespace = checked_namespace(args.namespace)
    out = outputs.folder(Path(args.out))
    for name, text in (("pitch_sim.foxglove.json", foxglove_layout(namespace)),
                       ("pitch_sim.plotjuggler.xml", plotjuggler_layout(namespace))):
        with outputs.replaced(out / name, "w") as fh:
            fh.write(text)
        print(f"wrote {out / name}")
    return 0
