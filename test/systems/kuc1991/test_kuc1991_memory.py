"""Tests of kuc1991.core.memory: round trip, atomic save, corrupt files, compatibility, kills."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap
import time
import zipfile

import numpy as np
import pytest

from ilc_ros.core import arrayfile as io_module
from ilc_ros.core.errors import MemoryFileError
from ilc_ros.core.joint_space import memory as memory_module
from ilc_ros.core.joint_space.controller import TrialRecord
from ilc_ros.core.joint_space.memory import LearningMemory, load_memory, save_memory
from ilc_ros.core.joint_space.metrics import METRIC_NAMES
from ilc_ros.core.trajectory import Reference
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference

ROOT = Path(__file__).resolve().parents[3]
NAMES = ('joint1', 'joint2', 'joint3')


def small_reference(t_f=0.05, dt=0.005):
    """Sample a short Kuc reference (11 samples)."""
    return sample_reference('kuc1991', t_f, dt)


def fake_record(ref, iteration, seed):
    """Build a TrialRecord with seeded arrays."""
    rng = np.random.default_rng(seed)
    shape = (ref.n_samples, ref.n_joints)
    arrays = {name: rng.normal(size=shape) for name in ('e', 'de', 'H', 'Te', 'T')}
    return TrialRecord(iteration=iteration, **arrays)


def fake_metrics(seed):
    """Seeded per-joint metrics."""
    rng = np.random.default_rng(seed)
    return {name: rng.uniform(0.0, 5.0, 3) for name in METRIC_NAMES}


def filled_memory(n_trials=3, keep_last=0, ref=None):
    """Build a memory with n_trials appended; returns (memory, records, metrics)."""
    ref = small_reference() if ref is None else ref
    mem = LearningMemory.empty(ref, NAMES)
    records, metrics = [], []
    for i in range(1, n_trials + 1):
        rec, met = fake_record(ref, i, 100 + i), fake_metrics(200 + i)
        mem.append(rec, met, rec.H + 1.0, keep_last=keep_last)
        records.append(rec)
        metrics.append(met)
    return mem, records, metrics


def assert_memories_equal(a, b):
    """Every field equal, history arrays equal with the same dtype."""
    np.testing.assert_array_equal(a.H, b.H)
    assert a.iteration == b.iteration and type(b.iteration) is int
    assert a.fingerprint == b.fingerprint and type(b.fingerprint) is str
    assert a.dt == b.dt and type(b.dt) is float
    assert tuple(a.joint_names) == tuple(b.joint_names)
    assert set(a.history) == set(b.history)
    for name, arr in a.history.items():
        np.testing.assert_array_equal(b.history[name], arr, err_msg=name)
        assert b.history[name].dtype == np.asarray(arr).dtype, name


# ----------------------------------------------------------------------------- contents


def test_empty_memory():
    """empty(): H = 0, iteration 1, the reference's fingerprint and dt, empty history."""
    ref = small_reference()
    mem = LearningMemory.empty(ref, list(NAMES))
    np.testing.assert_array_equal(mem.H, np.zeros((ref.n_samples, 3)))
    assert mem.iteration == 1 and mem.n_completed == 0
    assert mem.fingerprint == ref.fingerprint() and mem.dt == ref.dt
    assert mem.joint_names == NAMES
    assert mem.history['H'].shape == (0, ref.n_samples, 3)
    for name in METRIC_NAMES:
        assert mem.history[name].shape == (0, 3)


def test_append_records_trials_and_next_h():
    """Appending adds the trial's H, e, de and metrics, sets H_next and iteration + 1."""
    mem, records, metrics = filled_memory(3)
    assert mem.n_completed == 3 and mem.iteration == 4
    np.testing.assert_array_equal(mem.history['iterations'], [1, 2, 3])
    for name in ('H', 'e', 'de'):
        np.testing.assert_array_equal(mem.history[name],
                                      np.stack([getattr(r, name) for r in records]))
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(mem.history[name], np.stack([m[name] for m in metrics]))
    np.testing.assert_array_equal(mem.H, records[-1].H + 1.0)


