"""Reading the suite's YAML files (vehicle, disturbances, scenarios, campaigns, controller, node parameters,
bag metadata): one bounded loader.

One reader, so that every file gives the same one-line errors: the file, what it was meant to be,
and the first line of the reason (unreadable, not valid YAML, not a text file, too large), raised as the
caller's error class.  The loader is bounded (issue 22): the file is read through
``auv_msgs_py.inputs.read_text`` (at most ``MAX_DOCUMENT_BYTES``); a document whose aliases expand it
beyond :data:`MAX_NODES` values (a "billion laughs" alias bomb: a few hundred bytes that expand to
gigabytes when printed or serialised) or that refers to itself is refused before anything is built from
it; a mapping that gives one key twice is refused (YAML requires unique keys; PyYAML silently kept the
last one, so a scenario's second ``goal:`` replaced the first without a word).

libyaml's parser is used when PyYAML has it (the same constructor and resolver, so the same document;
about 5x faster on the commented vehicle file, which every run loads); a document it rejects is re-read
by the pure-Python parser, so error messages read as usual.
"""

from __future__ import annotations

from pathlib import Path

import yaml
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from auv_msgs_py.inputs import MAX_DOCUMENT_BYTES, excerpt, read_text

__all__ = ['load_yaml', 'parse_yaml', 'YAMLLimitError', 'MAX_NODES']

#: Most values (scalars, lists, mappings) a document may hold once its aliases are expanded (a document of
#: ``MAX_DOCUMENT_BYTES`` holds at most about this many without aliases).
MAX_NODES = 500_000
_MERGE = 'tag:yaml.org,2002:merge'


class YAMLLimitError(yaml.YAMLError):
    """A document the bounded loader refuses (aliases that expand too far, a key given twice): one line."""


class _Unique:
    """Constructor mix-in: a mapping that gives one key twice is an error (merge keys ``<<`` may be overridden)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE:
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue                    # the base constructor reports an unhashable key
                line = key_node.start_mark.line + 1 if key_node.start_mark is not None else '?'
                if key in seen:
                    raise YAMLLimitError(f'key {excerpt(key)} given twice, on lines {seen[key]} and {line}: '
                                         'YAML keys must be unique')
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


class _SafeLoader(_Unique, yaml.SafeLoader):
    pass


_CSafe = getattr(yaml, 'CSafeLoader', None)
_CLoader = type('_CSafeLoader', (_Unique, _CSafe), {}) if _CSafe is not None else None


def _check_expansion(root, limit: int = MAX_NODES) -> None:
    """Refuse a node graph whose aliases expand it beyond ``limit`` values, or that contains itself.

    Counted on the composed graph (an alias is a shared node), memoised per node, so an alias bomb is
    measured in the time of its few distinct nodes, never expanded."""
    size: dict[int, int] = {}
    open_: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, closing = stack.pop()
        key = id(node)
        if isinstance(node, ScalarNode):
            size[key] = 1
            continue
        children = node.value if isinstance(node, SequenceNode) else [n for pair in node.value for n in pair]
        if not closing:
            if key in size:
                continue
            open_.add(key)
            stack.append((node, True))
            for child in children:
                if id(child) in open_:
                    raise YAMLLimitError('an alias refers to the node that contains it: a recursive document')
                if id(child) not in size:
                    stack.append((child, False))
            continue
        open_.discard(key)
        total = 1 + sum(size[id(c)] for c in children)
        if total > limit:
            raise YAMLLimitError(f'more than {limit} values once its aliases are expanded, the limit of a document')
        size[key] = total


def _load(text: str, loader_cls):
    loader = loader_cls(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def parse_yaml(text: str):
    """``yaml.safe_load`` of ``text``, bounded (module docstring), through libyaml when available.

    Raises ``yaml.YAMLError`` (:class:`YAMLLimitError` for what the bounds refuse)."""
    if _CLoader is not None:
        try:
            return _load(text, _CLoader)
        except YAMLLimitError:
            raise
        except yaml.YAMLError:
            pass
    return _load(text, _SafeLoader)


def load_yaml(path: str | Path, what: str, error: type[Exception] = ValueError, *,
              limit: int = MAX_DOCUMENT_BYTES):
    """The document in ``path``; any failure raises ``error('<path>: <reason>')`` naming ``what``.

    ``what`` says what the file is for, e.g. ``'vehicle file'``; ``limit``: the largest file read [bytes].
    """
    path = Path(path)
    text = read_text(path, what, error, limit)
    try:
        return parse_yaml(text)
    except yaml.YAMLError as exc:
        raise error(f'{path}: not valid YAML ({str(exc).strip().splitlines()[0]}; expected a {what})') from None
