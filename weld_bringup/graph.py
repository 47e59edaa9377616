"""The graph description behind ``weld up``: which nodes, with which parameters.

One YAML file (``config/graphs/<name>.yaml``) describes a graph; ``weld up``
(:mod:`weld_bringup.supervisor`) starts it without launch_ros, and
``weld_bringup/launch/sim.launch.py`` turns the same file into launch_ros
actions on a full ROS install. Format::

    graph: sim                          # a name
    description: simulated cell, fast mode
    parameters:                         # graph-wide: every node gets these
      use_sim_time: true
      scene_file: $(config)/scenes/paper_three_joints.yaml
    env: {RCUTILS_COLORIZED_OUTPUT: '0'}   # for every node
    ready:                              # what "the graph is up" means
      topics: [/clock]
      services: [/planner/plan]
      actions: [/rsi/move_linear]
    nodes:
      - name: sim_cell                  # ROS node name (unique)
        executable: sim_cell            # a console script of the package
        namespace: ''                   # optional
        parameter_files: [$(config)/params/sim_cell.yaml]
        parameters: {fast_mode: true, use_sim_time: false, profiler.rate_hz: 25.0}
        remappings: {/rsi/tcp_pose: /robot/tcp_pose}
        env: {}
        required: true                  # its exit stops the graph
        restart: false                  # else: restart it when it exits?
        max_restarts: 3
        restart_delay_s: 1.0

``$(config)`` is the folder holding ``graphs/`` (the package's config
folder); ``$(env NAME)`` is an environment variable; other relative paths
are relative to the graph file. Parameters are applied in the order
graph-wide, parameter files, the node's inline parameters: later wins.
Parameter names may hold dots (``profiler.rate_hz``: a flat name, not a
nested mapping); an override ``node.param`` splits at the first dot, so
``sim_cell.profiler.rate_hz:=20`` sets ``profiler.rate_hz`` of ``sim_cell``.

Pure module: no rclpy.
"""

from __future__ import annotations

import os
import re
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from weld_core.errors import ConfigError

_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_NAMESPACE = re.compile(r'^(/?[A-Za-z][A-Za-z0-9_]*)*/?$|^$')
_SUBST = re.compile(r'\$\((config|env) ?([A-Za-z0-9_]*)\)')
_NODE_KEYS = {'name', 'executable', 'namespace', 'parameter_files', 'parameters', 'remappings',
              'env', 'required', 'restart', 'max_restarts', 'restart_delay_s', 'description'}
_GRAPH_KEYS = {'graph', 'description', 'parameters', 'env', 'ready', 'nodes'}
_READY_KEYS = {'topics', 'services', 'actions'}


class GraphError(ConfigError):
    """The graph description is invalid; the message names the file and the field."""


@dataclass(frozen=True)
class ReadySpec:
    """What must exist in the ROS graph before the graph counts as up.

    Attributes:
        topics: Topic names with at least one publisher.
        services: Service names.
        actions: Action names.
    """

    topics: tuple[str, ...] = ()
    services: tuple[str, ...] = ()
    actions: tuple[str, ...] = ()


@dataclass(frozen=True)
class NodeSpec:
    """One node of a graph, run in its own process.

    Attributes:
        name: ROS node name (unique in the graph).
        executable: Console script of the package (``weld node executables``).
        namespace: ROS namespace ('' for the root).
        parameter_files: ROS parameter YAML files, absolute paths.
        parameters: Inline parameters (after graph-wide ones and the files).
        remappings: (from, to) topic/service remappings.
        env: Extra environment variables.
        required: The graph stops when this node exits.
        restart: Restart the node when it exits (not for required nodes).
        max_restarts: Restarts allowed before giving up.
        restart_delay_s: Wait before a restart, s.
    """

    name: str
    executable: str
    namespace: str = ''
    parameter_files: tuple[Path, ...] = ()
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remappings: tuple[tuple[str, str], ...] = ()
    env: Mapping[str, str] = field(default_factory=dict)
    required: bool = False
    restart: bool = False
    max_restarts: int = 3
    restart_delay_s: float = 1.0

    @property
    def fqn(self) -> str:
        """Fully qualified node name, e.g. ``/sim_cell``."""
        namespace = '/' + self.namespace.strip('/') if self.namespace.strip('/') else ''
        return f'{namespace}/{self.name}'


