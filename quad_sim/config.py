"""Loading ROS 2 parameter files and checking them against a schema.

Every YAML file under ``config/`` is in ROS parameter format
(``<node or /**>: {ros__parameters: {...}}``) so the nodes can take it with
``--ros-args --params-file``; the offline tools read the same files through
this module. The schema (:class:`Param`) is shared with the nodes, which turn
it into parameter descriptors.
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message says where and why."""


@dataclass(frozen=True)
class Param:
    """One parameter: name (dotted), type, default, range and a description.

    ``kind`` is one of ``float``, ``int``, ``bool``, ``str``, ``float[]``,
    ``int[]``, ``str[]``. ``length`` fixes an array's length; ``choices`` lists the
    allowed strings; ``low``/``high`` bound numbers (and array elements).
    A default of ``None`` means the parameter is required.
    """

    name: str
    kind: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    length: int | None = None
    choices: tuple[str, ...] | None = None
    low_open: bool = False

    def expected(self) -> str:
        """Human-readable statement of what a valid value looks like."""
        base = {"float": "a number", "int": "an integer", "bool": "true or false",
                "str": "a string", "str[]": "a list of non-empty strings", "float[]": "a list of numbers",
                "int[]": "a list of integers"}[self.kind]
        if self.length is not None:
            base += f" of length {self.length}"
        if self.choices:
            base = ("a list of, each, " if self.kind == "str[]" else "") + "one of " + ", ".join(self.choices)
        lo = "" if self.low is None else (f"> {self.low:g}" if self.low_open else f">= {self.low:g}")
        hi = "" if self.high is None else f"<= {self.high:g}"
        rng = " and ".join(x for x in (lo, hi) if x)
        if rng:
            base += (" with each element " if self.kind.endswith("[]") else " ") + rng
        return base

    def check(self, value: Any) -> Any:
        """Return ``value`` coerced to the parameter's type, or raise ConfigError."""
        def bad() -> ConfigError:
            return ConfigError(f"parameter '{self.name}': expected {self.expected()}, got {value!r}")

        if self.kind == "bool":
            if not isinstance(value, bool):
                raise bad()
            return value
        if self.kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise bad()
            return value
        if self.kind == "str[]":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value) or (
                    self.length is not None and len(value) != self.length) or (
                    self.choices and any(v not in self.choices for v in value)):
                raise bad()
            return list(value)
        if self.kind in ("float", "int"):
            items, scalar = [value], True
        else:
            if not isinstance(value, (list, tuple)):
                raise bad()
            items, scalar = list(value), False
            if self.length is not None and len(items) != self.length:
                raise bad()
        out = []
        for v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise bad()
            if self.kind.startswith("int") and not float(v).is_integer():
                raise bad()
            if not math.isfinite(v):
                raise bad()
            if self.low is not None and (v < self.low or (self.low_open and v <= self.low)):
                raise bad()
            if self.high is not None and v > self.high:
                raise bad()
            out.append(int(v) if self.kind.startswith("int") else float(v))
        return out[0] if scalar else out


