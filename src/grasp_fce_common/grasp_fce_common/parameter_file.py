"""The one reader of ROS parameter files (`/node_name: ros__parameters: {...}`), without rclpy.

Nodes read their files through rcl; offline tools, benchmarks and the loaders
of shared blocks (camera, gripper, world) read the same files here, so the
rule of which section applies is written once and matches rcl's:

* A section applies to a node when its key matches the node's fully qualified
  name (`/namespace/node_name`): `/**` matches every node, `**` any number of
  namespace tokens (`/**/evaluator_node` in any namespace), `*` exactly one
  token; a key without a leading `/` is read as absolute, as rcl does.
* Matching sections apply in file order, a later one overriding an earlier one
  key by key; several files apply in the order given, later files winning.
* A bare mapping (no `ros__parameters` section at all, e.g. `camera: {...}` or
  a model file with `model:` at the top) is accepted where the caller allows
  it, as the node's own parameters.

Text from outside is bounded: files over MAX_FILE_BYTES, nesting deeper than
MAX_DEPTH, and YAML anchors or aliases (a few lines of aliases expand to
gigabytes, a recursive alias never ends) are refused with the file and line.
"""

from __future__ import annotations

import fnmatch
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

MAX_FILE_BYTES = 4 * 1024 * 1024
MAX_DEPTH = 32


class ParameterFileError(ValueError):
    """A parameter file that cannot be used; the message names the file and what is wrong."""


def parse_yaml_text(text: str, where: str = "<text>", max_depth: int = MAX_DEPTH) -> Any:
    """safe_load with anchors/aliases refused and nesting bounded (ParameterFileError names the line)."""
    if len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
        raise ParameterFileError(f"{where}: larger than {MAX_FILE_BYTES} bytes; not a parameter file")
    depth = 0
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            line = event.start_mark.line + 1 if event.start_mark is not None else 0
            if isinstance(event, yaml.AliasEvent):
                raise ParameterFileError(f"{where}: line {line}: YAML alias *{event.anchor} refused "
                                         "(anchors and aliases are not allowed in parameter files)")
            if getattr(event, "anchor", None):
                raise ParameterFileError(f"{where}: line {line}: YAML anchor &{event.anchor} refused "
                                         "(anchors and aliases are not allowed in parameter files)")
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > max_depth:
                    raise ParameterFileError(f"{where}: line {line}: nested deeper than {max_depth} levels")
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or type(error).__name__
        raise ParameterFileError(f"{where}: not valid YAML{at}: {problem}") from None


def load_yaml(path: str | os.PathLike[str]) -> Any:
    """Read and parse one YAML file within the bounds above; ParameterFileError on any problem."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ParameterFileError(f"{path}: {size} bytes, larger than {MAX_FILE_BYTES}; not a parameter file")
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ParameterFileError(f"{path}: cannot read: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise ParameterFileError(f"{path}: not UTF-8 text (byte {error.start})") from None
    return parse_yaml_text(text, str(path))


def flatten(tree: Mapping[str, Any], prefix: str = "", _depth: int = 0) -> dict[str, Any]:
    """{'a': {'b': 1}} -> {'a.b': 1}: nested keys as ROS parameter names, in document order.

    Depth is bounded, so a self-referencing mapping ends with ParameterFileError, not RecursionError.
    """
    if _depth > MAX_DEPTH:
        raise ParameterFileError(f"parameters nested deeper than {MAX_DEPTH} levels under {prefix!r}")
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + ".", _depth + 1))
        else:
            out[name] = value
    return out


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """{'a.b': 1} -> {'a': {'b': 1}}: the inverse of flatten."""
    out: dict[str, Any] = {}
    for name, value in flat.items():
        parts = name.split(".")
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def fully_qualified_name(node_name: str, namespace: str = "/") -> str:
    """'/line2' + 'evaluator_node' -> '/line2/evaluator_node'."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{node_name.strip('/')}"


def section_matches(key: str, fqn: str) -> bool:
    """Does the section `key` of a parameter file apply to the node `fqn`? (rcl's wildcard rules)."""
    pattern = [t for t in ("/" + key.lstrip("/")).split("/") if t]
    name = [t for t in fqn.split("/") if t]
    return _match_tokens(pattern, name)


def _match_tokens(pattern: list[str], name: list[str]) -> bool:
    if not pattern:
        return not name
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match_tokens(rest, name[i:]) for i in range(len(name) + 1))
    if not name:
        return False
    return fnmatch.fnmatchcase(name[0], head) and _match_tokens(rest, name[1:])


@dataclass
class NodeParameters:
    """The parameters one node gets from one or more files, and which sections gave them."""

    values: dict[str, Any] = field(default_factory=dict)
    sections: list[str] = field(default_factory=list)   # 'file: key' of every applied section
    own_sections: list[str] = field(default_factory=list)  # those naming the node (not a bare '/**')
    own_names: set[str] = field(default_factory=set)       # parameter names those own sections give

    def block(self, name: str) -> dict[str, Any] | None:
        """The nested sub-block `name` (e.g. 'camera') of the merged parameters, or None."""
        prefix = name + "."
        sub = {k[len(prefix):]: v for k, v in self.values.items() if k.startswith(prefix)}
        return nest(sub) if sub else None