@dataclass(frozen=True)
class GraphSpec:
    """A whole graph description.

    Attributes:
        name: Graph name (``sim``, ``cell``).
        nodes: Its nodes, in start order.
        parameters: Graph-wide parameters every node receives.
        env: Environment for every node.
        ready: What ``wait_until_ready`` waits for.
        source: The YAML file it was read from (None if built in code).
        description: One line for humans.
    """

    name: str
    nodes: tuple[NodeSpec, ...]
    parameters: Mapping[str, Any] = field(default_factory=dict)
    env: Mapping[str, str] = field(default_factory=dict)
    ready: ReadySpec = ReadySpec()
    source: Path | None = None
    description: str = ''

    def node(self, name: str) -> NodeSpec:
        """The node called ``name``.

        Raises:
            GraphError: No such node.
        """
        for spec in self.nodes:
            if spec.name == name:
                return spec
        raise GraphError(f'graph {self.name!r} has no node {name!r} '
                         f'(nodes: {", ".join(n.name for n in self.nodes)})')

    def node_parameters(self, name: str) -> dict[str, Any]:
        """Graph-wide and inline parameters of a node merged (files not included)."""
        spec = self.node(name)
        return {**self.parameters, **spec.parameters}


def config_root(graph_file: Path) -> Path:
    """The config folder a graph file belongs to (the parent of ``graphs/``)."""
    parent = graph_file.resolve().parent
    return parent.parent if parent.name == 'graphs' else parent


def _substitute(value: str, where: str, config: Path, base: Path) -> str:
    def replace_match(match: re.Match) -> str:
        kind, arg = match.group(1), match.group(2)
        if kind == 'config':
            return str(config)
        if arg not in os.environ:
            raise GraphError(f'{where}: environment variable {arg!r} is not set')
        return os.environ[arg]
    return _SUBST.sub(replace_match, value)


def _resolve_value(value: Any, where: str, config: Path, base: Path) -> Any:
    if isinstance(value, str):
        return _substitute(value, where, config, base)
    if isinstance(value, list):
        return [_resolve_value(v, f'{where}[{i}]', config, base) for i, v in enumerate(value)]
    if isinstance(value, dict):
        raise GraphError(f'{where}: nested mappings are not ROS parameters; '
                         f'use dotted names (a.b: value)')
    return value


def _check_parameter_value(value: Any, where: str) -> None:
    if value is None:
        raise GraphError(f'{where}: empty value (null) is not a ROS parameter value')
    if isinstance(value, list):
        kinds = {type(v) for v in value}
        if kinds - {int, float, str, bool} or (len(kinds) > 1 and kinds != {int, float}):
            raise GraphError(f'{where}: a list parameter must hold values of one type '
                             f'(bool, int, float or string)')
    elif not isinstance(value, (bool, int, float, str)):
        raise GraphError(f'{where}: {type(value).__name__} is not a ROS parameter type')


def _mapping(data: Any, where: str) -> dict:
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise GraphError(f'{where}: expected a mapping, got {type(data).__name__}')
    return data


def _strings(data: Any, where: str) -> tuple[str, ...]:
    if data is None:
        return ()
    if isinstance(data, str) or not isinstance(data, list) or \
            not all(isinstance(item, str) and item for item in data):
        raise GraphError(f'{where}: expected a list of names')
    return tuple(data)


def _parameters(data: Any, where: str, config: Path, base: Path) -> dict[str, Any]:
    params = {}
    for key, value in _mapping(data, where).items():
        if not isinstance(key, str) or not key:
            raise GraphError(f'{where}: parameter name {key!r} is not a string')
        value = _resolve_value(value, f'{where}.{key}', config, base)
        _check_parameter_value(value, f'{where}.{key}')
        params[key] = value
    return params


