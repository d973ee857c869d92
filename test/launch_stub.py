"""Run a launch file's generate_launch_description() without ROS 2's launch (not on PyPI): the actions it
builds are recorded as their keyword arguments."""
import importlib.util
import sys
import types
from pathlib import Path


class _Action:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


def load(path: Path):
    """The launch file as a module, importing stand-ins for launch and launch_ros."""
    stubs = {"launch": types.ModuleType("launch"), "launch.actions": types.ModuleType("launch.actions"),
             "launch.substitutions": types.ModuleType("launch.substitutions"),
             "launch_ros": types.ModuleType("launch_ros"), "launch_ros.actions": types.ModuleType("launch_ros.actions")}
    stubs["launch"].LaunchDescription = list
    stubs["launch.actions"].DeclareLaunchArgument = type("DeclareLaunchArgument", (_Action,), {})
    stubs["launch.actions"].OpaqueFunction = type("OpaqueFunction", (_Action,), {})
    stubs["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    stubs["launch_ros.actions"].Node = type("Node", (_Action,), {})
    saved = {name: sys.modules.get(name) for name in stubs}
    sys.modules.update(stubs)
    try:
        spec = importlib.util.spec_from_file_location("flight_launch", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        for name, old in saved.items():
            if old is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old
    return module


def nodes(path: Path, **arguments) -> list[dict]:
    """The Node actions the launch file makes for ``arguments`` (the others at their defaults)."""
    description = load(path).generate_launch_description()
    defaults = {a.kwargs.get("name", a.args[0] if a.args else None): a.kwargs["default_value"]
                for a in description if type(a).__name__ == "DeclareLaunchArgument"}
    unknown = set(arguments) - set(defaults)
    if unknown:
        raise KeyError(f"the launch file declares no argument {sorted(unknown)}")
    context = {**defaults, **{k: str(v) for k, v in arguments.items()}}
    opaque = [a for a in description if type(a).__name__ == "OpaqueFunction"]
    return [action.kwargs for fn in opaque for action in fn.kwargs["function"](context)]
