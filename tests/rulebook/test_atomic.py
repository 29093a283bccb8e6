"""atomic.py: a target is the old file or the whole new one, never torn, and no temporary is left."""

import pytest

from rulebook.atomic import atomic_path, write_text_atomic


def test_write_makes_folders_and_replaces_the_old_file(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    write_text_atomic(target, "first")
    write_text_atomic(target, "second")
    assert target.read_text() == "second"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]


def test_an_interrupted_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="killed"), atomic_path(target) as tmp:
        tmp.write_text("half of the new")
        assert tmp.parent == target.parent and tmp != target and not tmp.name.endswith(".txt")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_nothing_written_is_an_error_not_an_empty_file(tmp_path):
    """A block that writes nothing must not leave an empty target (os.replace of a missing temporary)."""
    target = tmp_path / "never.txt"
    with pytest.raises(FileNotFoundError), atomic_path(target):
        pass
    assert not target.exists()
