"""durable.py: a replaced file is the old one or the new one, never a part, and nothing is left behind."""
from __future__ import annotations

import pytest

from sugarl_ros.core.durable import write_atomically, write_text_atomically


def test_a_writer_that_fails_halfway_leaves_the_old_file_whole_and_no_temporary_file(tmp_path):
    path = tmp_path / "state.json"
    write_text_atomically(path, "old contents, whole")

    def half_then_fail(f) -> None:
        f.write(b"new contents, ha")
        f.flush()
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        write_atomically(path, half_then_fail)
    assert path.read_text() == "old contents, whole"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"], "the temporary file is gone"
    write_text_atomically(path, "new contents")
    assert path.read_text() == "new contents" and sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]