def node_parameters(document: Any, node_name: str, namespace: str = "/", *, where: str = "<document>",
                    allow_bare: bool = False, into: NodeParameters | None = None) -> NodeParameters:
    """Apply the sections of one parsed file that match the node (rule in the module docstring)."""
    result = into if into is not None else NodeParameters()
    if document is None:
        return result
    if not isinstance(document, Mapping):
        raise ParameterFileError(f"{where}: not a ROS parameter file (the top level must map node names "
                                 f"to 'ros__parameters')")
    is_param_file = any(isinstance(v, Mapping) and "ros__parameters" in v for v in document.values())
    if not is_param_file:
        if allow_bare and document:
            flat = flatten(document)
            result.values.update(flat)
            result.own_names.update(flat)
            result.sections.append(f"{where}: (bare)")
            result.own_sections.append(f"{where}: (bare)")
            return result
        raise ParameterFileError(f"{where}: no 'ros__parameters' section (expected '/{node_name.strip('/')}:"
                                 f" ros__parameters: ...' or '/**: ros__parameters: ...')")
    fqn = fully_qualified_name(node_name, namespace)
    for key, section in document.items():
        if not isinstance(key, str) or not section_matches(key, fqn):
            continue
        params = section.get("ros__parameters") if isinstance(section, Mapping) else None
        if not isinstance(params, Mapping):
            raise ParameterFileError(f"{where}: section {key!r} needs a 'ros__parameters' mapping")
        flat = flatten(params)
        result.values.update(flat)
        result.sections.append(f"{where}: {key}")
        if key.strip("/") != "**":
            result.own_sections.append(f"{where}: {key}")
            result.own_names.update(flat)
    return result


def read_node_parameters(paths: Iterable[str | os.PathLike[str]], node_name: str, namespace: str = "/", *,
                         allow_bare: bool = False) -> NodeParameters:
    """node_parameters over several files in order (later files override earlier ones)."""
    result = NodeParameters()
    for path in paths:
        node_parameters(load_yaml(path), node_name, namespace, where=str(path), allow_bare=allow_bare,
                        into=result)
    return result


def parameter_block(source: str | os.PathLike[str] | Mapping[str, Any], name: str, node_name: str = "*",
                    namespace: str = "/") -> dict[str, Any] | None:
    """The `name` block (camera, gripper, world, ...) a node would get from a file or parsed document.

    node_name '*' (default) means any node: the block as the shared files (`/**`) give it, or as the
    first node section holding it gives it. A bare `name:` document is accepted as it is.
    """
    if isinstance(source, Mapping):
        document, where = source, "<document>"
    else:
        document, where = load_yaml(source), str(source)
    if isinstance(document, Mapping) and isinstance(document.get(name), Mapping) \
            and not isinstance(document.get(name, {}).get("ros__parameters"), Mapping):
        return dict(document[name])
    if node_name == "*":
        if not isinstance(document, Mapping):
            raise ParameterFileError(f"{where}: not a ROS parameter file")
        merged = NodeParameters()
        for section in document.values():
            params = section.get("ros__parameters") if isinstance(section, Mapping) else None
            if isinstance(params, Mapping) and isinstance(params.get(name), Mapping):
                merged.values.update(flatten({name: params[name]}))
        return merged.block(name)
    return node_parameters(document, node_name, namespace, where=where).block(name)


# Which package installs which file of config/ (each package ships only its own; config/ stays the
# one place users edit, the packages' config/ folders link into it).
CONFIG_OWNERS = {
    "camera.yaml": "grasp_fce_perception",
    "perception.yaml": "grasp_fce_perception",
    "gripper.yaml": "grasp_fce_common",
    "fastdds_large_data.xml": "grasp_fce_common",
    "evaluator.yaml": "grasp_fce_evaluator",
    "evaluator_calibrated.yaml": "grasp_fce_evaluator",
    "robot.yaml": "grasp_fce_robot_sim",
    "world.yaml": "grasp_fce_robot_sim",
}


def find_config(name: str, package: str | None = None) -> Path | None:
    """config/<name> of this checkout ($GRASP_FCE_ROOT, or above this module), else of its package's share.

    The package is the file's owner (CONFIG_OWNERS), or `package` for a file the table does not know.
    """
    candidates = []
    if os.environ.get("GRASP_FCE_ROOT"):
        candidates.append(Path(os.environ["GRASP_FCE_ROOT"]) / "config" / name)
    candidates += [parent / "config" / name for parent in Path(__file__).resolve().parents]
    owner = CONFIG_OWNERS.get(name, package)
    if owner:
        try:
            from ament_index_python.packages import get_package_share_directory

            candidates.append(Path(get_package_share_directory(owner)) / "config" / name)
        except Exception:  # not installed (plain source tree) or no ament index
            pass
    return next((c for c in candidates if c.is_file()), None)
