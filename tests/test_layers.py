"""The import layers of DESIGN.md, read from the tree: no package imports one above it, no cycle between top-level
packages, and zenoh / mujoco / pymavlink only in their owners (as trio checks its public surface in a test)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# who may import whom (DESIGN.md "Layers"); agent/ reaches the world only over the wire, never by importing sim/
ALLOWED = {
    "control": set(),
    "perception": {"control"},
    "transport": {"control"},
    "sim": {"control", "transport"},
    "agent": {"control", "perception", "transport"},
    "deploy": {"control", "perception", "transport", "sim", "agent"},
}
# a library and the files that alone may import it (paths relative to the root, folders end with "/")
OWNERS = {
    "zenoh": ("transport/",),
    "mujoco": ("sim/",),
    "pymavlink": ("agent/links/mavlink.py", "agent/links/mavlink_commands.py", "agent/links/mavlink_streams.py",
                  "agent/links/mavlink_input.py",
                  "sim/mavlink_endpoint.py", "sim/mavlink_telemetry.py"),
    # OpenCV: perception, the links that see (the world's frames, the robot's own cameras) and what calibrates,
    # renders datasets, compresses the log's camera images or benches perception
    "cv2": ("perception/", "agent/links/vision.py", "agent/links/camera.py", "agent/links/camera_source.py",
            "agent/links/camera_calibration.py", "deploy/calibration.py", "deploy/dataset.py",
            "deploy/foxglove_scene.py", "deploy/bench/perception.py", "deploy/bench/camera_link.py"),
    # the [view] extra: a plain install runs everything else without it
    "rerun": ("deploy/live_view.py", "deploy/carry_live_view.py"),
    "rerun_bindings": ("deploy/live_view.py", "deploy/carry_live_view.py"),
}
CONTROL_NEVER = {"asyncio", "zenoh", "mujoco", "cv2", "pymavlink"}  # control/ is pure maths


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, top-level module) of every import in a file, module level or inside functions."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name.split(".")[0]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module.split(".")[0]))
    return found


def layer_problems(root: Path, allowed=ALLOWED, owners=OWNERS) -> list[str]:
    """Every import that breaks the layers, the owners or control/'s purity, and every cycle between packages."""
    problems, graph = [], {package: set() for package in allowed}
    for package in allowed:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            for line, module in imports_of(path):
                where = f"{rel}:{line} imports {module}"
                if module in allowed and module != package:
                    graph[package].add(module)
                    if module not in allowed[package]:
                        problems.append(f"{where}: {package}/ may import only {sorted(allowed[package])}")
                if module in owners and not any(rel == o or (o.endswith("/") and rel.startswith(o))
                                                for o in owners[module]):
                    problems.append(f"{where}: only {', '.join(owners[module])} may import {module}")
                if package == "control" and module in CONTROL_NEVER:
                    problems.append(f"{where}: control/ is pure maths")
    problems += [f"cycle between packages: {' -> '.join(c)}" for c in _cycles(graph)]
    return problems


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    cycles, done = [], set()

    def visit(node: str, path: list[str]) -> None:
        if node in path:
            cycles.append(path[path.index(node):] + [node])
            return
        if node in done:
            return
        for nxt in sorted(graph.get(node, ())):
            visit(nxt, path + [node])
        done.add(node)

    for start in sorted(graph):
        visit(start, [])
    return cycles


def test_the_tree_keeps_its_layers():
    assert layer_problems(ROOT) == []


def test_sim_knows_nothing_of_agents_or_perception_and_deploy_no_mavlink():
    """The issue's own greps, as imports: the world process and the CLI stay what they are."""
    for package, banned in (("sim", {"agent", "perception"}), ("deploy", {"pymavlink"})):
        for path in (ROOT / package).rglob("*.py"):
            assert not banned & {m for _, m in imports_of(path)}, path


def test_the_check_finds_an_upward_import_a_cycle_and_a_misplaced_library(tmp_path):
    """Control experiment: a tree that breaks each rule is reported, rule by rule."""
    files = {
        "control/law.py": "import numpy\nimport asyncio\n",
        "sim/world.py": "def f():\n    from agent.loop import tick\n",  # upward, inside a function
        "agent/loop.py": "from sim.world import f\nimport zenoh\n",  # agent <-> sim: a cycle; zenoh outside transport
        "transport/bus.py": "import zenoh\n",
        "perception/see.py": "from control.law import x\n",
        "deploy/cli.py": "import pymavlink\n",
        "deploy/plots.py": "def f():\n    import rerun.blueprint\n",
        "deploy/live_view.py": "import rerun\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    problems = layer_problems(tmp_path)
    assert any(p.startswith("control/law.py:2 imports asyncio") for p in problems)
    assert any(p.startswith("sim/world.py:2 imports agent") for p in problems)
    assert any(p.startswith("agent/loop.py:1 imports sim") for p in problems)
    assert any(p.startswith("agent/loop.py:2 imports zenoh") for p in problems)
    assert any(p.startswith("deploy/cli.py:1 imports pymavlink") for p in problems)
    assert any(p.startswith("deploy/plots.py:2 imports rerun") for p in problems)
    assert any(p.startswith("cycle between packages: agent -> sim -> agent") for p in problems)
    assert not any(p.startswith(("transport/bus.py", "perception/see.py", "deploy/live_view.py")) for p in problems)
    assert len(problems) == 7, problems


def test_opencv_stays_in_perception_and_the_links_that_see(tmp_path):
    """Control experiment for the cv2 owners: the camera link may import it, the agent's loop and the world may not."""
    files = {"agent/links/camera.py": "import cv2\n", "agent/agent.py": "import cv2\n",
             "sim/world.py": "def f():\n    import cv2\n", "perception/see.py": "import cv2\n"}
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    problems = layer_problems(tmp_path)
    assert sorted(p.split(" imports")[0] for p in problems) == ["agent/agent.py:1", "sim/world.py:2"], problems


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_each_package_says_what_it_is_for_and_what_it_may_import(package):
    """DESIGN.md: a folder's __init__.py says in one docstring what the package is for and what it may import."""
    doc = ast.get_docstring(ast.parse((ROOT / package / "__init__.py").read_text())) or ""
    assert doc and "import" in doc.lower(), package
