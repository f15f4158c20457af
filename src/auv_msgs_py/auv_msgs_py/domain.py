"""ROS domain ids for runs that must not see each other (docs/TOOLCHAIN.md, "Isolation that works").

Two DDS participants meet when they share a ``ROS_DOMAIN_ID`` and discovery reaches them.  A run that
must be alone (a mission, a test process) claims a domain id with :func:`claim_domain_id`: an
exclusive ``flock`` on ``<tmp>/auv-se3-ros-domain-<id>.lock``, held for the life of the claim (the
process), so two claimants on one machine never get the same id; with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (:func:`isolation_environment`) no other machine reaches
it either.  The lock file names the holder (pid and what it is), so a refused claim says who has it.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

from auv_msgs_py.inputs import excerpt

__all__ = ['DomainClaim', 'DomainInUse', 'claim_domain_id', 'isolation_environment', 'PRIVATE_RANGE',
           'MAX_DOMAIN_ID']

#: Ids handed out for private runs (0 is every ROS user's default; Fast DDS's default port mapping
#: keeps ids up to 101 clear of the ephemeral ports on Linux).
PRIVATE_RANGE = (1, 101)
#: Largest valid ROS domain id (REP / rmw: 0-232).
MAX_DOMAIN_ID = 232


class DomainInUse(RuntimeError):
    """The domain id asked for is held by another process on this machine."""


class DomainClaim:
    """A claimed domain id: :attr:`domain_id`; the claim lasts until :meth:`release` (or process exit)."""

    def __init__(self, domain_id: int, handle):
        self.domain_id = domain_id
        self._handle = handle

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()          # closing the file drops the flock
            self._handle = None

    @property
    def held(self) -> bool:
        return self._handle is not None

    def __enter__(self) -> DomainClaim:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __repr__(self) -> str:
        return f'DomainClaim({self.domain_id}, held={self.held})'


def _lock_path(domain: int) -> Path:
    return Path(tempfile.gettempdir()) / f'auv-se3-ros-domain-{domain}.lock'


def _try_lock(domain: int, holder: str):
    """The open, locked lock file of ``domain`` (holder written into it), or ``(None, who holds it)``."""
    f = open(_lock_path(domain), 'a+')
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        who = f.read().strip()
        f.close()
        return None, who
    f.seek(0)
    f.truncate()
    f.write(f'{holder} (pid {os.getpid()})\n')
    f.flush()
    return f, ''


def claim_domain_id(domain: int | None = None, *, first: int = PRIVATE_RANGE[0], last: int = PRIVATE_RANGE[1],
                    holder: str = 'auv-se3') -> DomainClaim:
    """Claim ``domain`` exactly (:class:`DomainInUse` if another process of this machine holds it), or
    with ``domain=None`` a free id in ``[first, last]`` (searched from ``pid % span`` so concurrent
    claimants rarely contend; ``RuntimeError`` when all are taken).  ``holder`` says who claims it (shown
    to a refused claimant)."""
    if domain is not None:
        if isinstance(domain, bool) or not isinstance(domain, int) or not 0 <= domain <= MAX_DOMAIN_ID:
            raise ValueError(f'domain id: must be an integer in [0, {MAX_DOMAIN_ID}], got {excerpt(domain)}')
        handle, who = _try_lock(domain, holder)
        if handle is None:
            raise DomainInUse(f'ROS domain {domain} is in use by {who or "another process"} on this machine')
        return DomainClaim(domain, handle)
    span = last - first + 1
    start = os.getpid() % span
    for k in range(span):
        candidate = first + (start + k) % span
        handle, _ = _try_lock(candidate, holder)
        if handle is not None:
            return DomainClaim(candidate, handle)
    raise RuntimeError(f'every ROS domain id in [{first}, {last}] is claimed by another process')


def isolation_environment(domain_id: int, localhost: bool = True) -> dict[str, str]:
    """The environment variables that put a process (and its children) on ``domain_id``; with
    ``localhost``, discovery stays on this machine."""
    env = {'ROS_DOMAIN_ID': str(int(domain_id))}
    if localhost:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env
