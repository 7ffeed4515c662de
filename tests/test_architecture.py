"""The direction of imports (docs/architecture.md): no module of a lower layer imports a higher one.

Every module of both packages is parsed with ``ast`` (imports inside functions included) and must belong to
a layer; a new module that is not placed fails the test. Power: an upward import anywhere, even a lazy one in
a function body, names the importing module, the line and the imported module.

A layer key (a module's own layer, or one named in its allowed list) allows that layer and the layers nested
in it that sit below it, i.e. are listed before it; a nested layer listed after its parent is above it and
must be named: the ROS-free bench ``gyro_uq.characterize`` may not import its DDS part
``gyro_uq.characterize.live``, although the name lies under its own prefix. A prefix that is no layer key
(``gyro_sim``) allows every layer under it.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "ros_ws" / "src"
PACKAGES = (ROOT / "gyro_sim" / "gyro_sim", ROOT / "gyro_uq" / "gyro_uq")

# Layers, lowest first: module prefix -> the first-party prefixes it may import (besides itself).
# A leading "=" means that module only (a package __init__), not its sub-modules. Third-party imports are
# checked only for the numerical core (numpy/scipy/numba, numba's llvmlite, threadpoolctl, the standard library).
LAYERS: dict[str, tuple[str, ...]] = {
    "gyro_sim.core": (),
    "gyro_sim.naming": (),
    "gyro_sim.device": ("gyro_sim.core",),
    "gyro_sim.noise_model": ("gyro_sim.core",),
    "gyro_sim.rate_input": ("gyro_sim.core", "gyro_sim.naming"),
    "gyro_sim.realtime": ("gyro_sim.core", "gyro_sim.naming"),
    "gyro_sim.messages": ("gyro_sim.core", "gyro_sim.naming"),
    "gyro_sim.node_parameters": ("gyro_sim.core", "gyro_sim.naming", "gyro_sim.device"),
    "gyro_sim.emulator": (
        "gyro_sim.core",
        "gyro_sim.naming",
        "gyro_sim.device",
        "gyro_sim.noise_model",
        "gyro_sim.rate_input",
        "gyro_sim.realtime",
        "gyro_sim.messages",
        "gyro_sim.node_parameters",
    ),
    "gyro_sim.shutdown": (),
    "gyro_sim.param_cli": ("gyro_sim",),
    "gyro_sim.node": ("gyro_sim",),
    "gyro_sim.__main__": ("gyro_sim",),
    "=gyro_sim": (),  # the package __init__ (only __version__)
    "gyro_uq.stats.axes": (),  # the lowest piece of the engine: which axes, which channels (imports nothing)
    "gyro_uq.stats": (),
    "gyro_uq.parallel": ("gyro_sim.core",),  # instance ranges on Dask: a peer of stats, used by study
    "gyro_uq.bag": ("gyro_sim.naming", "gyro_sim.shutdown", "=gyro_uq"),
    "gyro_uq.online": ("gyro_sim.naming", "gyro_sim.shutdown", "gyro_uq.stats", "gyro_uq.bag", "=gyro_uq"),
    "gyro_uq.analysis": ("gyro_sim", "gyro_uq.stats", "gyro_uq.bag"),
    # Nested layers below the bench (listed before it), the bench, then its live part (rclpy, DDS) above the
    # ROS-free procedures (listed after it: the procedures cannot import it), and the command above both.
    "gyro_uq.characterize.settings": (),  # plain record lengths: imports nothing of ours
    "gyro_uq.characterize.row_fits": (),  # per-device least squares: numpy only
    "gyro_uq.characterize": ("gyro_sim", "gyro_uq.stats", "gyro_uq.bag", "gyro_uq.parallel"),  # ranges: on Dask
    "gyro_uq.characterize.live": ("gyro_sim", "gyro_uq.bag", "gyro_uq.characterize"),
    "gyro_uq.characterize.cli": (
        "gyro_sim",
        "gyro_uq.parallel",
        "gyro_uq.characterize",
        "gyro_uq.characterize.live",
    ),
    "gyro_uq.characterize.__main__": ("gyro_uq.characterize.cli",),
    "gyro_uq.study": ("gyro_sim.core", "gyro_sim.device", "gyro_sim.naming", "gyro_uq.stats", "gyro_uq.parallel"),
    "gyro_uq.merge_checks": ("gyro_uq.stats",),
    "gyro_uq.merge": ("gyro_uq.stats", "gyro_uq.merge_checks"),
    "gyro_uq.demo_shards": ("gyro_sim", "gyro_uq"),
    "gyro_uq.demo": ("gyro_sim", "gyro_uq"),
    "gyro_uq.__main__": ("gyro_uq.online",),
    "=gyro_uq": (),  # the package __init__ (only __version__)
}
CORE_THIRD_PARTY = ("numpy", "scipy", "numba", "llvmlite", "threadpoolctl")
# Layers that must run without ROS (no rclpy, no message packages), lazily or not: the bench's procedures are
# shared by the offline bench and the live one, whose DDS part is gyro_uq.characterize.live.
ROS_FREE = ("gyro_uq.characterize",)


def _is_ros(name: str) -> bool:
    top = name.split(".")[0]
    return top in ("rclpy", "rosidl_runtime_py", "rosgraph_msgs") or top.endswith(("_msgs", "_interfaces"))


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in package.rglob("*.py"):
            parts = list(path.relative_to(package.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _within(name: str, prefix: str) -> bool:
    if prefix.startswith("="):
        return name == prefix[1:]
    return name == prefix or name.startswith(prefix + ".")


def _layer(module: str) -> str | None:
    best = None
    for prefix in LAYERS:
        if _within(module, prefix) and (best is None or len(prefix) > len(best)):
            best = prefix
    return best


_ORDER = {key: index for index, key in enumerate(LAYERS)}


def _allows(layer: str, name: str) -> bool:
    """Whether a module of ``layer`` may import ``name`` (module docstring: nested layers by their order)."""
    target = _layer(name)
    for prefix in (layer, *LAYERS[layer]):
        if not _within(name, prefix):
            continue
        if prefix not in LAYERS or target == prefix or (target is not None and _ORDER[target] < _ORDER[prefix]):
            return True
    return False


def _imports(module: str, path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    result = []
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            result += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            result.append((node.lineno, name))
            # `from gyro_uq import plots` imports the sub-module gyro_uq.plots.
            subs = [f"{name}.{alias.name}" for alias in node.names]
            result += [(node.lineno, sub) for sub in subs if sub in MODULES]
    return result


MODULES = _modules()


def test_every_module_is_placed_in_a_layer() -> None:
    unplaced = sorted(m for m in MODULES if _layer(m) is None)
    assert not unplaced, f"modules not assigned to a layer in tests/test_architecture.py LAYERS: {unplaced}"


def test_no_module_imports_a_higher_layer() -> None:
    violations = []
    for module, path in sorted(MODULES.items()):
        layer = _layer(module)
        assert layer is not None
        for line, name in _imports(module, path):
            if not (name.startswith("gyro_sim") or name.startswith("gyro_uq")):
                if layer in ROS_FREE and _is_ros(name):
                    violations.append(f"{path.name}:{line} {module} imports {name} ({layer} is ROS-free)")
                if layer == "gyro_sim.core" and name.split(".")[0] not in CORE_THIRD_PARTY:
                    top = name.split(".")[0]
                    if top not in sys.stdlib_module_names and top != "__future__":
                        violations.append(f"{path.name}:{line} {module} imports {name} (core: numpy/scipy/numba only)")
                continue
            if not _allows(layer, name):
                violations.append(f"{path.relative_to(ROOT)}:{line} {module} ({layer}) imports {name}")
    assert not violations, "upward or sideways imports:\n" + "\n".join(violations)


def test_the_checker_sees_a_lazy_upward_import(tmp_path: Path) -> None:
    path = tmp_path / "probe.py"
    path.write_text("def f():\n    from gyro_uq.online.node import main\n    import gyro_sim.core.simulator\n")
    names = [name for _, name in _imports("gyro_uq.stats.probe", path)]
    assert "gyro_uq.online.node" in names and "gyro_sim.core.simulator" in names
    layer = _layer("gyro_uq.stats.probe")
    assert layer == "gyro_uq.stats"
    assert not any(_within("gyro_uq.online.node", p) for p in (layer, *LAYERS[layer]))
    assert _layer("gyro_uq.newthing") is None  # an unplaced module is reported, not silently allowed
    assert _within("gyro_uq", "=gyro_uq") and not _within("gyro_uq.online.node", "=gyro_uq")
    # A nested layer is not allowed by its parent's prefix: the procedures cannot import the DDS bench.
    assert not _allows("gyro_uq.characterize", "gyro_uq.characterize.live")
    assert not _allows("gyro_uq.characterize.live", "gyro_uq.characterize.cli")
    assert _allows("gyro_uq.characterize.live", "gyro_uq.characterize.device_under_test")
    assert _allows("gyro_uq.characterize.cli", "gyro_uq.characterize.live")
    assert _allows("gyro_uq.characterize", "gyro_uq.characterize.row_fits")  # nested and below: listed before
    assert _is_ros("rclpy.node") and _is_ros("sensor_msgs.msg") and _is_ros("rcl_interfaces.srv")
    assert not _is_ros("numpy") and "gyro_uq.characterize" in ROS_FREE