def test_append_keep_last_bounds_per_sample_history_keeps_metrics():
    """keep_last = 2: only the last 2 trials' H, e, de; every trial's metrics and number."""
    mem, records, metrics = filled_memory(5, keep_last=2)
    assert mem.n_completed == 5 and mem.iteration == 6
    np.testing.assert_array_equal(mem.history['iterations'], [1, 2, 3, 4, 5])
    for name in ('H', 'e', 'de'):
        assert mem.history[name].shape[0] == 2
        np.testing.assert_array_equal(mem.history[name],
                                      np.stack([getattr(r, name) for r in records[-2:]]))
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(mem.history[name], np.stack([m[name] for m in metrics]))
    unbounded, _, _ = filled_memory(5, keep_last=0)
    assert unbounded.history['H'].shape[0] == 5


# ----------------------------------------------------------------------------- files


def test_save_load_round_trip(tmp_path):
    """load(save(m)) equals m in every field (also for an empty memory)."""
    mem, _, _ = filled_memory(4)
    mem.iteration = 17
    path = tmp_path / 'sub' / 'mem.npz'     # the directory is created
    save_memory(mem, path)
    assert_memories_equal(mem, load_memory(path))
    empty = LearningMemory.empty(small_reference(), NAMES)
    save_memory(empty, path)
    loaded = load_memory(str(path))
    assert_memories_equal(empty, loaded)
    assert loaded.n_completed == 0


def test_loaded_memory_can_grow_and_be_saved_again(tmp_path):
    """A loaded memory accepts append and round-trips again."""
    ref = small_reference()
    mem, _, _ = filled_memory(2, ref=ref)
    path = tmp_path / 'mem.npz'
    save_memory(mem, path)
    loaded = load_memory(path)
    rec = fake_record(ref, loaded.iteration, 7)
    loaded.append(rec, fake_metrics(7), rec.H * 2.0)
    mem.append(rec, fake_metrics(7), rec.H * 2.0)
    save_memory(loaded, path)
    assert_memories_equal(mem, load_memory(path))


def test_save_leaves_no_temp_files(tmp_path):
    """After several saves the directory holds only the memory file."""
    mem, _, _ = filled_memory(2)
    path = tmp_path / 'mem.npz'
    for _ in range(3):
        save_memory(mem, path)
    assert sorted(os.listdir(tmp_path)) == ['mem.npz']


def test_failed_save_keeps_old_file_and_removes_temp(tmp_path, monkeypatch):
    """If writing fails mid-way, the old file is intact and the temp file is gone."""
    old, _, _ = filled_memory(1)
    path = tmp_path / 'mem.npz'
    save_memory(old, path)
    before = path.read_bytes()

    def broken_savez(f, **arrays):
        f.write(b'PK\x03\x04 partial')
        raise OSError('disk full')

    monkeypatch.setattr(io_module.np, 'savez', broken_savez)
    new, _, _ = filled_memory(3)
    with pytest.raises(OSError, match='disk full'):
        save_memory(new, path)
    monkeypatch.undo()
    assert sorted(os.listdir(tmp_path)) == ['mem.npz']
    assert path.read_bytes() == before
    assert_memories_equal(old, load_memory(path))


def test_load_missing_file(tmp_path):
    """A missing file is a MemoryFileError saying so."""
    with pytest.raises(MemoryFileError, match='does not exist'):
        load_memory(tmp_path / 'nope.npz')


def _saved_bytes(tmp_path):
    mem, _, _ = filled_memory(2)
    path = tmp_path / 'mem.npz'
    save_memory(mem, path)
    return mem, path, path.read_bytes()


def _member_data_offsets(path):
    """Byte ranges of each member's stored data (after the local header)."""
    ranges = []
    with zipfile.ZipFile(path) as zf:
        raw = Path(path).read_bytes()
        for info in zf.infolist():
            off = info.header_offset
            name_len = int.from_bytes(raw[off + 26:off + 28], 'little')
            extra_len = int.from_bytes(raw[off + 28:off + 30], 'little')
            start = off + 30 + name_len + extra_len
            ranges.append((info.filename, start, start + info.compress_size))
    return ranges


def test_flipped_byte_in_any_array_is_detected(tmp_path):
    """One flipped byte inside any stored member (header or data) -> MemoryFileError."""
    mem, path, data = _saved_bytes(tmp_path)
    rng = np.random.default_rng(3)
    ranges = _member_data_offsets(path)
    assert {name for name, _, _ in ranges} >= {'H.npy', 'checksum.npy', 'history_e.npy'}
    bad = tmp_path / 'bad.npz'
    for name, start, stop in ranges:
        for pos in {start, stop - 1, int(rng.integers(start, stop))}:
            corrupt = bytearray(data)
            corrupt[pos] ^= 0xFF
            bad.write_bytes(bytes(corrupt))
            with pytest.raises(MemoryFileError):
                load_memory(bad)


