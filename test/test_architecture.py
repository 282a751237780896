"""The tree shows the layers and the imports obey them: every import of every module (also those
inside functions) goes to its own layer or one the layer may import, the ROS-free layers import
no ROS package anywhere, there is no import cycle between modules, and every layer's ``__init__``
says what it holds and what it may import."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pitch_sim"

#: Layer -> the layers it may import (besides itself), as each layer's __init__ docstring says.
ALLOWED = {
    "base": set(),
    "core": {"base"},
    "response": {"base", "core"},
    "sim": {"base", "core", "response"},
    "logs": {"base", "core"},
    "analysis": {"base", "core", "response", "sim", "logs"},
    "sweep": {"base", "core", "response", "sim", "analysis"},
    "netlab": set(),
    "nodes": {"base", "core", "response", "sim", "logs"},
    "runs": {"base", "core", "response", "sim", "logs", "analysis", "nodes"},
    "studies": {"base", "core", "response", "sim", "logs", "analysis", "sweep", "runs"},
    "commands": {"base", "core", "response", "sim", "logs", "analysis", "sweep", "runs", "studies", "nodes"},
    "": {"base", "commands"},  # pitch_sim/__init__.py, cli.py
}
#: Layers that must run on a machine without ROS: no ROS import anywhere in them.
ROS_FREE = ("base", "core", "response", "sim", "logs", "analysis", "sweep", "netlab", "studies")
ROS_PACKAGES = {"rclpy", "rcl_interfaces", "sensor_msgs", "std_msgs", "std_srvs", "rosgraph_msgs",
                "diagnostic_msgs", "builtin_interfaces", "geometry_msgs", "launch", "launch_ros",
                "ament_index_python", "rosidl_runtime_py", "rosbag2_py"}
#: ROS-free modules allowed to *look for* an optional ROS package (no import of it).
OPTIONAL_ROS = {"base.resources": {"ament_index_python"}}


def modules():
    """{dotted name relative to pitch_sim: path} of every module."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = modules()


def layer(name):
    return name.split(".")[0] if "." in name or name in ALLOWED else ""


def imports(name, path):
    """[(line, absolute module imported)] of a module, relative imports resolved."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ["pitch_sim"] + ([p for p in package.split(".") if p])
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for alias in node.names:  # "from pkg import module" names a module
                candidate = f"{target}.{alias.name}"
                found.append((node.lineno, candidate if candidate.removeprefix("pitch_sim.") in MODULES else target))
    return found


def test_every_module_sits_in_a_layer_folder():
    flat = sorted(name for name in MODULES if layer(name) == "" and name not in ("", "cli"))
    assert flat == [], f"modules outside the layer folders: {flat}"
    assert set(layer(name) for name in MODULES) == set(ALLOWED)


@pytest.mark.parametrize("folder", sorted(k for k in ALLOWED if k))
def test_every_layer_says_what_it_holds_and_may_import(folder):
    doc = ast.get_docstring(ast.parse((PACKAGE / folder / "__init__.py").read_text())) or ""
    assert len(doc.split()) >= 15, f"{folder}/__init__.py needs a docstring saying what it holds"
    may = ALLOWED[folder]
    if may:
        named = {word.strip("`,.;()") for word in doc.replace("``", " ").split()}
        assert may <= named, (folder, "the docstring does not name the layers it may import", sorted(may - named))
    if folder in ROS_FREE:
        assert "ROS-free" in doc, folder


def test_imports_go_down_the_layers_only():
    wrong = []
    for name, path in MODULES.items():
        mine = layer(name)
        for line, target in imports(name, path):
            if not target.startswith("pitch_sim.") and target != "pitch_sim":
                continue
            other = layer(target.removeprefix("pitch_sim").lstrip("."))
            if other != mine and other not in ALLOWED[mine]:
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {mine or 'pitch_sim'} imports {target}")
    assert wrong == [], "\n".join(wrong)


@pytest.mark.parametrize("folder", ROS_FREE)
def test_ros_free_layers_import_no_ros(folder):
    found = []
    for name, path in MODULES.items():
        if layer(name) != folder:
            continue
        for line, target in imports(name, path):
            top = target.split(".")[0]
            if top in ROS_PACKAGES and top not in OPTIONAL_ROS.get(name, ()):
                found.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {target}")
    assert found == [], "\n".join(found)


def test_no_import_cycle_between_modules():
    graph = {name: {t.removeprefix("pitch_sim.") for _, t in imports(name, path) if t.startswith("pitch_sim.")}
             & set(MODULES) for name, path in MODULES.items()}
    for name in graph:  # a package's __init__ is not an edge into its modules
        graph[name].discard("")
    state, stack, cycles = {}, [], []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert cycles == [], "\n".join(cycles)


def test_the_checks_see_a_wrong_import(tmp_path, monkeypatch):
    """The direction rule catches a lower layer importing a higher one (the test can fail)."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from ..nodes import plant\n    import rclpy\n")
    found = imports("core.bad", bad)
    assert (2, "pitch_sim.nodes.plant") in found and (3, "rclpy") in found
    assert "nodes" not in ALLOWED["core"]
