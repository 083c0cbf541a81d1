import pytest

from uda_ros.io.atomic import atomic_path


def test_file_appears_only_on_success(tmp_path):
    final = tmp_path / "out.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(final) as tmp:
            tmp.write_text("partial")
            assert not final.exists()
            raise RuntimeError("interrupted")
    assert not final.exists() and list(tmp_path.iterdir()) == []
    with atomic_path(final) as tmp:
        tmp.write_text("done")
    assert final.read_text() == "done" and list(tmp_path.iterdir()) == [final]


def test_directory_replaces_old_output_whole(tmp_path):
    final = tmp_path / "bag"
    final.mkdir()
    (final / "old.mcap").write_text("old")
    with atomic_path(final) as tmp:
        tmp.mkdir()
        (tmp / "new.mcap").write_text("new")
    assert [p.name for p in final.iterdir()] == ["new.mcap"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_nothing_written_is_an_error(tmp_path):
    with pytest.raises(RuntimeError, match="nothing was written"):
        with atomic_path(tmp_path / "x"):
            pass
    assert not (tmp_path / "x").exists()
