"""ROS 2 message definitions: parse ``.msg`` text into a type tree, and the type registry.

A :class:`MsgType` is an ordered list of :class:`Field`; a field's ``type`` is a primitive name
(``float64``, ``uint8``, ``string``, ...) or the full name of a nested type
(``geometry_msgs/msg/Vector3``). Array fields have ``array`` set: an int for ``T[N]``, ``-1``
for an unbounded or bounded sequence ``T[]`` / ``T[<=N]``.

The registry (:func:`register_message_type`) maps a schema name to its own definition text and
to the DataFrame columns read from it (``(column, field path)`` pairs, e.g.
``("gyro_x_rad_s", "angular_velocity.x")``, ``("thrust1_n", "thrust[0]")``). The profile types
are registered through the same function in :mod:`flightlog.columns`.

Reading never uses the registry's definition for the byte layout: it parses the schema stored in
the file (with its ``MSG:`` dependency sections), so a recorder whose ``Imu`` carries
covariances, or a ``Range`` with ``float32`` fields, reads correctly. The registry's definition
is what :func:`flightlog.write_flight` writes.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from taqs.errors import ConfigError

__all__ = [
    "PRIMITIVES",
    "Field",
    "LeafSpec",
    "MessageType",
    "MsgType",
    "normalize_type_name",
    "parse_ros2msg",
    "register_message_type",
    "registered_type",
    "registered_types",
    "resolve_path",
    "ros2msg_schema_text",
]

#: primitive ROS 2 type -> (numpy dtype string, size in bytes); ``string`` is handled apart
PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("u1", 1),
    "char": ("u1", 1),
    "uint8": ("u1", 1),
    "int8": ("i1", 1),
    "uint16": ("u2", 2),
    "int16": ("i2", 2),
    "uint32": ("u4", 4),
    "int32": ("i4", 4),
    "uint64": ("u8", 8),
    "int64": ("i8", 8),
    "float32": ("f4", 4),
    "float64": ("f8", 8),
}
_STRINGS = ("string", "wstring")

#: dependency definitions the profile uses, for writing and for schemas that omit them
BUILTIN_DEFINITIONS: dict[str, str] = {
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "sensor_msgs/msg/NavSatStatus": "int8 status\nuint16 service\n",
}


@dataclass(frozen=True)
class Field:
    """One field of a message type."""

    name: str
    type: str              # primitive name or full nested type name
    array: int | None = None  # None scalar, N fixed array, -1 sequence
    default: str | None = None

    @property
    def is_primitive(self) -> bool:
        return self.type in PRIMITIVES or self.type in _STRINGS


@dataclass(frozen=True)
class MsgType:
    """A parsed message type: its full name and fields in order."""

    name: str
    fields: tuple[Field, ...]


def normalize_type_name(name: str, package: str | None = None) -> str:
    """``geometry_msgs/Vector3`` -> ``geometry_msgs/msg/Vector3``; ``Header`` -> std_msgs."""
    name = name.strip()
    if name in PRIMITIVES or name in _STRINGS:
        return name
    parts = name.split("/")
    if len(parts) == 1:
        if name == "Header":
            return "std_msgs/msg/Header"
        if package is None:
            return name
        return f"{package}/msg/{name}"
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


_FIELD_RE = re.compile(r"^([A-Za-z_][\w/]*)(?:<=\d+)?(\[(<=)?(\d*)\])?\s+([A-Za-z_]\w*)(\s+.*)?$")


def _parse_fields(text: str, package: str | None, where: str) -> tuple[Field, ...]:
    fields: list[Field] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD_RE.match(line)
        if m is None:
            # constants ("uint8 INFRARED=1") have '=' directly in the name part
            if re.match(r"^[A-Za-z_][\w/]*(<=\d+)?\s+[A-Za-z_]\w*\s*=", line):
                continue
            raise ValueError(f"{where}: cannot parse field line {raw.strip()!r}")
        base, arr, bounded, size, fname, rest = m.groups()
        if rest is not None and rest.lstrip().startswith("="):
            continue  # constant with spaces around '='
        array: int | None = None
        if arr is not None:
            array = -1 if (bounded or not size) else int(size)
        fields.append(Field(fname, normalize_type_name(base, package), array,
                            rest.strip() if rest else None))
    return tuple(fields)


def parse_ros2msg(name: str, text: str) -> dict[str, MsgType]:
    """Parse a ROS 2 schema (main definition plus ``MSG:`` dependency sections).

    Parameters
    ----------
    name : str
        The schema name of the main type (``sensor_msgs/msg/Imu``).
    text : str
        The schema data as rosbag2 writes it.

    Returns
    -------
    dict
        Full type name -> :class:`MsgType`, the main type under ``normalize_type_name(name)``;
        dependencies missing from the text are filled from :data:`BUILTIN_DEFINITIONS`.

    Raises
    ------
    ValueError
        If a line cannot be parsed or a nested type is defined nowhere.
    """
    main = normalize_type_name(name)
    sections = re.split(r"^={10,}\s*$", text, flags=re.MULTILINE)
    types: dict[str, MsgType] = {}
    for i, sec in enumerate(sections):
        body = sec
        tname = main
        if i > 0:
            m = re.search(r"^\s*MSG:\s*(\S+)\s*$", sec, flags=re.MULTILINE)
            if m is None:
                continue
            tname = normalize_type_name(m.group(1))
            body = sec[m.end():]
        pkg = tname.split("/")[0] if "/" in tname else None
        types[tname] = MsgType(tname, _parse_fields(body, pkg, tname))
    # fill and check dependencies
    todo = [main]
    seen: set[str] = set()
    while todo:
        t = todo.pop()
        if t in seen:
            continue
        seen.add(t)
        if t not in types:
            if t in BUILTIN_DEFINITIONS:
                pkg = t.split("/")[0]
                types[t] = MsgType(t, _parse_fields(BUILTIN_DEFINITIONS[t], pkg, t))
            else:
                raise ValueError(f"{main}: type {t} is not defined in the schema")
        for f in types[t].fields:
            if not f.is_primitive:
                todo.append(f.type)
    return types


# --------------------------------------------------------------------------- field paths

_PATH_RE = re.compile(r"^([A-Za-z_]\w*)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class LeafSpec:
    """A resolved field path: the field chain and the primitive type at its end."""

    path: str
    steps: tuple[tuple[str, int | None], ...]  # (field name, array index or None)
    type: str                                    # primitive type name


def resolve_path(types: Mapping[str, MsgType], main: str, path: str) -> LeafSpec | None:
    """Resolve ``"innovation.x"`` / ``"thrust[2]"`` in ``types[main]``; None if it is absent."""
    steps: list[tuple[str, int | None]] = []
    cur = types[main]
    parts = path.split(".")
    for k, part in enumerate(parts):
        m = _PATH_RE.match(part)
        if m is None:
            return None
        fname, idx = m.group(1), m.group(2)
        f = next((f for f in cur.fields if f.name == fname), None)
        if f is None:
            return None
        index = int(idx) if idx is not None else None
        if (index is None) != (f.array is None):
            return None
        if index is not None and f.array is not None and f.array >= 0 and index >= f.array:
            return None
        steps.append((fname, index))
        last = k == len(parts) - 1
        if f.is_primitive:
            if not last:
                return None
            return LeafSpec(path, tuple(steps), f.type)
        if last:
            return None
        cur = types[f.type]
    return None


# --------------------------------------------------------------------------- registry

@dataclass(frozen=True)
class MessageType:
    """A registered message type.

    ``definition`` is the .msg text of the type's own fields; ``columns`` the DataFrame
    columns with the field path each is read from; ``frame_id`` what the writer puts in
    ``header.frame_id``; ``defaults`` values the writer puts in fields that no column maps
    (field path -> number), on top of the definition's own default values.
    """

    name: str
    definition: str
    columns: tuple[tuple[str, str], ...]
    frame_id: str = ""
    defaults: tuple[tuple[str, float], ...] = ()
    types: dict[str, MsgType] = field(default_factory=dict, compare=False, repr=False)
    leaves: dict[str, LeafSpec] = field(default_factory=dict, compare=False, repr=False)

    def column_dtype(self, column: str) -> np.dtype:
        """The DataFrame dtype of ``column``: float64 for floats, native for ints and bool."""
        path = dict(self.columns)[column]
        return column_dtype_for(self.leaves[path].type)

    @property
    def column_names(self) -> list[str]:
        return [c for c, _ in self.columns]


def column_dtype_for(prim: str) -> np.dtype:
    """DataFrame dtype for a primitive field: floats -> float64, else the native type."""
    if prim in ("float32", "float64"):
        return np.dtype("f8")
    if prim in _STRINGS:
        return np.dtype(object)
    return np.dtype(PRIMITIVES[prim][0])


_REGISTRY: dict[str, MessageType] = {}


def register_message_type(type_name: str, definition: str,
                          columns: Sequence[tuple[str, str]], *, frame_id: str = "",
                          defaults: Mapping[str, float] | None = None,
                          replace: bool = False) -> MessageType:
    """Register a message type so that ``write_flight`` writes it and ``read_flight`` reads it.

    Parameters
    ----------
    type_name : str
        Schema name, ``pkg/msg/Name`` (``taqs_msgs/msg/EkfInnovation``).
    definition : str
        ROS 2 .msg text of the type's own fields; may use ``std_msgs/Header``,
        ``geometry_msgs/Vector3`` (or ``Point``, ``Quaternion``), fixed arrays ``float64[N]``
        and the primitives (``float64``, ``float32``, ``uint8``, ``bool``, ``int32``,
        ``uint32``, ``string``, ...). It must start with ``std_msgs/Header header``.
    columns : sequence of (str, str)
        DataFrame column name -> field path (``"nis"``, ``"innovation.x"``, ``"thrust[2]"``);
        ``header`` is implicit (it gives the time index).
    frame_id : str
        ``header.frame_id`` the writer uses.
    defaults : mapping, optional
        Values the writer puts in fields no column maps (field path -> number).
    replace : bool
        Allow replacing an existing registration with a different one.

    Returns
    -------
    MessageType

    Raises
    ------
    ConfigError
        If the definition does not parse, lacks the header, or a path does not resolve to a
        primitive field, or a different registration of the same name exists.
    """
    name = normalize_type_name(type_name)
    if name.count("/") != 2:
        raise ConfigError(f"message type {type_name!r}: name must be 'pkg/msg/Name'")
    try:
        types = parse_ros2msg(name, definition)
    except ValueError as exc:
        raise ConfigError(f"message type {type_name}: {exc}") from None
    main = types[name]
    if not main.fields or main.fields[0].name != "header" or \
            main.fields[0].type != "std_msgs/msg/Header" or main.fields[0].array is not None:
        raise ConfigError(f"message type {type_name}: first field must be 'std_msgs/Header header'")
    cols = tuple((str(c), str(p)) for c, p in columns)
    names = [c for c, _ in cols]
    if len(set(names)) != len(names):
        raise ConfigError(f"message type {type_name}: duplicate column names")
    leaves: dict[str, LeafSpec] = {}
    for col, path in cols:
        if path.split(".")[0].split("[")[0] == "header":
            raise ConfigError(f"message type {type_name}: column {col}: header is implicit")
        leaf = resolve_path(types, name, path)
        if leaf is None:
            raise ConfigError(f"message type {type_name}: column {col}: no primitive field {path}")
        leaves[path] = leaf
    dflt: list[tuple[str, float]] = []
    for path, value in (defaults or {}).items():
        if resolve_path(types, name, path) is None:
            raise ConfigError(f"message type {type_name}: default for unknown field {path}")
        dflt.append((path, float(value)))
    mt = MessageType(name, definition, cols, frame_id, tuple(dflt), types, leaves)
    old = _REGISTRY.get(name)
    if old is not None and old != mt and not replace:
        raise ConfigError(f"message type {type_name} is already registered differently")
    _REGISTRY[name] = mt
    return mt


def registered_type(type_name: str) -> MessageType | None:
    """The registration of ``type_name`` (any spelling of the name), or None."""
    return _REGISTRY.get(normalize_type_name(type_name))


def registered_types() -> dict[str, MessageType]:
    """A copy of the registry: schema name -> :class:`MessageType`."""
    return dict(_REGISTRY)


def ros2msg_schema_text(mt: MessageType) -> str:
    """The full schema text (own definition plus ``MSG:`` sections) as rosbag2 writes it."""
    out = [mt.definition.rstrip("\n") + "\n"]
    order: list[str] = []

    def visit(t: str) -> None:
        for f in mt.types[t].fields:
            if not f.is_primitive and f.type not in order:
                order.append(f.type)
                visit(f.type)

    visit(mt.name)
    for dep in order:
        body = BUILTIN_DEFINITIONS.get(dep)
        if body is None:
            body = "\n".join(f"{_type_text(f)} {f.name}" for f in mt.types[dep].fields) + "\n"
        out.append("=" * 80 + f"\nMSG: {dep}\n" + body)
    return "".join(out)


def _type_text(f: Field) -> str:
    t = f.type
    if t.count("/") == 2:
        a, _, b = t.split("/")
        t = f"{a}/{b}"
    if f.array is None:
        return t
    return f"{t}[]" if f.array < 0 else f"{t}[{f.array}]"
