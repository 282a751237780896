"""colcon builds the package into a temporary workspace with the layout ``ros2 run`` relies on."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
NODES = ("plant", "pd_controller", "recorder", "replay", "composed", "live_view")


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed (pip install colcon-common-extensions colcon-ros)")
    ws = tmp_path_factory.mktemp("ws")
    subprocess.run([colcon, "--log-base", str(ws / "log"), "build", "--paths", str(REPO),
                    "--build-base", str(ws / "build"), "--install-base", str(ws / "install")],
                   cwd=ws, check=True, capture_output=True, text=True,
                   env={**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"})
    return ws / "install"


def _index_env(install):
    prefix = install / "pitch_sim"
    site = next((prefix / "lib").glob("python3*/site-packages"))
    return {**os.environ, "AMENT_PREFIX_PATH": f"{prefix}{os.pathsep}{sys.prefix}",
            "PYTHONPATH": f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def test_ament_index_finds_package_executables_and_share(install):
    code = (
        "import json, os\n"
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
        "from ament_index_python.resources import get_resource\n"
        "prefix = get_package_prefix('pitch_sim')\n"
        "share = get_package_share_directory('pitch_sim')\n"
        "lib = os.path.join(prefix, 'lib', 'pitch_sim')\n"
        "exes = sorted(f for f in os.listdir(lib) if os.access(os.path.join(lib, f), os.X_OK))\n"
        "print(json.dumps({'prefix': prefix, 'marker': get_resource('packages', 'pitch_sim')[1],\n"
        "                  'exes': exes, 'share': sorted(os.listdir(share)),\n"
        "                  'config': sorted(os.listdir(os.path.join(share, 'config'))),\n"
        "                  'launch': sorted(os.listdir(os.path.join(share, 'launch')))}))\n")
    out = subprocess.run([sys.executable, "-c", code], env=_index_env(install), check=True,
                         capture_output=True, text=True).stdout
    import json
    info = json.loads(out)
    assert Path(info["prefix"]) == install / "pitch_sim"
    assert set(NODES) | {"pitch-sim"} <= set(info["exes"])
    assert {"package.xml", "config", "launch"} <= set(info["share"])
    assert {"pd.yaml", "step_c4.yaml", "validation.yaml"} <= set(info["config"])
    assert "pitch_sim.launch.py" in info["launch"]


def test_installed_cli_runs_a_shipped_scenario_from_share(install, tmp_path):
    exe = install / "pitch_sim" / "lib" / "pitch_sim" / "pitch-sim"
    env = _index_env(install)
    out = subprocess.run([sys.executable, str(exe), "simulate", "step_c4", "--no-plots", "--out", str(tmp_path)],
                         env=env, cwd=tmp_path, check=True, capture_output=True, text=True).stdout
    assert "ζ=1.414 (overdamped)" in out
    import json
    metrics = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    assert metrics["overshoot"] == 0.0


def test_pitch_sim_is_on_path_from_the_install_bin(install, tmp_path):
    """colcon puts install/pitch_sim/bin on PATH when the workspace is sourced: pitch-sim there runs
    the console script of lib/pitch_sim (README, "On a ROS 2 Jazzy machine")."""
    launcher = install / "pitch_sim" / "bin" / "pitch-sim"
    assert os.access(launcher, os.X_OK)
    hook = install / "pitch_sim" / "share" / "pitch_sim" / "hook" / "path.dsv"
    assert "prepend-non-duplicate;PATH;bin" in hook.read_text()
    out = subprocess.run([str(launcher), "simulate", "step_c4", "--no-plots", "--out", str(tmp_path)],
                         env=_index_env(install), cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0 and "ζ=1.414 (overdamped)" in out.stdout, out.stdout + out.stderr


def test_every_third_party_import_is_a_declared_dependency():
    """What ``pip install`` of the package brings is what pitch_sim imports: every import of a
    non-ROS, non-stdlib package anywhere in pitch_sim is a distribution in setup.py's
    install_requires (a pip user on a machine without ROS has nothing else), and no ROS package
    is (ROS comes from the ROS install, or requirements-ros.txt)."""
    import ast
    import importlib.metadata
    import re

    from test_architecture import ROS_PACKAGES

    setup = ast.parse((REPO / "setup.py").read_text())
    call = next(node for node in ast.walk(setup) if isinstance(node, ast.Call)
                and any(k.arg == "install_requires" for k in node.keywords))
    requires = ast.literal_eval(next(k.value for k in call.keywords if k.arg == "install_requires"))
    declared = {re.split(r"[<>=!\[; ]", r)[0].lower().replace("_", "-") for r in requires}
    imported = set()
    for path in (REPO / "pitch_sim").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    third_party = imported - set(sys.stdlib_module_names) - {"pitch_sim"}
    ros = {m for m in third_party if m in ROS_PACKAGES or m.endswith(("_msgs", "_srvs"))}
    distributions = importlib.metadata.packages_distributions()
    missing = {m: distributions.get(m) for m in third_party - ros
               if not {d.lower().replace("_", "-") for d in distributions.get(m, [m])} & declared}
    assert not missing, f"imported but not in install_requires: {missing}"
    assert not {d for m in ros for d in distributions.get(m, [])} & declared
