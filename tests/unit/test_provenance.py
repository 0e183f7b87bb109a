"""Which code made a run (shared/eval/provenance.py): the commit of a git checkout, `+dirty` with
uncommitted changes to tracked files, the package's version outside a checkout; and the report's
note when one folder's seeds come from several code versions."""

import json
import shutil
import subprocess

import pytest

from shared.eval import provenance
from shared.eval.provenance import UNRECORDED, code_version, mixed_note, versions_of

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(root, *args):
    return subprocess.run(
        ["git", "-C", str(root), *args], check=True, capture_output=True, text=True
    )


@pytest.fixture
def checkout(tmp_path):
    root = tmp_path / "srrl"
    root.mkdir()
    (root / "pyproject.toml").write_text("[project]\nname = 'srrl'\n")
    _git(root, "init", "-q")
    _git(root, "add", "pyproject.toml")
    who = ["-c", "user.name=t", "-c", "user.email=t@t"]
    _git(root, *who, "commit", "-q", "-m", "first")
    return root


@needs_git
def test_a_checkout_gives_its_commit_and_dirty_when_a_tracked_file_changed(checkout):
    head = _git(checkout, "rev-parse", "HEAD").stdout.strip()
    assert code_version(checkout) == head[:12]
    (checkout / "notes.txt").write_text("untracked files do not count\n")
    assert code_version(checkout) == head[:12]
    (checkout / "pyproject.toml").write_text("[project]\nname = 'srrl'\nversion = '2'\n")
    assert code_version(checkout) == head[:12] + "+dirty"


@needs_git
def test_a_folder_inside_another_repository_is_not_that_repositorys_code(checkout):
    site = checkout / "venv" / "site-packages"  # an installed wheel inside some repository
    site.mkdir(parents=True)
    assert code_version(site).startswith("srrl ")


def test_without_git_the_installed_version(tmp_path, monkeypatch):
    monkeypatch.setattr(provenance, "_git", lambda root, *args: None)
    assert code_version(tmp_path).startswith("srrl ")


def _done(root, run, seed, **data):
    folder = root / run / f"seed-{seed}"
    folder.mkdir(parents=True)
    (folder / "done.json").write_text(json.dumps({"name": run, "seed": seed, **data}))
    return folder / "done.json"


def test_the_report_names_each_code_version_and_its_runs(tmp_path):
    files = [
        _done(tmp_path, "sac", 0, code=["aaaaaaaaaaaa"]),
        _done(tmp_path, "sac", 1, code=["bbbbbbbbbbbb"]),
        _done(tmp_path, "dredq", 0),  # written before versions were noted
        tmp_path / "missing" / "seed-0" / "done.json",
    ]
    found = versions_of(files)
    assert found == {
        "aaaaaaaaaaaa": ["sac/seed-0"],
        "bbbbbbbbbbbb": ["sac/seed-1"],
        UNRECORDED: ["dredq/seed-0"],
    }
    note = mixed_note(found)
    assert "3 code versions" in note and "bbbbbbbbbbbb (sac/seed-1)" in note
    assert mixed_note({"aaaaaaaaaaaa": ["sac/seed-0", "sac/seed-1"]}) is None