def _bool(data: Any, where: str, default: bool) -> bool:
    if data is None:
        return default
    if not isinstance(data, bool):
        raise GraphError(f'{where}: expected true or false, got {data!r}')
    return data


def _parse_node(data: Any, index: int, prefix: str, config: Path, base: Path,
                executables: Collection[str] | None) -> NodeSpec:
    where = f'{prefix}nodes[{index}]'
    node = _mapping(data, where)
    unknown = set(node) - _NODE_KEYS
    if unknown:
        raise GraphError(f'{where}: unknown field(s) {", ".join(sorted(map(str, unknown)))} '
                         f'(fields: {", ".join(sorted(_NODE_KEYS))})')
    executable = node.get('executable')
    if not isinstance(executable, str) or not executable:
        raise GraphError(f'{where}.executable: missing (a console script, e.g. sim_cell)')
    if executables is not None and executable not in executables:
        raise GraphError(f'{where}.executable: unknown executable {executable!r} '
                         f'(known: {", ".join(sorted(executables))})')
    name = node.get('name', executable)
    if not isinstance(name, str) or not _NAME.match(name):
        raise GraphError(f'{where}.name: {name!r} is not a valid ROS node name')
    where = f'{prefix}nodes[{index}] ({name})'
    namespace = node.get('namespace', '') or ''
    if not isinstance(namespace, str) or not _NAMESPACE.match(namespace):
        raise GraphError(f'{where}.namespace: {namespace!r} is not a valid namespace')
    files = []
    raw_files = node.get('parameter_files') or []
    if isinstance(raw_files, str):
        raw_files = [raw_files]
    if not isinstance(raw_files, list):
        raise GraphError(f'{where}.parameter_files: expected a list of files')
    for i, item in enumerate(raw_files):
        field_name = f'{where}.parameter_files[{i}]'
        if not isinstance(item, str) or not item:
            raise GraphError(f'{field_name}: expected a file name')
        path = Path(_substitute(item, field_name, config, base))
        path = path if path.is_absolute() else (base / path)
        if not path.is_file():
            raise GraphError(f'{field_name}: parameter file {path} does not exist')
        try:
            content = yaml.safe_load(path.read_text(encoding='utf-8'))
        except yaml.YAMLError as error:
            raise GraphError(f'{field_name}: {path} is not valid YAML ({error})') from None
        if content is not None and not isinstance(content, dict):
            raise GraphError(f'{field_name}: {path} is not a ROS parameter file '
                             f'(expected node_name: ros__parameters: ...)')
        files.append(path.resolve())
    remaps = []
    raw_remaps = node.get('remappings') or {}
    if isinstance(raw_remaps, list):  # launch style: [[from, to], ...]
        try:
            raw_remaps = dict(raw_remaps)
        except (TypeError, ValueError):
            raise GraphError(f'{where}.remappings: expected from: to pairs') from None
    for source, target in _mapping(raw_remaps, f'{where}.remappings').items():
        if not isinstance(source, str) or not isinstance(target, str) or not source or not target:
            raise GraphError(f'{where}.remappings: {source!r}: {target!r} is not a name pair')
        remaps.append((source, target))
    env = {str(k): str(_resolve_value(v, f'{where}.env.{k}', config, base))
           for k, v in _mapping(node.get('env'), f'{where}.env').items()}
    required = _bool(node.get('required'), f'{where}.required', False)
    restart = _bool(node.get('restart'), f'{where}.restart', False)
    if required and restart:
        raise GraphError(f'{where}: a node cannot be both required and restarted')
    max_restarts = node.get('max_restarts', 3)
    if not isinstance(max_restarts, int) or isinstance(max_restarts, bool) or max_restarts < 0:
        raise GraphError(f'{where}.max_restarts: expected an integer >= 0')
    delay = node.get('restart_delay_s', 1.0)
    if not isinstance(delay, (int, float)) or isinstance(delay, bool) or delay < 0:
        raise GraphError(f'{where}.restart_delay_s: expected seconds >= 0')
    return NodeSpec(name=name, executable=executable, namespace=namespace,
                    parameter_files=tuple(files),
                    parameters=_parameters(node.get('parameters'), f'{where}.parameters',
                                           config, base),
                    remappings=tuple(remaps), env=env, required=required, restart=restart,
                    max_restarts=max_restarts, restart_delay_s=float(delay))


