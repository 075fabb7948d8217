"""Session configs: one YAML file describes a session.

```yaml
extends: base.yaml            # optional: a base config (path relative to this file), or a list
namespace: nao                # key expressions live under vmrt/<namespace>/...
sim_time: auto                # auto: on when a node publishes the clock (a simulator)
zenoh:
  mode: peer                  # peer | client
  listen: []                  # default: the launcher listens on tcp/127.0.0.1:<free port>
  connect: []                 # e.g. [tcp/192.168.1.10:7447] to join a router on another machine
  config_file: null           # a Zenoh JSON5 config (TLS, ACL); vmrt sets some keys over it (docs/runtime.md)
  auth: session               # session: only this session's processes and its user's tools join | none
nodes:
  - name: sim
    plugin: mujoco_sim        # an entry-point name of the vmrt.plugins group (`vmrt plugins`)
    params: {world: corridor}
    host: null                # `vmrt up --host NAME` launches only the nodes of host NAME
    restart: on-failure       # never | on-failure | always, or {policy, max_restarts, backoff_s}
    remap: {image: other/key} # port name -> key suffix
recording:
  enabled: false
  path: recordings/{namespace}-{time}.mcap
  topics: ["**"]
memory:                       # the session's visual memory (nodes refer to ${memory.path})
  path: ~/.cache/vmrt/memories/corridor-one_turn
  teach: {world: corridor, route: one_turn}   # `vmrt up` builds it there first if missing
```

Interpolation: a string ``${a.b}`` anywhere in a node's ``params`` is replaced by the value
at that key path of the merged config (the whole value when the string is only the
reference, for example ``memory: ${memory.path}``); an unknown path is an error.

Merging (``extends``): mappings merge key by key, the including file winning; ``nodes``
merge by ``name`` (a node of the same name updates the base's node; ``enabled: false``
drops it). Overrides from the command line (``--set servoing.plugin=ibvs``): the first
path segment is a node name or a top-level key; values are parsed as YAML scalars.

Every problem is reported as one line ``FILE: key.path: message`` (:class:`ConfigError`),
and all problems are reported at once.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from vmrt.errors import ConfigError, VmrtError

NAME_RE = r"^[A-Za-z][A-Za-z0-9_\-]*$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class RestartPolicy(_Strict):
    """What the launcher does when a node's process ends."""

    policy: Literal["never", "on-failure", "always"] = "on-failure"
    max_restarts: int = Field(5, ge=0, le=10000, description="restarts allowed before the node is given up")
    stall_s: float | None = Field(15.0, gt=0, le=3600, description="a node that has sent no status (once a second, "
                                  "from a thread of its own) this long is stalled (a stopped or hung process): with "
                                  "on-failure or always it is killed and restarted; null: never judged stalled")
    backoff_s: float = Field(0.5, ge=0, le=3600, description="delay before the first restart, doubled each time")
    backoff_max_s: float = Field(10.0, ge=0, le=3600)


class NodeConfig(_Strict):
    name: str = Field(pattern=NAME_RE)
    plugin: str
    params: dict[str, Any] = Field(default_factory=dict)
    host: str | None = None
    restart: RestartPolicy = Field(default_factory=RestartPolicy)
    remap: dict[str, str] = Field(default_factory=dict)
    enabled: bool = True
    #: when this node's process ends for good (not restarted), the session ends with its exit
    #: status (a mission: 0 arrived, 1 failed); ROS launch's ``required``
    ends_session: bool = False

    @field_validator("restart", mode="before")
    @classmethod
    def _restart_shorthand(cls, v: Any) -> Any:
        return {"policy": v} if isinstance(v, str) else v


_LOCATOR = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>.+)$")
_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_PROTOCOLS = (*_IP_PROTOCOLS, "unixsock-stream", "unixpipe", "serial", "vsock")


def check_endpoint(v: str) -> str:
    """A Zenoh endpoint ``<protocol>/<address>[?params][#config]`` (``tcp/127.0.0.1:7447``)."""
    mt = _LOCATOR.match(v.strip())
    if mt is None or mt.group("proto") not in _PROTOCOLS:
        raise ValueError(f"{v!r} is not a Zenoh endpoint <protocol>/<address> (protocols: {', '.join(_PROTOCOLS)}; "
                         "for example tcp/127.0.0.1:7447)")
    if mt.group("proto") in _IP_PROTOCOLS:
        addr = mt.group("addr").split("?")[0].split("#")[0]
        host, sep, port = addr.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(f"{v!r}: expected {mt.group('proto')}/<host>:<port> with a port 0..65535")
    return v.strip()


