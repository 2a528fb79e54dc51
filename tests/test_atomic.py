"""Atomic writes give a file the permissions of any new file under the umask, and every atomic writer uses them."""

import ast
import os
import stat
from pathlib import Path

import pytest
import torch

from dfnet.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text, create_temp_dir
from dfnet.checkpoint import save_checkpoint

SRC = Path(__file__).resolve().parents[1] / "src" / "dfnet"


@pytest.fixture(params=[0o022, 0o077], ids=["umask022", "umask077"])
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_atomic_writes_get_the_mode_of_a_new_file(tmp_path, umask):
    (tmp_path / "plain.txt").write_text("x")  # what open() gives a new file under this umask
    expected = _mode(tmp_path / "plain.txt")
    assert expected == 0o666 & ~umask
    atomic_write_bytes(tmp_path / "a.bin", b"abc")
    atomic_write_text(tmp_path / "sub" / "b.txt", "text")
    atomic_write_json(tmp_path / "c.json", {"k": 1})
    save_checkpoint(tmp_path / "checkpoint.pt", {"w": torch.zeros(2)})
    modes = {p.name: oct(_mode(p)) for p in tmp_path.rglob("*") if p.is_file()}
    assert modes == dict.fromkeys(("plain.txt", "a.bin", "b.txt", "c.json", "checkpoint.pt"), oct(expected))
    assert not [p for p in tmp_path.rglob(".*")]  # no temp file left behind


def test_rewriting_a_private_file_gives_it_the_new_file_mode(tmp_path, umask):
    path = tmp_path / "config.json"
    path.write_text("{}")
    path.chmod(0o600)
    atomic_write_json(path, {"stage": "nerf"})
    assert _mode(path) == 0o666 & ~umask
    assert path.read_text() == '{\n  "stage": "nerf"\n}\n'


def test_temp_dir_gets_the_mode_of_a_new_folder(tmp_path, umask):
    made = create_temp_dir(tmp_path, "scene.tmp-")
    assert made.parent == tmp_path and made.name.startswith("scene.tmp-") and made.is_dir()
    assert _mode(made) == 0o777 & ~umask
    assert create_temp_dir(tmp_path, "scene.tmp-") != made


def _calls(tree: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            names.add(node.attr)
        elif isinstance(node, ast.Name):
            names.add(node.id)
    return names


def test_every_atomic_writer_uses_the_one_helper():
    """Temp-file-and-rename lives in ``dfnet.atomic``: nothing else makes temp files (``tempfile`` makes them
    0600) and only the synthetic scene writer renames (a whole folder, made with ``create_temp_dir``)."""
    private_temp = {"mkstemp", "mkdtemp", "NamedTemporaryFile", "TemporaryFile", "SpooledTemporaryFile"}
    renames = {"replace", "rename", "renames"}
    rename_allowed = {"atomic.py", "data/synthetic/writer.py"}
    found = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        names = _calls(tree)
        found += [f"{rel}: {n}" for n in sorted(names & private_temp)]
        os_renames = {
            node.attr
            for node in ast.walk(tree)
            if isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in ("os", "shutil")
            and node.attr in renames | {"move"}
        }
        if rel not in rename_allowed:
            found += [f"{rel}: os/shutil.{n}" for n in sorted(os_renames)]
    assert not found, "write through dfnet.atomic instead:\n  " + "\n  ".join(found)