def test_flipped_byte_anywhere_is_detected_or_harmless(tmp_path):
    """Seeded flips anywhere: MemoryFileError or (ignored zip metadata) the same memory.

    Never another exception, never different contents.
    """
    mem, path, data = _saved_bytes(tmp_path)
    rng = np.random.default_rng(4)
    entries = _central_directory_entries(data)
    # Positions: seeded random ones, the first central-directory entry and the end record.
    positions = set(rng.integers(0, len(data), 300).tolist())
    positions |= set(range(entries[0], entries[1]))
    positions |= set(range(data.rfind(b'PK\x05\x06'), len(data)))
    bad = tmp_path / 'bad.npz'
    for pos in sorted(positions):
        if _is_cd_version_flag_or_method(data, pos):
            continue     # covered by the test below
        corrupt = bytearray(data)
        corrupt[pos] ^= 0xFF
        bad.write_bytes(bytes(corrupt))
        try:
            loaded = load_memory(bad)
        except MemoryFileError:
            continue
        assert_memories_equal(mem, loaded)


def _central_directory_entries(data):
    pos, out = data.find(b'PK\x01\x02'), []
    while pos >= 0:
        out.append(pos)
        pos = data.find(b'PK\x01\x02', pos + 4)
    return out


def _is_cd_version_flag_or_method(data, pos):
    """Whether pos is the version-needed, flag or method field of a central-directory entry."""
    return any(entry + 6 <= pos < entry + 12 for entry in _central_directory_entries(data))


@pytest.mark.parametrize('field_offset', [6, 8, 10], ids=['version', 'flags', 'method'])
def test_flipped_central_directory_field_is_memory_file_error(tmp_path, field_offset):
    """A flipped central-directory header byte -> MemoryFileError (not NotImplementedError)."""
    _, _, data = _saved_bytes(tmp_path)
    entry = _central_directory_entries(data)[0]
    corrupt = bytearray(data)
    corrupt[entry + field_offset] ^= 0xFF
    bad = tmp_path / 'bad.npz'
    bad.write_bytes(bytes(corrupt))
    with pytest.raises(MemoryFileError):
        load_memory(bad)


@pytest.mark.parametrize('fraction', [0.0, 0.1, 0.5, 0.9, 0.999])
def test_truncated_file(tmp_path, fraction):
    """A file cut anywhere -> MemoryFileError."""
    _, path, data = _saved_bytes(tmp_path)
    path.write_bytes(data[:int(len(data) * fraction)])
    with pytest.raises(MemoryFileError):
        load_memory(path)


@pytest.mark.parametrize('content', [b'', b'hello, not a zip\n', bytes(range(256)) * 8,
                                     b'\x93NUMPY\x01\x00'])
def test_non_npz_file(tmp_path, content):
    """Random bytes, text, an empty file or a bare .npy prefix -> MemoryFileError."""
    path = tmp_path / 'mem.npz'
    path.write_bytes(content)
    with pytest.raises(MemoryFileError):
        load_memory(path)


def test_random_bytes_file(tmp_path):
    """Seeded random bytes -> MemoryFileError."""
    path = tmp_path / 'mem.npz'
    path.write_bytes(np.random.default_rng(5).bytes(4096))
    with pytest.raises(MemoryFileError):
        load_memory(path)


def test_directory_path(tmp_path):
    """A directory is not a memory file."""
    with pytest.raises(MemoryFileError):
        load_memory(tmp_path)


def test_npz_without_memory_fields(tmp_path):
    """A valid npz of other arrays -> MemoryFileError 'not an ilc_ros memory file'."""
    path = tmp_path / 'other.npz'
    np.savez(path, x=np.arange(3), H=np.zeros((11, 3)))
    with pytest.raises(MemoryFileError, match='not an ilc_ros memory file'):
        load_memory(path)


def _write_with_valid_checksum(path, arrays):
    arrays = dict(arrays)
    arrays['checksum'] = np.array(io_module._checksum(arrays))
    np.savez(path, **arrays)