class ZenohConfig(_Strict):
    """How the session's processes join Zenoh (docs/runtime.md; across machines: "Several
    machines" there and docs/security.md)."""

    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = Field(default_factory=list)
    connect: list[str] = Field(default_factory=list)
    #: a Zenoh JSON5 config every process of the session loads (TLS certificates, ...);
    #: what vmrt sets over it is listed in vmrt.bus.zenoh_config
    config_file: str | None = None
    #: Zenoh's shared-memory transport: payloads over 3 KB (images) pass between processes
    #: on one machine through shared memory instead of the socket (Zenoh's own default)
    shared_memory: bool = True
    #: "session": the launcher makes credentials for this session and every link demands them
    #: (Zenoh user/password; the session file, private to the user, hands them to `vmrt`
    #: tools), so only the session's own processes and its user's tools join; "none": any
    #: process that reaches an endpoint joins (docs/security.md)
    auth: Literal["session", "none"] = "session"
    #: a file of one line USER:PASSWORD, private to its owner (chmod 600): this host's user
    #: and password for the router it joins (``connect``), as the router's dictionary lists
    #: them; only the process that links to it (the launcher; every process in client mode)
    #: presents them
    credentials_file: str | None = None

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        return [check_endpoint(e) for e in v]

    @field_validator("config_file")
    @classmethod
    def _exists(cls, v: str | None) -> str | None:
        if v is not None and not Path(v).expanduser().is_file():
            raise ValueError(f"no such Zenoh config file: {v}")
        return v

    @model_validator(mode="after")
    def _usable(self) -> ZenohConfig:
        """What fails at run time fails here: a config file Zenoh refuses or whose
        certificates are missing, credentials that are not private or not one line."""
        from vmrt import bus

        problems = []
        if self.config_file is not None:
            problems += bus.config_file_problems(
                self.config_file, vmrt_sets_auth=self.auth == "session" or self.credentials_file is not None)
        if self.auth == "session" and self.mode == "peer" and not problems:
            listen = self.listen + bus.config_file_endpoints(self.config_file, self.mode)[0]
            if listen:
                problems.append(f"listen {listen}: no other host can join there with auth: session (the "
                                "credentials are this session's own); join every host to a router (docs/runtime.md, "
                                "'Several machines'), or set zenoh.auth: none on a network you trust")
        if self.credentials_file is not None:
            try:
                bus.read_credentials(self.credentials_file)
            except VmrtError as e:
                problems.append(str(e).removeprefix("zenoh."))
        if problems:
            raise ValueError("; ".join(problems))
        return self


class RecordingSettings(_Strict):
    """How a session is recorded: one model for the config's ``recording`` section, the
    ``recorder`` plugin's params and ``vmrt record``'s options."""

    path: str = Field("recordings/{namespace}-{time}.mcap", description="output file; {namespace} and {time} expand")
    topics: list[str] = Field(default_factory=lambda: ["**"], description="key patterns (relative to the namespace)")
    exclude: list[str] = Field(default_factory=list, description="key patterns left out")
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    chunk_size: int = Field(4 * 1024 * 1024, gt=0, le=1 << 30, description="bytes per MCAP chunk (before compression)")
    flush_period_s: float = Field(1.0, gt=0, le=3600, description="finish a chunk at least this often (bounds the "
                                                               "loss of a SIGKILL)")
    max_backlog_mb: float = Field(1024.0, gt=0, le=1e6,
                                  description="samples waiting to be written at most (MB); past it new ones are "
                                              "dropped, counted in the file's statistics")

    @field_validator("path")
    @classmethod
    def _placeholders(cls, v: str) -> str:
        try:
            v.format(namespace="ns", time="t")
        except (KeyError, IndexError, ValueError) as e:
            raise ValueError(f"bad placeholder ({e}) in {v!r}: use {{namespace}} and {{time}}") from None
        return v

    def file(self, namespace: str, now=None) -> Path:
        """The recording's file: ``{namespace}`` and ``{time}`` (UTC, ``YYYYmmdd-HHMMSS``) expanded, ``~`` too."""
        import datetime as dt

        now = now or dt.datetime.now(dt.UTC)
        return Path(self.path.format(namespace=namespace, time=now.strftime("%Y%m%d-%H%M%S"))).expanduser()

    def unwritable(self, namespace: str) -> str | None:
        """Why the file cannot be written here (its folder is made if missing), or None."""
        import os

        f = self.file(namespace)
        if f.is_dir():
            return f"{f} is a folder"
        folder = f.parent
        while not folder.exists():
            folder = folder.parent
        if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
            return f"{f}: cannot write into {folder}"
        if f.exists() and not os.access(f, os.W_OK):
            return f"{f} exists and cannot be overwritten"
        return None