def parse_graph(data: Any, source: Path | None = None,
                executables: Collection[str] | None = None) -> GraphSpec:
    """Validate a graph description already loaded from YAML.

    Args:
        data: The YAML document.
        source: The file it came from (for messages and relative paths).
        executables: Known node executables; None skips that check.

    Raises:
        GraphError: Any invalid field, named in the message.
    """
    prefix = f'{source}: ' if source else ''
    base = source.resolve().parent if source else Path.cwd()
    config = config_root(source) if source else Path.cwd()
    doc = _mapping(data, f'{prefix}graph description'.strip())
    unknown = set(doc) - _GRAPH_KEYS
    if unknown:
        raise GraphError(f'{prefix}unknown field(s) {", ".join(sorted(map(str, unknown)))} '
                         f'(fields: {", ".join(sorted(_GRAPH_KEYS))})')
    name = doc.get('graph', source.stem if source else 'graph')
    if not isinstance(name, str) or not name:
        raise GraphError(f'{prefix}graph: expected a name')
    raw_nodes = doc.get('nodes')
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise GraphError(f'{prefix}nodes: expected a non-empty list of nodes')
    nodes = tuple(_parse_node(item, i, prefix, config, base, executables)
                  for i, item in enumerate(raw_nodes))
    seen = set()
    for spec in nodes:
        if spec.fqn in seen:
            raise GraphError(f'{prefix}nodes: node name {spec.fqn} is used twice')
        seen.add(spec.fqn)
    ready_doc = _mapping(doc.get('ready'), f'{prefix}ready')
    unknown = set(ready_doc) - _READY_KEYS
    if unknown:
        raise GraphError(f'{prefix}ready: unknown field(s) {", ".join(sorted(unknown))}')
    ready = ReadySpec(*(_strings(ready_doc.get(k), f'{prefix}ready.{k}')
                        for k in ('topics', 'services', 'actions')))
    env = {str(k): str(_resolve_value(v, f'{prefix}env.{k}', config, base))
           for k, v in _mapping(doc.get('env'), f'{prefix}env').items()}
    description = doc.get('description', '')
    return GraphSpec(name=name, nodes=nodes,
                     parameters=_parameters(doc.get('parameters'), f'{prefix}parameters',
                                            config, base),
                     env=env, ready=ready, source=source, description=str(description or ''))


def load_graph(path: Path | str, executables: Collection[str] | None = None) -> GraphSpec:
    """Read and validate a graph file.

    Raises:
        GraphError: Missing file, bad YAML or any invalid field (named in the message).
    """
    path = Path(path)
    if not path.is_file():
        raise GraphError(f'graph file {path} does not exist')
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise GraphError(f'{path}: not valid YAML{where}: '
                         f'{getattr(error, "problem", None) or error}') from None
    return parse_graph(data, path, executables)


def find_graph(name_or_path: str, search: Collection[Path] = ()) -> Path:
    """The graph file for ``weld up NAME``: a path, or ``<config>/graphs/NAME.yaml``.

    Raises:
        GraphError: Nothing found (the message lists the graphs available).
    """
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml') or os.sep in name_or_path:
        if candidate.is_file():
            return candidate
        raise GraphError(f'graph file {candidate} does not exist')
    available = []
    for folder in search:
        path = Path(folder) / f'{name_or_path}.yaml'
        if path.is_file():
            return path
        available += [p.stem for p in Path(folder).glob('*.yaml')]
    raise GraphError(f'no graph named {name_or_path!r} (available: '
                     f'{", ".join(sorted(set(available))) or "none"})')


