"""ROS_DOMAIN_IDs for test runs: a lock-file allocator, so runs at once never share a domain.

Every id has a lock file ``domain_NNN.lock`` in one directory per machine (``ILC_TEST_DOMAIN_DIR``,
default ``/tmp/ilc_ros_domains``: a DDS domain is shared by every user of the machine, while
``$TMPDIR`` may differ from one user or shell to the next). An allocator owns an id while it
holds an exclusive ``flock`` on its file; the kernel drops the lock when the process ends, however
it ends, so no stale lock survives a crash. The ids come from ``ILC_TEST_DOMAINS`` (``20-39``,
``7``, ``20-29,40-49``; default ``1-101``: 0 is everyone's default domain, and above 101 the
ports of a domain run into the kernel's ephemeral ports).

A test session holds at most ``max_held`` ids and hands them out in turn (a fresh id per test
until it holds that many), so runs started together split the range between them, and a
process that a test left behind can only meet its own run's later tests.
"""

import atexit
import os
import time

ENV_RANGE = 'ILC_TEST_DOMAINS'
ENV_DIR = 'ILC_TEST_DOMAIN_DIR'
DEFAULT_RANGE = '1-101'
DEFAULT_DIR = '/tmp/ilc_ros_domains'
HIGHEST = 101


class DomainError(RuntimeError):
    """A bad ``ILC_TEST_DOMAINS``, or no free domain id in it."""


def parse_range(spec):
    """Return the sorted ids of a range spec such as ``'20-39'``, ``'7'`` or ``'1-9,20-29'``."""
    ids = set()
    for part in str(spec).replace(' ', '').split(','):
        lo, sep, hi = part.partition('-')
        try:
            first, last = int(lo), int(hi if sep else lo)
        except ValueError:
            raise DomainError(f'{ENV_RANGE}={spec!r}: expected ranges like 20-39 or 7, '
                              'separated by commas') from None
        if not 0 <= first <= last <= HIGHEST:
            raise DomainError(f'{ENV_RANGE}={spec!r}: {part} must be FIRST-LAST with '
                              f'0 <= FIRST <= LAST <= {HIGHEST}')
        ids.update(range(first, last + 1))
    return sorted(ids)


class DomainAllocator:
    """Domain ids held through lock files (module docstring).

    Parameters
    ----------
    ids : sequence of int
        The ids it may take.
    lock_dir : str, optional
        Directory of the lock files (default ``$ILC_TEST_DOMAIN_DIR``, else
        ``/tmp/ilc_ros_domains``).
    max_held : int
        Most ids it holds at once; :meth:`next_id` recycles them past that.
    spec : str, optional
        How the ids were given, for messages.
    """

    def __init__(self, ids, lock_dir=None, max_held=16, spec=None):
        self.ids = list(ids)
        if not self.ids:
            raise DomainError('no domain ids to allocate from')
        self.spec = spec or f'{self.ids[0]}-{self.ids[-1]}'
        self.lock_dir = lock_dir or os.environ.get(ENV_DIR) or DEFAULT_DIR
        self.max_held = max(1, int(max_held))
        self._fds = {}                       # id -> open lock file (the flock is on it)
        self._turn = 0
        self._start = os.getpid() % len(self.ids)     # spread runs started together
        self._owner = os.getpid()
        atexit.register(self.close)

    @classmethod
    def from_environment(cls, **kwargs):
        """Build the allocator of ``$ILC_TEST_DOMAINS`` (default ``1-101``)."""
        spec = os.environ.get(ENV_RANGE, '').strip() or DEFAULT_RANGE
        return cls(parse_range(spec), spec=spec, **kwargs)

    @property
    def held(self):
        """Return the ids held now, in the order they were taken."""
        return list(self._fds)

    def _path(self, domain):
        return os.path.join(self.lock_dir, f'domain_{domain:03d}.lock')

    def _open_dir(self):
        if not os.path.isdir(self.lock_dir):
            os.makedirs(self.lock_dir, exist_ok=True)
            try:                             # every user's runs lock here
                os.chmod(self.lock_dir, 0o1777)
            except OSError:
                pass

    def _try_lock(self, domain):
        import fcntl
        path = self._path(domain)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except PermissionError:              # another user's file: a read lock fd will do
            fd = os.open(path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        try:                                 # another user's runs may lock it too
            os.fchmod(fd, 0o666)
        except OSError:
            pass
        try:                                 # who holds it, for the exhaustion message
            os.ftruncate(fd, 0)
            os.write(fd, f'{os.getpid()}\n'.encode())
        except OSError:
            pass
        self._fds[domain] = fd
        return True

    def _holders(self):
        pids = set()
        for domain in self.ids:
            try:
                with open(self._path(domain), encoding='ascii') as f:
                    pids.add(f.read().strip())
            except OSError:
                pass
        return ', '.join(sorted(p for p in pids if p)) or 'unknown'

    def acquire(self, timeout=0.0, poll=0.1):
        """Take a free id (held until :meth:`release`, :meth:`close` or the process ends).

        Waits up to ``timeout`` seconds for one to come free; raises :class:`DomainError`
        saying who holds them when none does.
        """
        self._open_dir()
        deadline = time.monotonic() + timeout
        n = len(self.ids)
        while True:
            for i in range(n):
                domain = self.ids[(self._start + i) % n]
                if domain not in self._fds and self._try_lock(domain):
                    self._start = (self._start + i + 1) % n
                    return domain
            if time.monotonic() >= deadline:
                raise DomainError(
                    f'no free ROS_DOMAIN_ID in {ENV_RANGE}={self.spec} ({n} ids, lock files in '
                    f'{self.lock_dir}; held by processes {self._holders()}): other test runs '
                    f'hold them all. Give this run ids of its own with {ENV_RANGE}=FIRST-LAST, '
                    'or wait for the others')
            time.sleep(poll)

    def next_id(self, timeout=0.0):
        """Return an id for the next test (a new one, or a held one past ``max_held``).

        A newly taken id while fewer than ``max_held`` are held and one is free, else the held
        id whose turn it is; waits up to ``timeout`` seconds only while it holds none.
        """
        if len(self._fds) < self.max_held:
            try:
                return self.acquire(timeout=0.0 if self._fds else timeout)
            except DomainError:
                if not self._fds:
                    raise
        held = self.held
        domain = held[self._turn % len(held)]
        self._turn += 1
        return domain

    def release(self, domain):
        """Give an id back."""
        fd = self._fds.pop(domain, None)
        if fd is not None:
            os.close(fd)

    def close(self):
        """Give every id back (in the process that took them only, not in a forked child)."""
        if os.getpid() != self._owner:
            return
        for domain in list(self._fds):
            self.release(domain)


_PROCESS = []


def process_domain_id():
    """Return a domain id of ``$ILC_TEST_DOMAINS`` locked for this process until it ends.

    For scripts outside pytest (the benchmarks): the same id on every call.
    """
    if not _PROCESS:
        allocator = DomainAllocator.from_environment(max_held=1)
        _PROCESS.append((allocator, allocator.acquire(timeout=60.0)))
    return _PROCESS[0][1]