class RecordingConfig(RecordingSettings):
    """The ``recording`` section: the settings, and whether the session is recorded."""

    enabled: bool = False


class TeachSpec(_Strict):
    """A memory taught in the simulator: what ``vmrt memory build --world W --route R`` does.
    Unset values are the builder's defaults (vmrt_sim.teach.teach_route, vmrt.memory.BuildParams)."""

    world: str = Field(..., min_length=1)
    route: str = Field(..., min_length=1, description="route name(s) of the world, comma separated for branches")
    seed: int = 0
    speed: float | None = Field(None, gt=0, le=2, description="m/s of the teach drive")
    frame_hz: float | None = Field(None, gt=0, le=60, description="teach frames per simulated second")
    method: str | None = Field(None, description="feature method of the key images")
    keyframe_fraction: float | None = Field(None, gt=0, lt=1, description="new key image under this matched fraction")
    camera: dict[str, Any] | None = Field(None, description="the simulator's camera model during the teach drive "
                                          "(as the sim node's `camera` param: noise, blur, exposure, distortion); "
                                          "none: the ideal camera")


class MemoryConfig(_Strict):
    """The session's visual memory: where it is and, optionally, how to teach it if it is not there."""

    path: str | None = Field(None, description="memory folder (~ expands); nodes refer to it as ${memory.path}")
    teach: TeachSpec | None = Field(None, description="build the memory there first when missing (vmrt up)")

    def folder(self) -> Path | None:
        return None if self.path is None else Path(self.path).expanduser()


class ViewConfig(_Strict):
    enabled: bool = False
    port: int = Field(8765, gt=0, lt=65536)


class Config(_Strict):
    extends: str | list[str] | None = None
    namespace: str = Field("nao", pattern=NAME_RE)
    sim_time: bool | Literal["auto"] = "auto"
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    nodes: list[NodeConfig] = Field(default_factory=list)
    recording: RecordingConfig = Field(default_factory=RecordingConfig)
    view: ViewConfig = Field(default_factory=ViewConfig)
    memory: MemoryConfig = Field(default_factory=MemoryConfig)
    grace_s: float = Field(3.0, ge=0, le=600, description="seconds between SIGTERM and SIGKILL at shutdown")

    #: where the config was loaded from (not a YAML key)
    source: str = Field("<memory>", exclude=True)

    @model_validator(mode="after")
    def _builtin_nodes(self) -> Config:
        """The recording and view sections become ordinary nodes (``recorder``, ``view``),
        added unless the config already has a node of that name."""
        names = {n.name for n in self.nodes}
        if self.recording.enabled and "recorder" not in names:
            self.nodes.append(NodeConfig(name="recorder", plugin="recorder", restart="never",
                                         params=self.recording.model_dump(exclude={"enabled"})))
        if self.view.enabled and "view" not in names:  # with the session's memory: key images and their poses
            params = {"port": self.view.port, **({"memory": self.memory.path} if self.memory.path else {})}
            self.nodes.append(NodeConfig(name="view", plugin="live_view", params=params))
        return self

    def enabled_nodes(self, host: str | None = None) -> list[NodeConfig]:
        return [n for n in self.nodes if n.enabled and (host is None or n.host == host)]

    def node(self, name: str) -> NodeConfig:
        for n in self.nodes:
            if n.name == name:
                return n
        raise VmrtError(f"{self.source}: no node named {name!r}")


# --------------------------------------------------------------------------- YAML loading


