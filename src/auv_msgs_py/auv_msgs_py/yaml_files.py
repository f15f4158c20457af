"""Reading the suite's YAML files (vehicle, disturbances, scenarios, controller, node parameters).

One reader, so that every file gives the same one-line errors: the file, what it was meant to be,
and the first line of the reason (unreadable, not valid YAML, not a text file), raised as the
caller's error class.  libyaml's parser is used when PyYAML has it (the same constructor and
resolver, so the same document; about 5x faster on the commented vehicle file, which every run
loads); a document it rejects is re-read by the pure-Python parser, so error messages read as usual.
"""

from __future__ import annotations

from pathlib import Path

import yaml

__all__ = ['load_yaml', 'parse_yaml']


def parse_yaml(text: str):
    """``yaml.safe_load`` of ``text``, through libyaml when available."""
    loader = getattr(yaml, 'CSafeLoader', None)
    if loader is not None:
        try:
            return yaml.load(text, Loader=loader)
        except yaml.YAMLError:
            pass
    return yaml.safe_load(text)


def load_yaml(path: str | Path, what: str, error: type[Exception] = ValueError):
    """The document in ``path``; any failure raises ``error('<path>: <reason>')`` naming ``what``.

    ``what`` says what the file is for, e.g. ``'vehicle file'``.
    """
    path = Path(path)
    try:
        return parse_yaml(path.read_text())
    except OSError as exc:
        raise error(f'{path}: cannot read {what} ({exc.strerror or exc})') from None
    except UnicodeDecodeError as exc:
        raise error(f'{path}: not a text file (byte {exc.start} is not UTF-8; expected a {what})') from None
    except yaml.YAMLError as exc:
        raise error(f'{path}: not valid YAML ({str(exc).splitlines()[0]}; expected a {what})') from None
