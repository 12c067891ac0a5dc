"""The import layers of DESIGN.md, read from the tree: no package imports one above it, no cycle between top-level
packages nor between two modules of one, zenoh / mujoco / pymavlink only in their owners (as trio checks its public
surface in a test), and deploy/ in rooms: a short root, no folder holding most of the code."""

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
                  "agent/links/mavlink_input.py", "agent/links/mavlink_signing.py",
                  "sim/mavlink_endpoint.py", "sim/mavlink_telemetry.py", "sim/mavlink_signing.py"),
    # OpenCV: perception, the links that see (the world's frames, the robot's own cameras) and what calibrates,
    # renders datasets, compresses the log's camera images or benches perception
    "cv2": ("perception/", "agent/links/vision.py", "agent/links/camera.py", "agent/links/camera_source.py",
            "agent/links/ros_camera.py",
            "agent/links/camera_calibration.py", "deploy/calibration.py", "deploy/dataset.py",
            "deploy/view/foxglove_scene.py", "deploy/bench/perception.py", "deploy/bench/camera_link.py"),
    # ROS 1 (Debian's): the ROS link on the robot's side, the world's ROS robots; the tests and deploy's master start
    # use Debian's programs (rosmaster, rostopic, rosbag), not the modules
    "rospy": ("agent/links/ros.py", "agent/links/ros_node.py", "agent/links/ros_camera.py", "sim/ros_robots.py"),
    "rosbag": (), "rostopic": (), "rosgraph": (), "rosmaster": (),
    "geometry_msgs": ("agent/links/ros.py", "sim/ros_robots.py"),
    "nav_msgs": ("agent/links/ros.py", "sim/ros_robots.py"),
    "sensor_msgs": ("agent/links/ros_camera.py", "sim/ros_robots.py"),
    # the [view] extra: a plain install runs everything else without it
    "rerun": ("deploy/view/live_view.py", "deploy/view/carry_live_view.py"),
    "rerun_bindings": ("deploy/view/live_view.py", "deploy/view/carry_live_view.py"),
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
        "deploy/metrics/plots.py": "def f():\n    import rerun.blueprint\n",
        "deploy/view/live_view.py": "import rerun\n",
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
    assert any(p.startswith("deploy/metrics/plots.py:2 imports rerun") for p in problems)
    assert any(p.startswith("cycle between packages: agent -> sim -> agent") for p in problems)
    assert not any(p.startswith(("transport/bus.py", "perception/see.py", "deploy/view/live_view.py")) for p in problems)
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


def module_name(root: Path, path: Path) -> str:
    """`deploy/run/plan.py` -> `deploy.run.plan`; a package's `__init__.py` is the package."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_imports(root: Path, packages=tuple(ALLOWED)) -> dict[str, set[str]]:
    """Every module of the packages -> the modules of the tree it imports (at module level or inside a function;
    `from a.b import c` is a.b.c when that is a module, else a.b; relative imports resolved)."""
    modules = {module_name(root, path): path for package in packages for path in (root / package).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        found = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                candidates = [[alias.name] for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
                candidates = [[f"{base}.{alias.name}", base] for alias in node.names]
            else:
                continue
            for options in candidates:
                hit = next((m for m in options if m in modules and m != name), None)
                if hit:
                    found.add(hit)
        graph[name] = found
    return graph


def module_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each set of modules that import each other in a circle (a strongly connected component of two or more)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(node: str) -> None:  # Tarjan's algorithm
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for start in sorted(graph):
        if start not in index:
            visit(start)
    return cycles


def test_no_modules_import_each_other_in_a_circle():
    assert module_cycles(module_imports(ROOT)) == []


def test_the_circle_check_sees_a_circle_through_a_function_level_import(tmp_path):
    """Control experiment: deploy/bench's old circle (perception imports camera_link inside a function, camera_link
    imports perception at the top) and a relative-import circle are found; a one-way import is not."""
    files = {
        "deploy/__init__.py": "",
        "deploy/bench/__init__.py": "from deploy.bench.dispatch import run\n",
        "deploy/bench/dispatch.py": "def run():\n    pass\n",
        "deploy/bench/perception.py": "def run():\n    from deploy.bench.camera_link import bench\n",
        "deploy/bench/camera_link.py": "from deploy.bench.perception import SceneParams\n",
        "deploy/run/__init__.py": "",
        "deploy/run/plan.py": "from . import supervisor\n",
        "deploy/run/supervisor.py": "from .plan import make_plan\nfrom deploy.bench import run\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    cycles = module_cycles(module_imports(tmp_path, packages=("deploy",)))
    assert sorted(cycles) == [["deploy.bench.camera_link", "deploy.bench.perception"],
                              ["deploy.run.plan", "deploy.run.supervisor"]], cycles


MAX_DEPLOY_ROOT_MODULES = 10  # issue 29: deploy/ keeps its entry points; everything else lives in a room
MAX_FOLDER_SHARE = 0.30  # no folder's own modules hold more than this share of the non-test lines


def folder_shares(root: Path, packages=tuple(ALLOWED)) -> dict[str, float]:
    """Each folder of the packages -> the share of all their lines held by its own modules (subfolders apart)."""
    lines: dict[str, int] = {}
    for package in packages:
        for path in (root / package).rglob("*.py"):
            folder = path.parent.relative_to(root).as_posix()
            lines[folder] = lines.get(folder, 0) + len(path.read_text().splitlines())
    total = sum(lines.values())
    return {folder: count / total for folder, count in lines.items()}


def test_deploy_is_in_rooms_a_short_root_and_no_folder_holds_most_of_the_code():
    root_modules = sorted(p.name for p in (ROOT / "deploy").glob("*.py"))
    assert len(root_modules) <= MAX_DEPLOY_ROOT_MODULES, root_modules
    shares = folder_shares(ROOT)
    assert max(shares.values()) <= MAX_FOLDER_SHARE, sorted(shares.items(), key=lambda kv: -kv[1])[:3]


def test_the_room_check_sees_a_folder_that_holds_most_of_the_code(tmp_path):
    """Control experiment: a tree whose deploy/ holds 3 of 4 lines fails the share."""
    for name, text in {"deploy/cli.py": "a\nb\nc\n", "control/law.py": "x\n"}.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    shares = folder_shares(tmp_path, packages=("deploy", "control"))
    assert shares == {"deploy": 0.75, "control": 0.25}
