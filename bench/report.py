"""How a benchmark writes its result: a markdown page that starts with its title, what it measures
(the first paragraph of its docstring) and the command that made it, printed and, with an output
path, written (bench/results/NAME.md)."""

from pathlib import Path


def header(title, doc, command):
    """The first lines of a result page."""
    return [f"# {title}", "", doc.split("\n\n")[0].replace("\n", " "), "", f"    {command}", ""]


def publish(lines, out=None):
    """Print the page and write it to ``out`` when given."""
    text = "\n".join(lines)
    print(text)
    if out:
        Path(out).write_text(text + "\n")
