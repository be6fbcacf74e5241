"""Message types of the environment: classes, rosbag2 schema text, type hashes.

Everything here reads the ament index of the running environment (the ROS 2
wheels install ``share/<pkg>/msg/*.msg`` and ``*.json`` into the prefix), so
any message type present in the environment can be recorded and replayed.
"""
import functools
import importlib
import json
import os
import re
from typing import Any

from cm_base.rosenv import ensure_ament_prefix_path

SEPARATOR = '=' * 80

# Field types that are not messages (ROS 2 .msg primitive types).
PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))

# The type token at the start of a .msg line: "pkg/Type[] name", "Type name",
# "float64[3] x". Same rule rosbag2's LocalMessageDefinitionSource applies
# (rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp).
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([A-Za-z0-9_/]+)(?:\[[^\]]*\])?\s+')


class UnknownTypeError(LookupError):
    """A message type is not installed in this environment (one-line text)."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """Split ``'pkg/msg/Type'`` or ``'pkg/Type'`` into ``('pkg', 'msg', 'Type')``."""
    parts = type_name.strip().split('/')
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    if len(parts) == 3 and parts[1] in ('msg', 'srv', 'action'):
        return parts[0], parts[1], parts[2]
    raise UnknownTypeError(f'not a ROS message type name: {type_name!r}')


def full_type_name(type_name: str) -> str:
    """Return the ``'pkg/msg/Type'`` form of a type name."""
    pkg, ns, name = split_type(type_name)
    return f'{pkg}/{ns}/{name}'


@functools.lru_cache(maxsize=None)
def message_class(type_name: str) -> type:
    """Return the Python class of a message type, e.g. ``std_msgs/msg/Float64MultiArray``."""
    pkg, ns, name = split_type(type_name)
    try:
        cls: type = getattr(importlib.import_module(f'{pkg}.{ns}'), name)
    except (ImportError, AttributeError):
        raise UnknownTypeError(f'message type {pkg}/{ns}/{name} is not installed here') from None
    return cls


def type_name_of(msg_or_class: Any) -> str:
    """Return the ``'pkg/msg/Type'`` of a message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    pkg = cls.__module__.split('.')[0]
    return f'{pkg}/msg/{cls.__name__}'


def _share_file(pkg: str, ns: str, name: str, ext: str) -> str:
    ensure_ament_prefix_path()
    from ament_index_python.packages import (PackageNotFoundError,
                                             get_package_share_directory)
    try:
        share = get_package_share_directory(pkg)
    except PackageNotFoundError:
        raise UnknownTypeError(f'package {pkg} is not in the ament index') from None
    path = os.path.join(share, ns, name + ext)
    if not os.path.isfile(path):
        raise UnknownTypeError(f'no {ns}/{name}{ext} in package {pkg}')
    return path


def _msg_dependencies(text: str, pkg: str) -> list[str]:
    """Return the message types a .msg text refers to, as ``pkg/Type``, sorted.

    Sorted as rosbag2's std::set.
    """
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        token = match.group(1)
        if token in PRIMITIVE_TYPES:
            continue
        deps.add(token if '/' in token else f'{pkg}/{token}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Return the ``ros2msg`` schema text rosbag2 stores for a type (ARCHITECTURE §8).

    The type's .msg text, then for each dependency, depth-first and each only
    once: a newline, a line of 80 ``=``, ``MSG: pkg/Type``, and its .msg text.
    """
    seen: set[str] = set()

    def expand(pkg: str, ns: str, name: str) -> str:
        with open(_share_file(pkg, ns, name, '.msg'), encoding='utf-8') as f:
            text = f.read()
        out = [text]
        for dep in _msg_dependencies(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dns, dname = split_type(dep)
            out.append(f'\n{SEPARATOR}\nMSG: {dep}\n')
            out.append(expand(dpkg, dns, dname))
        return ''.join(out)

    return expand(*split_type(type_name))


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """Return the RIHS01 type hash of a type from its ``share/<pkg>/msg/<Type>.json`` ('' if absent)."""
    full = full_type_name(type_name)
    pkg, ns, name = split_type(type_name)
    try:
        with open(_share_file(pkg, ns, name, '.json'), encoding='utf-8') as f:
            hashes = json.load(f).get('type_hashes', [])
    except (UnknownTypeError, OSError, ValueError):
        return ''
    for entry in hashes:
        if entry.get('type_name') == full:
            found: str = entry.get('hash_string', '')
            return found
    return ''
