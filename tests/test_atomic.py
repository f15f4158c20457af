"""auv_msgs_py.atomic's FileSet: a run's files appear together or not at all, and only this run's.

Not a fault test: no full disk, no signals; a writer that leaves no file stands for any failure that
comes to light at the commit.
"""

from __future__ import annotations

import os

import pytest

from auv_msgs_py.atomic import FileSet, WriteError

NAMES = ['fig.png', 'series.npz', 'summary.json']


def _old_run(folder):
    folder.mkdir(exist_ok=True)
    for n in NAMES:
        (folder / n).write_text(f'old {n}')
    (folder / 'notes.txt').write_text('a user file')


def _listing(folder):
    return {p.name: p.read_text() for p in folder.iterdir()}


def test_a_commit_that_fails_on_its_last_file_renames_none_of_them(tmp_path):
    """Every file is known to exist before the first rename: the marker's writer left no file, so the
    new figure and series are not put over the old run's either (no folder of half one run, half another)."""
    _old_run(tmp_path)
    before = _listing(tmp_path)
    fs = FileSet(tmp_path, NAMES)
    fs.write('fig.png', 'new fig')
    fs.write('series.npz', 'new series')
    fs.path('summary.json')                       # asked for, never written
    with pytest.raises(WriteError) as e:
        fs.commit()
    assert e.value.filename == str(tmp_path / 'summary.json') and 'the writer left no file' in str(e.value)
    assert _listing(tmp_path) == before           # the old run whole, no temporary file left


def test_an_exception_in_the_block_keeps_the_previous_run(tmp_path):
    _old_run(tmp_path)
    before = _listing(tmp_path)
    with pytest.raises(RuntimeError):
        with FileSet(tmp_path, NAMES) as fs:
            fs.write('fig.png', 'new fig')
            raise RuntimeError('the figure code failed')
    assert _listing(tmp_path) == before


def test_a_listed_file_this_run_did_not_write_is_removed_and_the_rest_renamed_in_order(tmp_path, monkeypatch):
    """A run without figures into a folder that holds an earlier run's figure: the stale figure goes (it
    belonged to the other run), the user's own file stays, and the marker of completeness comes last."""
    _old_run(tmp_path)
    renamed = []
    real_replace = os.replace
    monkeypatch.setattr(os, 'replace', lambda a, b: (renamed.append(os.path.basename(b)), real_replace(a, b)))
    with FileSet(tmp_path, NAMES) as fs:
        fs.write('summary.json', 'new summary')        # written first, renamed last
        fs.write('series.npz', 'new series')
    assert _listing(tmp_path) == {'series.npz': 'new series', 'summary.json': 'new summary',
                                  'notes.txt': 'a user file'}
    assert renamed == ['series.npz', 'summary.json']
    (tmp_path / 'fig.png').symlink_to(tmp_path / 'gone')            # a dangling link under a listed name too
    with FileSet(tmp_path, NAMES) as fs:
        fs.write('summary.json', 'third')
    assert _listing(tmp_path) == {'summary.json': 'third', 'notes.txt': 'a user file'}
    assert not (tmp_path / 'fig.png').is_symlink()


def test_a_name_not_listed_is_committed_before_the_marker(tmp_path, monkeypatch):
    renamed = []
    real_replace = os.replace
    monkeypatch.setattr(os, 'replace', lambda a, b: (renamed.append(os.path.basename(b)), real_replace(a, b)))
    with FileSet(tmp_path, ['fig.png', 'summary.json']) as fs:
        fs.write('summary.json', 'marker')
        fs.write('extra.csv', 'a,b')
        fs.write('fig.png', 'fig')
    assert renamed == ['fig.png', 'extra.csv', 'summary.json']
    assert _listing(tmp_path) == {'fig.png': 'fig', 'extra.csv': 'a,b', 'summary.json': 'marker'}


def test_commit_is_done_once(tmp_path):
    """An explicit commit inside the block: the block's end does not commit (or fail) again."""
    with FileSet(tmp_path, NAMES) as fs:
        fs.write('summary.json', 'one')
        assert fs.commit() == [tmp_path / 'summary.json']
        assert fs.commit() == []
    assert _listing(tmp_path) == {'summary.json': 'one'}


@pytest.mark.parametrize('content', [[], ['old.txt']])
def test_atomic_directory_refuses_an_existing_folder_before_anything_is_written(tmp_path, content):
    from auv_msgs_py.atomic import atomic_directory
    target = tmp_path / 'bag'
    target.mkdir()
    for n in content:
        (target / n).write_text('old')
    ran = []
    with pytest.raises(WriteError, match='already exists'):
        with atomic_directory(target) as inner:
            ran.append(inner)
    assert not ran and sorted(p.name for p in target.iterdir()) == content
    assert [p.name for p in tmp_path.iterdir()] == ['bag']          # no temporary folder left beside it
