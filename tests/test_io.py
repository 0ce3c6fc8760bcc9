"""Atomic writes: the old file or the whole new one, with the permissions the umask gives."""

from __future__ import annotations

import os
import stat

import pytest

from roadpred import io


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_written_files_honour_the_umask(tmp_path, umask) -> None:
    old = os.umask(umask)
    try:
        assert io.current_umask() == umask
        io.write_json_atomic(tmp_path / "a.json", {"x": 1})
        io.write_bytes_atomic(tmp_path / "sub" / "b.bin", b"\0")
        plain = tmp_path / "plain"
        plain.write_bytes(b"")
    finally:
        os.umask(old)
    want = stat.S_IMODE(plain.stat().st_mode)
    assert want == 0o666 & ~umask
    for p in (tmp_path / "a.json", tmp_path / "sub" / "b.bin"):
        assert stat.S_IMODE(p.stat().st_mode) == want


def test_failed_write_keeps_the_old_file(tmp_path) -> None:
    target = tmp_path / "r.json"
    io.write_json_atomic(target, {"ok": True})

    def boom(p):
        p.write_text("half")
        raise OSError(27, "File too large")

    with pytest.raises(OSError):
        io.write_atomic(target, boom)
    assert target.read_text() == '{\n  "ok": true\n}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]
