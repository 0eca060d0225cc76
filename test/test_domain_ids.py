"""The test runs' domain-id allocator (test/domain_ids.py): disjoint ids, ranges, exhaustion."""

import os
from pathlib import Path
import subprocess
import sys

from conftest import next_domain_id
from domain_ids import DomainAllocator, DomainError, parse_range
import pytest

HERE = Path(__file__).resolve().parent

HOLDER = """
import sys
sys.path.insert(0, {here!r})
from domain_ids import DomainAllocator, parse_range
a = DomainAllocator(parse_range({spec!r}), lock_dir={lock_dir!r}, max_held=64)
print(' '.join(str(a.next_id()) for _ in range({count})), flush=True)
sys.stdin.readline()
"""


def holder(spec, lock_dir, count):
    """Start a process whose allocator takes ``count`` ids; returns (process, its ids)."""
    proc = subprocess.Popen([sys.executable, '-c', HOLDER.format(
        here=str(HERE), spec=spec, lock_dir=str(lock_dir), count=count)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line, 'the holder process printed no ids'
    return proc, [int(x) for x in line.split()]


def stop(proc):
    proc.stdin.close()
    proc.wait(timeout=10)


def test_ranges_parse_and_bad_ones_say_why():
    assert parse_range('20-39') == list(range(20, 40))
    assert parse_range('7') == [7]
    assert parse_range(' 1-3, 10-11,2') == [1, 2, 3, 10, 11]
    for bad, why in (('40-20', 'FIRST <= LAST'), ('x', 'expected ranges'), ('90-120', '101'),
                     ('-3', 'expected ranges'), ('', 'expected ranges')):
        with pytest.raises(DomainError, match=why):
            parse_range(bad)


def test_two_processes_get_disjoint_ids_and_ids_free_at_exit(tmp_path):
    """Another process's allocator never gets an id this one holds; it gets them once it ends."""
    proc, theirs = holder('20-39', tmp_path, 10)
    try:
        mine = DomainAllocator(parse_range('20-39'), lock_dir=str(tmp_path), max_held=64)
        got = [mine.next_id() for _ in range(10)]
        assert len(set(theirs)) == 10 and len(set(got)) == 10
        assert not set(got) & set(theirs)
        assert set(got) | set(theirs) == set(range(20, 40))
        with pytest.raises(DomainError):       # the range is used up
            mine.acquire(timeout=0.0)
    finally:
        stop(proc)
    assert mine.acquire(timeout=5.0) in theirs  # the ended process's locks are gone
    mine.close()


def test_the_range_from_the_environment_is_honoured(tmp_path, monkeypatch):
    monkeypatch.setenv('ILC_TEST_DOMAINS', '55-57')
    monkeypatch.setenv('ILC_TEST_DOMAIN_DIR', str(tmp_path))
    a = DomainAllocator.from_environment(max_held=64)
    assert a.lock_dir == str(tmp_path)
    assert sorted(a.acquire() for _ in range(3)) == [55, 56, 57]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'domain_055.lock', 'domain_056.lock', 'domain_057.lock']
    a.close()


def test_exhaustion_is_one_clear_error(tmp_path):
    """A range another run holds whole: the error names the range, the holder and the remedy."""
    proc, theirs = holder('5-6', tmp_path, 2)
    try:
        a = DomainAllocator(parse_range('5-6'), lock_dir=str(tmp_path), spec='5-6')
        with pytest.raises(DomainError) as err:
            a.next_id(timeout=0.3)
        msg = str(err.value)
        assert 'no free ROS_DOMAIN_ID in ILC_TEST_DOMAINS=5-6' in msg
        assert str(proc.pid) in msg and 'ILC_TEST_DOMAINS=FIRST-LAST' in msg
    finally:
        stop(proc)


def test_a_session_recycles_what_it_holds_past_max_held(tmp_path):
    a = DomainAllocator(parse_range('30-39'), lock_dir=str(tmp_path), max_held=3)
    ids = [a.next_id() for _ in range(7)]
    assert len(set(ids[:3])) == 3 and ids[3:] == ids[:3] + ids[:1]
    assert a.held == ids[:3]
    b = DomainAllocator(parse_range('30-39'), lock_dir=str(tmp_path), max_held=3)
    assert not {b.next_id() for _ in range(3)} & set(ids)
    a.close()
    b.close()


def test_this_session_holds_its_ids(tmp_path):
    """The session's ROS_DOMAIN_ID and next_domain_id() are locked: no other run can take them."""
    session = {int(os.environ['ROS_DOMAIN_ID']), next_domain_id()}
    other = DomainAllocator(sorted(session), max_held=64)
    with pytest.raises(DomainError):
        other.acquire(timeout=0.0)