def test_npz_with_checksum_but_missing_field(tmp_path):
    """A self-consistent file lacking H or a history field -> MemoryFileError naming it."""
    mem, _, _ = filled_memory(1)
    arrays = memory_module._arrays_of(mem)
    del arrays['H']
    path = tmp_path / 'a.npz'
    _write_with_valid_checksum(path, arrays)
    with pytest.raises(MemoryFileError, match="'H'"):
        load_memory(path)
    arrays = memory_module._arrays_of(mem)
    del arrays['history_rms_e']
    _write_with_valid_checksum(path, arrays)
    with pytest.raises(MemoryFileError, match='rms_e'):
        load_memory(path)


def test_wrong_format_version_and_non_finite_h(tmp_path):
    """Format 2 or a NaN in H (with a valid checksum) -> MemoryFileError."""
    mem, _, _ = filled_memory(1)
    path = tmp_path / 'a.npz'
    arrays = memory_module._arrays_of(mem)
    arrays['format_version'] = np.array(2)
    _write_with_valid_checksum(path, arrays)
    with pytest.raises(MemoryFileError, match='format 2'):
        load_memory(path)
    arrays = memory_module._arrays_of(mem)
    arrays['H'] = arrays['H'].copy()
    arrays['H'][3, 1] = np.nan
    _write_with_valid_checksum(path, arrays)
    with pytest.raises(MemoryFileError, match='non-finite'):
        load_memory(path)


def test_checksum_mismatch(tmp_path):
    """A well-formed npz whose H was changed after the checksum -> 'checksum mismatch'."""
    mem, _, _ = filled_memory(1)
    arrays = memory_module._arrays_of(mem)
    arrays['checksum'] = np.array(io_module._checksum(arrays))
    arrays['H'] = arrays['H'] + 1e-12
    path = tmp_path / 'a.npz'
    np.savez(path, **arrays)
    with pytest.raises(MemoryFileError, match='checksum mismatch'):
        load_memory(path)


@pytest.mark.parametrize('version', [np.array('one'), np.array([1, 1])], ids=['str', 'vector'])
def test_malformed_format_version(tmp_path, version):
    """A format_version that is not an integer scalar -> MemoryFileError."""
    path = tmp_path / 'a.npz'
    np.savez(path, checksum=np.array('0' * 64), format_version=version)
    with pytest.raises(MemoryFileError):
        load_memory(path)


