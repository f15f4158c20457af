"""Bad input, bounded: the one excerpt of a value in an error message, the one size-capped file reader.

Every error of the suite names the field and the value; a value from a file or a parameter can be
huge (a list of a million numbers, a string of megabytes, the expansion of YAML aliases), so an error
shows :func:`excerpt` of it, never its whole ``repr``: at most :data:`EXCERPT_CHARS` characters, and
how big the value was.  Every input file (a vehicle, scenario, campaign, disturbance or parameters file,
a force table) is read through :func:`read_text` / :func:`read_bytes`, which stop after the file's cap
(``auv-simulate --tau /dev/zero`` read until the kernel killed it at 24 GB) and say so in one line.
"""

from __future__ import annotations

import os
import reprlib
from pathlib import Path

__all__ = ['excerpt', 'read_bytes', 'read_text', 'MAX_DOCUMENT_BYTES', 'MAX_TABLE_BYTES', 'EXCERPT_CHARS',
           'EXCERPT_STRING_CHARS',
           'size_text', 'one_line']

#: Characters of a value shown in an error message (then ``...`` and its size); a string (a file name, a
#: topic) is shown whole up to ``EXCERPT_STRING_CHARS``.
EXCERPT_CHARS = 80
EXCERPT_STRING_CHARS = 300
#: Largest YAML document read (a vehicle, scenario, campaign, disturbance or node parameters file): the
#: shipped ones are below 20 kB; a campaign listing 10 000 goals is about 300 kB.  (Parsing costs about 15 s
#: per million values on the 2-core machine, so the cap also bounds the time a bad file can take.)
MAX_DOCUMENT_BYTES = 1024 * 1024
#: Largest force table (``auv-simulate --tau``): about a million rows, three hours at 100 Hz.
MAX_TABLE_BYTES = 64 * 1024 * 1024
#: Longest one-line error a command prints (a last guard: the excerpts keep messages far shorter).
MAX_LINE_CHARS = 1000

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxfrozenset = _REPR.maxdeque = _REPR.maxarray = 8
_REPR.maxdict = 6
_REPR.maxstring = EXCERPT_STRING_CHARS
_REPR.maxlong = 40
_REPR.maxother = 60


def excerpt(value, limit: int | None = None) -> str:
    """``repr(value)`` when it is short, else its first ``limit`` characters, ``...`` and its size.

    ``limit``: :data:`EXCERPT_CHARS`, or :data:`EXCERPT_STRING_CHARS` for a string.  Bounded in time and
    memory whatever the value (nested containers are walked to depth 3, at most 8 items each, strings in them
    cut too): an error never builds the ``repr`` of a million-element list, or of an alias bomb.
    """
    if limit is None:
        limit = EXCERPT_STRING_CHARS + 2 if isinstance(value, (str, bytes)) else EXCERPT_CHARS
    try:
        text = _REPR.repr(value)
    except Exception:  # noqa: BLE001 - a value whose repr fails is still named
        text = f'<{type(value).__name__}>'
    size = ''
    if isinstance(value, (str, bytes)):
        if len(value) > _REPR.maxstring:
            size = f' ({len(value)} characters)'
    elif isinstance(value, (list, tuple, dict, set, frozenset)):
        if len(value) > _REPR.maxlist:
            size = f' ({len(value)} items)'
    if len(text) > limit:
        text = text[:max(limit - 3, 1)] + '...'
    return text + size


def one_line(message, limit: int = MAX_LINE_CHARS) -> str:
    """The first line of ``message`` (an exception or text), at most ``limit`` characters."""
    text = str(message)
    lines = text.strip().splitlines()
    line = lines[0] if lines else (type(message).__name__ if isinstance(message, BaseException) else '')
    return line if len(line) <= limit else line[:limit - 3] + '...'


def size_text(n: int) -> str:
    """``8 MiB``, ``128 MiB``, ``512 kB``: a byte count for a person."""
    if n >= 1024 * 1024 and n % (1024 * 1024) == 0:
        return f'{n // (1024 * 1024)} MiB'
    if n >= 1024:
        return f'{n / 1024:.0f} kB'
    return f'{n} bytes'


def read_bytes(path: str | os.PathLike, what: str, error: type[Exception] = ValueError,
               limit: int = MAX_DOCUMENT_BYTES) -> bytes:
    """The content of ``path``, at most ``limit`` bytes; else ``error('<path>: ...')`` naming ``what``.

    Reads in blocks and stops one byte past the cap, so a device (``/dev/zero``), a FIFO that never ends
    or a runaway file costs at most ``limit`` bytes of memory.
    """
    path = Path(path)
    try:
        with open(path, 'rb') as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise error(f'{path}: cannot read {what} ({exc.strerror or exc})') from None
    if len(data) > limit:
        raise error(f'{path}: too large for a {what} (more than {size_text(limit)}; is it the right file?)')
    return data


def read_text(path: str | os.PathLike, what: str, error: type[Exception] = ValueError,
              limit: int = MAX_DOCUMENT_BYTES, encoding: str = 'utf-8') -> str:
    """:func:`read_bytes` decoded (``encoding``); a file that is not text is ``error`` naming the byte."""
    data = read_bytes(path, what, error, limit)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(f'{Path(path)}: not a text file (byte {exc.start} is not UTF-8; expected a {what})') from None