class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that rejects duplicate mapping keys instead of keeping the last."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, int] = {}
    for k_node, _ in node.value:
        k = loader.construct_object(k_node, deep=deep)
        if k in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {k!r} (first at line {seen[k] + 1})", k_node.start_mark)
        seen[k] = k_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a config file") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not a text config (byte {e.start} is not UTF-8)") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    if "\x00" in text:
        raise ConfigError(f"{path}: not a text config (it holds NUL bytes)")
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply to be a config") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"{path}: {where}invalid YAML: {problem}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config is a mapping of keys, got a {type(data).__name__}")
    return data


def _merge(base: Any, over: Any) -> Any:
    """Deep merge: mappings by key, ``nodes`` lists by node name, anything else replaced."""
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            if k == "nodes" and isinstance(v, list) and isinstance(base.get(k), list):
                out[k] = _merge_nodes(base[k], v)
            elif k in out:
                out[k] = _merge(out[k], v)
            else:
                out[k] = copy.deepcopy(v)
        return out
    return copy.deepcopy(over)


def _merge_nodes(base: list, over: list) -> list:
    out = [copy.deepcopy(n) for n in base]
    index = {n.get("name"): i for i, n in enumerate(out) if isinstance(n, dict)}
    for n in over:
        name = n.get("name") if isinstance(n, dict) else None
        if name is not None and name in index:
            i = index[name]
            merged = _merge(out[i], n)
            if isinstance(n, dict) and "plugin" in n and n["plugin"] != out[i].get("plugin") and "params" not in n:
                merged["params"] = {}  # a swapped plugin does not inherit the old one's params
            out[i] = merged
        else:
            index[name] = len(out)
            out.append(copy.deepcopy(n))
    return out