class _Marker:
    """Unpickling this creates a marker file (it must never happen)."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def test_object_array_is_never_unpickled(tmp_path):
    """An npz holding a pickled object array is refused without running its code."""
    marker = tmp_path / 'unpickled.marker'
    mem, _, _ = filled_memory(1)
    arrays = memory_module._arrays_of(mem)
    obj = np.empty(1, dtype=object)
    obj[0] = _Marker(str(marker))
    arrays['H'] = obj                         # the array a loader must read
    arrays['history_evil'] = obj
    path = tmp_path / 'evil.npz'
    np.savez(path, **arrays)                  # np.savez pickles object arrays
    # Self-check: a pickle-allowing load would run the payload.
    with np.load(path, allow_pickle=True) as npz:
        npz['history_evil']
    assert marker.exists()
    marker.unlink()
    with pytest.raises(MemoryFileError):
        load_memory(path)
    assert not marker.exists()


def test_bare_pickled_object_npy_is_never_unpickled(tmp_path):
    """A .npy (np.save of an object array) renamed .npz is refused without unpickling."""
    marker = tmp_path / 'unpickled.marker'
    obj = np.empty(2, dtype=object)
    obj[0] = _Marker(str(marker))
    path = tmp_path / 'evil.npz'
    with open(path, 'wb') as f:
        np.save(f, obj, allow_pickle=True)
    with pytest.raises(MemoryFileError):
        load_memory(path)
    assert not marker.exists()


# ----------------------------------------------------------------------------- compatibility


def test_check_compatible_accepts_own_experiment():
    """The memory of an experiment is compatible with it."""
    ref = small_reference()
    LearningMemory.empty(ref, NAMES).check_compatible(ref, list(NAMES))


def test_check_compatible_rejects_other_dt():
    """Another sample time -> MemoryFileError naming the sample time."""
    mem = LearningMemory.empty(small_reference(0.05, 0.005), NAMES)
    with pytest.raises(MemoryFileError, match='sample time'):
        mem.check_compatible(small_reference(0.05, 0.01), NAMES)
    with pytest.raises(MemoryFileError, match='sample time'):
        mem.check_compatible(small_reference(0.1, 0.01), NAMES)   # same n_samples


def test_check_compatible_rejects_other_trajectory():
    """Same grid, other q_d -> MemoryFileError naming the trajectory fingerprint."""
    ref = small_reference()
    other = Reference(ref.dt, ref.q + 0.1, ref.dq, ref.ddq)
    mem = LearningMemory.empty(ref, NAMES)
    with pytest.raises(MemoryFileError, match='trajectory fingerprint'):
        mem.check_compatible(other, NAMES)
    with pytest.raises(MemoryFileError, match='H shape'):
        mem.check_compatible(small_reference(0.1, 0.005), NAMES)


def test_check_compatible_rejects_other_joint_names():
    """Other or reordered joint names -> MemoryFileError naming the joints."""
    ref = small_reference()
    mem = LearningMemory.empty(ref, NAMES)
    for names in (('a', 'b', 'c'), ('joint2', 'joint1', 'joint3'), ('joint1', 'joint2')):
        with pytest.raises(MemoryFileError, match='joints'):
            mem.check_compatible(ref, names)


def test_loaded_memory_is_compatible(tmp_path):
    """A saved and reloaded memory is still compatible with its experiment."""
    ref = sample_reference()
    mem = LearningMemory.empty(ref, NAMES)
    save_memory(mem, tmp_path / 'm.npz')
    load_memory(tmp_path / 'm.npz').check_compatible(sample_reference(), NAMES)


# ----------------------------------------------------------------------------- kill test

WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    from ilc_ros.core.joint_space.controller import TrialRecord
    from ilc_ros.core.joint_space.memory import load_memory, save_memory
    from ilc_ros.core.joint_space.metrics import METRIC_NAMES

    path = sys.argv[1]
    mem = load_memory(path)
    shape = mem.H.shape
    print('ready', flush=True)
    while True:
        i = mem.iteration
        rec = TrialRecord(iteration=i, e=np.full(shape, -i, float), de=np.full(shape, 2.0 * i),
                          H=np.full(shape, float(i)), Te=np.zeros(shape), T=np.zeros(shape))
        mem.append(rec, {n: np.full(3, float(i)) for n in METRIC_NAMES},
                   np.full(shape, i + 1.0))
        save_memory(mem, path)
""")


def _check_consistent(mem):
    n = mem.n_completed
    assert mem.iteration == n + 1
    np.testing.assert_array_equal(mem.history['iterations'], np.arange(1, n + 1))
    np.testing.assert_array_equal(mem.H, np.full(mem.H.shape, float(n + 1)))
    if n:
        np.testing.assert_array_equal(mem.history['H'][:, 0, 0], np.arange(1, n + 1))
        np.testing.assert_array_equal(mem.history['rms_e'][:, 2], np.arange(1, n + 1))


def test_sigkill_during_saves_leaves_a_loadable_file(tmp_path):
    """SIGKILL a writer saving in a loop 10 times at seeded moments: the file always loads.

    Each time it is the old or the new version, internally consistent, and never goes back.
    """
    ref = sample_reference('kuc1991', 0.5, 0.005)     # 101 samples: the file grows ~7 kB/trial
    path = tmp_path / 'mem.npz'
    first = LearningMemory.empty(ref, NAMES)
    first.H = np.ones_like(first.H)
    save_memory(first, path)
    script = tmp_path / 'writer.py'
    script.write_text(WRITER)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    rng = np.random.default_rng(6)
    last, start, mid_write = 0, time.monotonic(), 0
    for _ in range(10):
        proc = subprocess.Popen([sys.executable, str(script), str(path)], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            assert proc.stdout.readline().strip() == b'ready', proc.stderr.read()
            time.sleep(float(rng.uniform(0.0, 0.12)))
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
            proc.stdout.close()
            proc.stderr.close()
        assert proc.returncode == -signal.SIGKILL
        # A temp file left behind means the kill landed inside save_memory.
        mid_write += any(p.name.endswith('.tmp') for p in tmp_path.iterdir())
        mem = load_memory(path)
        _check_consistent(mem)
        assert mem.n_completed >= last
        last = mem.n_completed
    assert last >= 10, 'the writer hardly saved: the test did not exercise anything'
    assert mid_write >= 1, 'no kill landed inside a save'
    assert time.monotonic() - start < 10.0
