"""The bag layer's shared vocabulary: errors, storage ids, message types, type hashes, QoS, what a bag holds.

:class:`BagError` (every bag failure, one line), ``STORAGES``, the message type names and classes, their
RIHS01 type description hashes and ``.msg`` definitions (what a rosbag2 v9 ``metadata.yaml`` and an MCAP
schema record carry), the mapping between rclpy QoS profiles and rosbags' offered-QoS entries,
:class:`TopicInfo` / :class:`BagInfo` and the reader of ``metadata.yaml``.  Used by the writer
(:mod:`auv_msgs_py.bag_write`), the reader (:mod:`auv_msgs_py.bag`), the salvage of damaged storage
(:mod:`auv_msgs_py.bag_salvage`), the recorder node and ``auv-bag``.
"""

from __future__ import annotations

import importlib
import json
import os
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

from auv_msgs_py.inputs import excerpt

__all__ = ['BagError', 'STORAGES', 'MCAP_MAGIC', 'TopicInfo', 'BagInfo', 'normalize_type', 'message_class',
           'type_hash', 'message_definition', 'qos_to_rosbags', 'qos_from_rosbags', 'read_metadata',
           'first_line']

STORAGES = ('mcap', 'sqlite3')
MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(RuntimeError):
    """A bag cannot be written or read; the message is one line naming the bag and the reason."""


# ----------------------------------------------------------------------------------------------
# Types, hashes, QoS


def normalize_type(msgtype: Any) -> str:
    """``'pkg/msg/Name'`` from ``'pkg/msg/Name'``, ``'pkg/Name'`` or an rclpy message class."""
    if isinstance(msgtype, type):
        pkg = msgtype.__module__.split('.')[0]
        return f'{pkg}/msg/{msgtype.__name__}'
    if not isinstance(msgtype, str):
        raise BagError(f'message type must be a string like "nav_msgs/msg/Odometry" or a class, got {excerpt(msgtype)}')
    parts = msgtype.strip('/').split('/')
    if len(parts) == 2 and all(parts):
        return f'{parts[0]}/msg/{parts[1]}'
    if len(parts) == 3 and all(parts) and parts[1] == 'msg':
        return '/'.join(parts)
    raise BagError(f'message type {excerpt(msgtype)} is not of the form "pkg/msg/Name"')


@cache
def message_class(msgtype: str):
    """The rclpy message class of ``'pkg/msg/Name'``."""
    pkg, _, name = normalize_type(msgtype).split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {excerpt(msgtype)} is not installed (no {pkg}.msg.{name})') from None


@lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs() -> list[Path]:
    import sys

    dirs = [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / 'share')
    return dirs


@cache
def _wheel_type_hash(msgtype: str) -> str | None:
    """The RIHS01 hash the installed interface package advertises (``share/<pkg>/msg/<Name>.json``)."""
    pkg, _, name = msgtype.split('/')
    for share in _share_dirs():
        path = share / pkg / 'msg' / f'{name}.json'
        if path.is_file():
            try:
                hashes = json.loads(path.read_text())['type_hashes']
            except (OSError, ValueError, KeyError):
                return None
            for entry in hashes:
                if entry.get('type_name') == msgtype:
                    return entry.get('hash_string')
    return None


@cache
def type_hash(msgtype: str) -> str:
    """RIHS01 type description hash of ``msgtype``: the installed package's, else rosbags' own."""
    msgtype = normalize_type(msgtype)
    found = _wheel_type_hash(msgtype)
    if found:
        return found
    try:
        return _typestore().hash_rihs01(msgtype)
    except Exception as exc:  # rosbags raises its own TypesysError subclasses
        raise BagError(f'no type description for {excerpt(msgtype)}: {exc}') from None


@cache
def message_definition(msgtype: str) -> str:
    """The ``.msg`` definition of ``msgtype`` (with its dependencies) from rosbags' Jazzy type store."""
    try:
        return _typestore().generate_msgdef(msgtype, ros_version=2)[0]
    except Exception as exc:  # noqa: BLE001 - any typestore failure means "unknown type"
        raise BagError(f'no message definition for {excerpt(msgtype)} in the Jazzy type store: {exc}') from None


def _qos_time(duration) -> Any:
    from rosbags.interfaces import QosTime

    ns = int(getattr(duration, 'nanoseconds', 0))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def qos_to_rosbags(profile=None):
    """rosbags ``Qos`` of an rclpy ``QoSProfile`` (``None``: reliable, volatile, keep last 10)."""
    from rclpy.qos import QoSProfile
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

    if profile is None:
        profile = QoSProfile(depth=10)
    if not isinstance(profile, QoSProfile):
        raise BagError(f'qos_profile must be an rclpy QoSProfile, got {excerpt(profile)}')
    return Qos(history=QosHistory[profile.history.name], depth=int(profile.depth),
               reliability=QosReliability[profile.reliability.name],
               durability=QosDurability[profile.durability.name],
               deadline=_qos_time(profile.deadline), lifespan=_qos_time(profile.lifespan),
               liveliness=QosLiveliness[profile.liveliness.name],
               liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def qos_from_rosbags(qos_list) -> Any:
    """An rclpy ``QoSProfile`` that matches the recorded offered profiles (for replay).

    Several publishers may have offered different profiles: replay is reliable only if all
    were, transient local only if all were (what ``ros2 bag play`` does).
    """
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not qos_list:
        return QoSProfile(depth=10)
    reliable = all(q.reliability.name == 'RELIABLE' for q in qos_list)
    transient = all(q.durability.name == 'TRANSIENT_LOCAL' for q in qos_list)
    first = qos_list[0]
    depth = max(1, max(int(q.depth) for q in qos_list))
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_ALL if first.history.name == 'KEEP_ALL' else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)
    if first.deadline.sec or first.deadline.nsec:
        profile.deadline = Duration(seconds=first.deadline.sec, nanoseconds=first.deadline.nsec)
    return profile


# ----------------------------------------------------------------------------------------------
# What a bag holds


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str
    count: int
    qos: list = field(default_factory=list)  # rosbags Qos entries (offered profiles)
    type_hash: str = ''


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds.  ``complete`` is False for a bag whose writer never closed it."""

    path: Path
    storage: str
    complete: bool
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    end_ns: int
    note: str = ''
    custom_data: dict = field(default_factory=dict)  # metadata.yaml's custom_data (strings)
    lost_messages: int = 0  # messages lost in corrupt chunks (recover=True; -1: some, number unknown), or declared

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9 if self.message_count else 0.0


def read_metadata(meta: Path) -> dict:
    """``rosbag2_bagfile_information`` of a ``metadata.yaml`` (the suite's bounded YAML reader)."""
    from auv_msgs_py.yaml_files import load_yaml
    return load_yaml(meta, 'rosbag2 metadata file', BagError)['rosbag2_bagfile_information']


def first_line(exc: BaseException) -> str:
    """An exception in one line: ``'<type>: <first line of its message>'``."""
    text = str(exc).strip().splitlines()
    return f'{type(exc).__name__}: {text[0]}' if text else type(exc).__name__
