"""Output folders are checked before any work: missing, under a regular file, or fine — and
the check itself leaves nothing behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handteach.paths import UnwritableFolderError, check_writable_folder


def _tree(root: Path) -> set[Path]:
    return set(root.rglob("*"))


@pytest.mark.parametrize("seed", range(4))
def test_folders_are_judged_without_creating_anything(tmp_path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    depth = int(rng.integers(1, 5))
    parts = [f"d{int(rng.integers(0, 1000))}" for _ in range(depth)]
    regular = tmp_path / "a-file"
    regular.write_text("x")
    before = _tree(tmp_path)

    missing = tmp_path.joinpath(*parts)
    assert check_writable_folder(missing, create=True) == missing     # can be made: fine
    with pytest.raises(UnwritableFolderError, match=f"folder {missing} does not exist"):
        check_writable_folder(missing)
    under_file = regular.joinpath(*parts)
    with pytest.raises(UnwritableFolderError, match="a-file is a file, not a folder"):
        check_writable_folder(under_file, create=True)
    with pytest.raises(UnwritableFolderError, match="is not a folder"):
        check_writable_folder(regular)
    assert check_writable_folder(tmp_path) == tmp_path
    assert _tree(tmp_path) == before, "the check created or left files"
