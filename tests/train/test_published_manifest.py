"""Published checkpoints carry checksums: a manifest (``SHA256SUMS``) beside them, checked by every loader."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from prism_rl.train.checkpoint import (
    MANIFEST_NAME,
    CheckpointError,
    check_manifest,
    load_encoder,
    load_policy,
    write_manifest,
)

REPO = Path(__file__).resolve().parents[2]
FOLDERS = [REPO / "docs" / "results" / "checkpoints", REPO / "docs" / "results_paper" / "checkpoints"]


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.parent.name)
def test_every_published_checkpoint_is_listed_and_matches(folder):
    if not folder.is_dir():
        pytest.skip("no published checkpoints in this checkout")
    files = sorted(p.name for p in folder.glob("*.pt"))
    listed = [line.split("  ", 1)[1] for line in (folder / MANIFEST_NAME).read_text().splitlines()]
    assert sorted(listed) == files
    assert all(check_manifest(folder / name) for name in files)


def _flip(path: Path, where: float = 0.6) -> None:
    raw = bytearray(path.read_bytes())
    raw[int(len(raw) * where)] ^= 0x01  # one bit, inside the tensor data of the zip
    path.write_bytes(bytes(raw))


def test_flipped_bytes_in_a_published_checkpoint_are_a_checkpoint_error(tmp_path, capsys):
    source = FOLDERS[0]
    if not (source / "height_seed0.pt").is_file():
        pytest.skip("no published checkpoints in this checkout")
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    for name in ("height_seed0.pt", "encoder.pt", MANIFEST_NAME):
        shutil.copy2(source / name, folder / name)
    load_policy(folder / "height_seed0.pt")  # intact: loads
    _flip(folder / "height_seed0.pt")
    with pytest.raises(CheckpointError, match=f"refusing to load {folder / 'height_seed0.pt'}: its sha256 .* differs "
                                              f"from the .* listed in {folder / MANIFEST_NAME}"):
        load_policy(folder / "height_seed0.pt")
    _flip(folder / "encoder.pt")
    with pytest.raises(CheckpointError, match="differs from the"):
        load_encoder(folder / "encoder.pt")

    from prism_rl.eval.cli import eval_main  # the command: refused in the pre-flight

    with pytest.raises(SystemExit) as exit_info:
        eval_main(["variant=height", "seed=0", f"checkpoint={folder / 'height_seed0.pt'}", "episodes=2",
                   f"outputs={tmp_path / 'out'}"])
    assert exit_info.value.code == 2
    assert "prism-eval: error: refusing to load" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_file_the_manifest_does_not_list_and_a_malformed_manifest(tmp_path):
    from prism_rl.io import atomic_torch_save

    atomic_torch_save(tmp_path / "a.pt", {"x": 1})
    write_manifest(tmp_path)
    atomic_torch_save(tmp_path / "b.pt", {"y": 2})  # the user's own file, not listed: not checked
    assert check_manifest(tmp_path / "a.pt") and not check_manifest(tmp_path / "b.pt")
    (tmp_path / MANIFEST_NAME).write_text("not a digest  a.pt\n")
    with pytest.raises(CheckpointError, match=f"refusing to trust {tmp_path / MANIFEST_NAME}: line 1"):
        check_manifest(tmp_path / "a.pt")