def _flatten(tree: Mapping, prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def _key_lines(node: yaml.Node, prefix: str = "") -> dict[str, int]:
    """Map dotted key -> 1-based line of every mapping key in a composed YAML tree."""
    lines: dict[str, int] = {}
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            name = f"{prefix}{key_node.value}"
            lines[name] = key_node.start_mark.line + 1
            lines.update(_key_lines(value_node, name + "."))
    return lines


@dataclass
class ParamFile:
    """The parameters one node takes from a ROS parameter file."""

    path: Path
    values: dict[str, Any]
    lines: dict[str, int]

    def where(self, name: str) -> str:
        line = self.lines.get(name)
        return f"{self.path}:{line}" if line else str(self.path)


def read_text(path: str | Path, expected: str = "a text file") -> str:
    """The file's text (UTF-8); a file that cannot be read, or is not UTF-8 text, is a ConfigError naming the
    file, where it stops being text and what was ``expected``."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset "
                          f"{exc.start}): expected {expected}") from None


def check_yaml(path: str | Path) -> None:
    """Raise ConfigError with the path and line when a file is not readable, well-formed YAML."""
    path = Path(path)
    try:
        yaml.compose(read_text(path, "a YAML file"))
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}{line}: malformed YAML: {exc.problem or exc.context}") from None


_READERS: list[list[Path]] = []


@contextmanager
def files_read():
    """The parameter files read inside the ``with`` block, in order (each once): what a tool's summary names."""
    files: list[Path] = []
    _READERS.append(files)
    try:
        yield files
    finally:
        _READERS.remove(files)


def stale_in_checkout(files: Iterable[Path], share: Path | None = None, cwd: Path | None = None) -> list[str]:
    """The config files read from an installed copy whose counterpart in the checkout around ``cwd`` differs.

    An installed ``quad-smc`` reads the config it was installed with: an edit in the checkout
    reaches it only through a reinstall (``make install``). Each entry says both paths.
    """
    share = (share or package_share()).resolve()
    root = next((d for d in [(cwd or Path.cwd()).resolve(), *(cwd or Path.cwd()).resolve().parents]
                 if (d / "config" / "vehicles").is_dir() and (d / "package.xml").is_file()), None)
    if root is None or root == share or "<name>quad_smc</name>" not in (root / "package.xml").read_text():
        return []
    out = []
    for f in files:
        try:
            rel = f.resolve().relative_to(share / "config")
        except ValueError:
            continue
        mine = root / "config" / rel
        if mine.is_file() and mine.read_bytes() != f.read_bytes():
            out.append(f"read {f}, but {mine} differs (make install to use the checkout's)")
    return out


def note_read(path: str | Path) -> None:
    """Count ``path`` among the files read (:func:`files_read`): a reader of a file that is not a parameter
    file says so itself."""
    for files in _READERS:
        if Path(path).resolve() not in files:
            files.append(Path(path).resolve())


def read_param_file(path: str | Path, node_names: Iterable[str] = ()) -> ParamFile:
    """Read the ``ros__parameters`` that apply to a node from a parameter file.

    Sections for ``/**`` apply to every node; sections named after one of
    ``node_names`` (with or without a leading slash or namespace) are merged
    over them, later ones winning, as ``--params-file`` does.
    """
    path = Path(path)
    note_read(path)
    text = read_text(path, "a ROS parameter file (YAML)")
    try:
        tree = yaml.compose(text)
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}{line}: malformed YAML: {exc.problem or exc.context}") from None
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{path}: expected a ROS parameter file "
                          "('<node name or /**>: {{ros__parameters: ...}}'), got no mapping")
    wanted = {"/**"} | {n.strip("/").split("/")[-1] for n in node_names}
    values: dict[str, Any] = {}
    lines: dict[str, int] = {}
    all_lines = _key_lines(tree)
    found = False
    for section, body in data.items():
        short = section if section == "/**" else str(section).strip("/").split("/")[-1]
        if short not in wanted:
            continue
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ConfigError(f"{path}:{all_lines.get(str(section), '?')}: section '{section}' "
                              "has no 'ros__parameters' mapping")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ConfigError(f"{path}: section '{section}': 'ros__parameters' must be a mapping")
        found = True
        prefix = f"{section}.ros__parameters."
        for name, value in _flatten(params).items():
            values[name] = value
            lines[name] = all_lines.get(prefix + name, 0)
    if not found:
        raise ConfigError(f"{path}: no section for {sorted(wanted)} with 'ros__parameters'")
    return ParamFile(path, values, lines)


def validate(schema: Iterable[Param], values: Mapping[str, Any], where=lambda name: "",
             prefix: str = "", allow_unknown: bool = False) -> dict[str, Any]:
    """Check ``values`` against ``schema``; return every parameter, defaults filled.

    ``prefix`` selects a group of keys (e.g. ``vehicle.``). Unknown keys are an
    error (a typo would otherwise be silently ignored) unless ``allow_unknown``.
    """
    schema = list(schema)
    known = {prefix + p.name for p in schema}
    out: dict[str, Any] = {}
    for p in schema:
        key = prefix + p.name
        loc = where(key)
        loc = f"{loc}: " if loc else ""
        if key not in values:
            if p.default is None:
                raise ConfigError(f"{loc}missing parameter '{key}': expected {p.expected()}")
            out[p.name] = p.default
            continue
        try:
            out[p.name] = p.check(values[key])
        except ConfigError as exc:
            raise ConfigError(f"{loc}{str(exc).replace(repr(p.name), repr(key), 1)}") from None
    if not allow_unknown:
        for key in values:
            if key.startswith(prefix) and key not in known:
                loc = where(key)
                raise ConfigError(f"{loc + ': ' if loc else ''}unknown parameter '{key}' "
                                  f"(known: {', '.join(sorted(known))})")
    return out


def package_share() -> Path:
    """The folder holding ``config/``: the source tree, a colcon install or the venv."""
    here = Path(__file__).resolve().parents[1]
    if (here / "config" / "vehicles").is_dir() and (here / "package.xml").is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("quad_smc"))
    except Exception:  # noqa: BLE001 - ament index absent or package not registered
        pass
    import sys
    return Path(sys.prefix) / "share" / "quad_smc"


def config_path(kind: str, name_or_path: str) -> Path:
    """Resolve a shipped config by short name (``large``) or return a given path."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        return candidate
    shipped = package_share() / "config" / kind / f"{name_or_path}.yaml"
    if not shipped.exists():
        choices = sorted(p.stem for p in (package_share() / "config" / kind).glob("*.yaml"))
        raise ConfigError(f"no {kind[:-1]} named '{name_or_path}' (shipped: {', '.join(choices)}; "
                          "or give a path to a .yaml file)")
    return shipped