def _load_tree(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    path = path.resolve() if path.is_absolute() else (Path.cwd() / path).resolve()
    if path in chain:
        raise ConfigError(f"{chain[-1]}: extends: cycle through {path}")
    data = _read_yaml(path)
    ext = data.get("extends")
    if ext is None:
        return data
    bases = [ext] if isinstance(ext, str) else ext
    if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise ConfigError(f"{path}: extends: expected a path or a list of paths")
    merged: dict[str, Any] = {}
    for b in bases:
        bp = Path(b)
        bp = bp if bp.is_absolute() else path.parent / bp
        if not bp.is_file():
            raise ConfigError(f"{path}: extends: {b}: no such config file (looked at {bp})")
        merged = _merge(merged, _load_tree(bp, chain + (path,)))
    out = _merge(merged, {k: v for k, v in data.items() if k != "extends"})
    return out


def _parse_set(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item}: expected KEY.PATH=VALUE (for example servoing.plugin=ibvs)")
    path, _, raw = item.partition("=")
    parts = [p for p in path.strip().split(".") if p]
    if not parts:
        raise ConfigError(f"--set {item}: empty key path")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return parts, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``--set`` items. ``servoing.plugin=ibvs``, ``nodes.servoing.params.gain=0.3``
    and ``zenoh.mode=client`` all work; a node name wins over a top-level key."""
    data = copy.deepcopy(data)
    for item in overrides:
        parts, value = _parse_set(item)
        nodes = data.setdefault("nodes", []) if isinstance(data.get("nodes", []), list) else []
        names = {n.get("name"): n for n in nodes if isinstance(n, dict)}
        if parts[0] == "nodes" and len(parts) > 1 and parts[1] in names:
            parts = parts[1:]
        if parts[0] in names:
            target = names[parts[0]]
            rest = parts[1:]
            if not rest:
                raise ConfigError(f"--set {item}: name a field of node {parts[0]!r} "
                                  f"(for example {parts[0]}.plugin=...)")
        elif parts[0] in Config.model_fields and parts[0] != "nodes":
            target, rest = data, parts
        else:
            raise ConfigError(
                f"--set {item}: {parts[0]!r} is neither a node ({', '.join(n for n in names if n) or 'none'}) "
                f"nor a top-level key ({', '.join(k for k in Config.model_fields if k not in ('source',))})")
        for p in rest[:-1]:
            nxt = target.get(p)
            if nxt is None:
                nxt = target[p] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {item}: {p!r} is not a mapping")
            target = nxt
        if rest[-1] == "plugin" and target.get("plugin") != value:
            target.pop("params", None)  # params belong to the plugin being replaced
        target[rest[-1]] = value
    return data


def _loc(data: dict[str, Any], loc: tuple) -> str:
    """A readable key path; node list indices become node names where known."""
    out: list[str] = []
    cur: Any = data
    for part in loc:
        if out == ["nodes"] and isinstance(part, int) and isinstance(cur, list) and part < len(cur):
            name = cur[part].get("name") if isinstance(cur[part], dict) else None
            out.append(f"{name}" if name else f"[{part}]")
        elif isinstance(part, int):
            out.append(f"[{part}]")
        else:
            out.append(str(part))
        try:
            cur = cur[part]
        except (KeyError, IndexError, TypeError):
            cur = None
    return ".".join(out).replace(".[", "[")


def _pydantic_lines(source: str, data: dict[str, Any], err: ValidationError, prefix: str = "") -> list[str]:
    lines = []
    for e in err.errors():
        loc = _loc(data, tuple(e["loc"]))
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "value_error":
            lines.append(f"{source}: {prefix}{loc}: {msg}")  # our own checks' messages name the value
            continue
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] == "missing":
            msg = "required key is missing"
        elif "input" in e and e["type"] not in ("missing",) and not isinstance(e["input"], (dict, list)):
            msg = f"{msg} (got {e['input']!r})"
        lines.append(f"{source}: {prefix}{loc}: {msg}")
    return lines


def _read_tree(path: str | Path, overrides: list[str] | None) -> dict[str, Any]:
    try:
        data = _load_tree(Path(path))
    except ConfigError as e:
        raise ConfigError(str(e).replace(str(Path(path).resolve()), str(path))) from None
    data = apply_overrides(data, overrides or [])
    data.pop("extends", None)
    _interpolate(data, str(path))
    return data


_REF = re.compile(r"\$\{([^}]*)\}")


def _lookup(data: dict[str, Any], ref: str) -> Any:
    cur: Any = data
    for part in ref.split("."):
        if not isinstance(cur, dict) or part not in cur:
            raise KeyError(ref)
        cur = cur[part]
    return cur


def _interpolate(data: dict[str, Any], source: str) -> None:
    """Replace ``${key.path}`` in the nodes' params by values of the merged config (in place)."""

    def resolve(v: Any, where: str) -> Any:
        if isinstance(v, dict):
            return {k: resolve(x, f"{where}.{k}") for k, x in v.items()}
        if isinstance(v, list):
            return [resolve(x, f"{where}[{i}]") for i, x in enumerate(v)]
        if not isinstance(v, str) or "${" not in v:
            return v
        try:
            whole = _REF.fullmatch(v)
            if whole:
                return _lookup(data, whole.group(1).strip())
            return _REF.sub(lambda mt: str(_lookup(data, mt.group(1).strip())), v)
        except KeyError as e:
            raise ConfigError(f"{source}: {where}: ${{{e.args[0]}}}: no such key in the config") from None

    for i, n in enumerate(data.get("nodes") or []):
        if isinstance(n, dict) and isinstance(n.get("params"), dict):
            n["params"] = resolve(n["params"], f"nodes.{n.get('name', f'[{i}]')}.params")


def load_config(path: str | Path, overrides: list[str] | None = None) -> Config:
    """Read, merge (``extends``), override (``--set``) and validate the schema of a config.

    Plugin-level checks (plugin names, params, inputs provided) are :func:`validate`'s;
    :func:`check_config` does both and reports every problem at once.
    """
    data = _read_tree(path, overrides)
    try:
        cfg = Config.model_validate(data)
    except ValidationError as e:
        raise ConfigError("\n".join(_pydantic_lines(str(path), data, e))) from None
    cfg.source = str(path)
    return cfg


def check_config(path: str | Path, registry, overrides: list[str] | None = None) -> Config:
    """Load and fully validate a config; raise one ConfigError listing every problem."""
    data = _read_tree(path, overrides)
    try:
        cfg = Config.model_validate(data)
    except ValidationError as e:
        problems = _pydantic_lines(str(path), data, e)
        # the schema failed: still report what can be checked on the raw nodes
        raw_nodes = data.get("nodes") if isinstance(data.get("nodes"), list) else []
        problems += _name_and_plugin_problems(str(path), [n for n in raw_nodes if isinstance(n, dict)], registry)
        raise ConfigError("\n".join(dict.fromkeys(problems))) from None
    cfg.source = str(path)
    problems = validate(cfg, registry)
    if problems:
        raise ConfigError("\n".join(problems))
    return cfg


def _name_and_plugin_problems(src: str, nodes: list[dict], registry) -> list[str]:
    problems = []
    seen: dict[str, int] = {}
    for i, n in enumerate(nodes):
        name = n.get("name")
        if isinstance(name, str) and name in seen:
            problems.append(f"{src}: nodes[{i}].name: duplicate node name {name!r} (also nodes[{seen[name]}])")
        elif isinstance(name, str):
            seen[name] = i
        plugin = n.get("plugin")
        if isinstance(plugin, str) and n.get("enabled", True) is not False:
            try:
                registry.get(plugin, where=f"nodes.{name or f'[{i}]'}.plugin")
            except VmrtError as e:
                problems.append(f"{src}: {e}")
    return problems


def _key_matches(pattern: str, key: str) -> bool:
    """Zenoh-style: ``*`` one chunk, ``**`` any number of chunks."""
    rx = "^" + "/".join(
        ".*" if c == "**" else "[^/]+" if c == "*" else re.escape(c) for c in pattern.split("/")
    ) + "$"
    rx = rx.replace("/.*", "(/.*)?").replace("^.*/", "^(.*/)?")
    return re.match(rx, key) is not None


def validate(cfg: Config, registry) -> list[str]:
    """Plugin-level checks of a loaded config; returns one line per problem (empty = fine)."""
    src = cfg.source
    problems = _name_and_plugin_problems(src, [n.model_dump() for n in cfg.nodes], registry)
    if not cfg.enabled_nodes():
        problems.append(f"{src}: nodes: the session has no node to run")
    specs = {n.name: registry.plugins[n.plugin] for n in cfg.nodes if n.enabled and n.plugin in registry.plugins}
    for n in cfg.nodes:
        spec = specs.get(n.name)
        if spec is None:
            continue
        try:
            spec.params_model().model_validate(n.params)
        except ValidationError as e:
            problems.extend(_pydantic_lines(src, n.params, e, prefix=f"nodes.{n.name}.params."))
        except Exception as e:  # a plugin's own validator that does not raise ValueError: still one line
            problems.append(f"{src}: nodes.{n.name}.params: invalid ({type(e).__name__}: {e})".splitlines()[0])
        for b in sorted(set(n.remap) - set(spec.ports())):
            problems.append(f"{src}: nodes.{n.name}.remap.{b}: {spec.name} has no port {b!r} "
                            f"(ports: {', '.join(spec.ports()) or 'none'})")
    # every input must be provided by some node's output, or by a recording being replayed
    provided: list[str] = []
    wildcard_providers = []
    for n in cfg.nodes:
        spec = specs.get(n.name)
        if spec is None:
            continue
        provided += [n.remap.get(p, o.key) for p, o in spec.outputs.items()]
        extra = spec.provides
        if extra is not None:
            try:
                provided += list(extra(spec.params_model().model_validate(n.params)))
            except Exception as e:  # a replay node whose file cannot be read
                problems.append(f"{src}: nodes.{n.name}.params: {e}")
                wildcard_providers.append(n.name)
    clock_source = any(s.clock for s in specs.values())
    for n in cfg.nodes:
        spec = specs.get(n.name)
        if spec is None:
            continue
        for p, inp in spec.inputs.items():
            if not inp.required:
                continue
            k = n.remap.get(p, inp.key)
            if k == "clock" and clock_source:
                continue
            if wildcard_providers or any(_key_matches(k, o) or _key_matches(o, k) for o in provided):
                continue
            problems.append(f"{src}: nodes.{n.name}: input {p!r} ({k}) is provided by no node or recording "
                            f"(remap it, or add a node that publishes {k})")
    if registry.manager is not None:
        for extra_lines in registry.manager.hook.vmrt_config_validate(config=cfg, plugins=specs):
            problems.extend(extra_lines or [])
    return problems


def sim_time_enabled(cfg: Config, registry) -> bool:
    if cfg.sim_time != "auto":
        return bool(cfg.sim_time)
    for n in cfg.enabled_nodes():
        spec = registry.plugins.get(n.plugin)
        if spec is not None and spec.clock:
            return True
    return False