def parse_override(text: str) -> tuple[str | None, str, Any]:
    """``[node.]param:=value`` (value as YAML) -> (node or None, param, value).

    Raises:
        GraphError: Not of that form.
    """
    key, sep, raw = text.partition(':=')
    if not sep or not key:
        raise GraphError(f'override {text!r}: expected [node.]parameter:=value')
    try:
        value = yaml.safe_load(raw) if raw else ''
    except yaml.YAMLError:
        value = raw
    node, dot, param = key.partition('.')
    if not dot:
        return None, key, value
    return node, param, value


def apply_overrides(graph: GraphSpec, overrides: Mapping[str, Any] | None = None,
                    skip: Collection[str] = ()) -> GraphSpec:
    """A graph with parameter overrides applied and some nodes left out.

    Args:
        graph: The graph.
        overrides: ``{'param': value}`` (graph-wide) or ``{'node.param': value}``.
        skip: Names of nodes not to start.

    Raises:
        GraphError: An override or a skipped node names a node that is not in the graph.
    """
    names = {n.name for n in graph.nodes}
    for name in skip:
        if name not in names:
            raise GraphError(f'cannot skip {name!r}: no such node (nodes: {", ".join(names)})')
    graph_params = dict(graph.parameters)
    per_node: dict[str, dict[str, Any]] = {}
    for key, value in (overrides or {}).items():
        node, dot, param = key.partition('.')
        where = f'override {key}'
        if dot and node in names:
            _check_parameter_value(value, where)
            per_node.setdefault(node, {})[param] = value
        elif dot and node not in names and not key.startswith('.'):
            raise GraphError(f'{where}: no node {node!r} in graph {graph.name!r}')
        else:
            _check_parameter_value(value, where)
            graph_params[key] = value
    nodes = tuple(replace(n, parameters={**n.parameters, **per_node.get(n.name, {})})
                  for n in graph.nodes if n.name not in skip)
    if not nodes:
        raise GraphError(f'graph {graph.name!r}: every node was skipped')
    return replace(graph, nodes=nodes, parameters=graph_params)


def _parameter_text(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 20).strip()
    return text[:-4].strip() if text.endswith('\n...') else text


def node_arguments(graph: GraphSpec, spec: NodeSpec, params_dir: Path | None = None) -> list[str]:
    """The ``--ros-args`` of one node: name, namespace, files, parameters, remappings.

    Graph-wide parameters go first as ``-p`` (rcl keeps those under ``/**``),
    then the node's parameter files, then its inline parameters. rclpy lets
    entries for the node's own name win over ``/**`` ones whatever their
    order, so the inline parameters are written to ``params_dir/<name>.params.yaml``
    under the node's name and passed last, where they win over everything.

    Args:
        graph: The graph (for its graph-wide parameters).
        spec: The node.
        params_dir: Where to write the inline parameter file; None passes
            them as ``-p`` instead (then a file naming the node wins over them).
    """
    args = ['--ros-args', '-r', f'__node:={spec.name}']
    if spec.namespace.strip('/'):
        args += ['-r', f'__ns:=/{spec.namespace.strip("/")}']
    for key, value in graph.parameters.items():
        if key not in spec.parameters:
            args += ['-p', f'{key}:={_parameter_text(value)}']
    for path in spec.parameter_files:
        args += ['--params-file', str(path)]
    if spec.parameters and params_dir is not None:
        params_dir = Path(params_dir)
        params_dir.mkdir(parents=True, exist_ok=True)
        path = params_dir / f'{spec.name}.params.yaml'
        path.write_text(yaml.safe_dump({spec.fqn: {'ros__parameters': dict(spec.parameters)}},
                                       sort_keys=False), encoding='utf-8')
        args += ['--params-file', str(path)]
    else:
        for key, value in spec.parameters.items():
            args += ['-p', f'{key}:={_parameter_text(value)}']
    for source, target in spec.remappings:
        args += ['-r', f'{source}:={target}']
    return args
