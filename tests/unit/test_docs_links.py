"""Every relative link in the README and docs/ names a file of the repo (figures included:
a `.gitignore` rule once kept three of them out while the pages still showed them)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def _targets(page: Path) -> list[str]:
    out = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL or an anchor on the page
        out.append(target.split("#", 1)[0])
    return out


def test_every_relative_link_names_an_existing_file():
    missing = [
        f"{page.relative_to(ROOT)} → {target}"
        for page in _pages()
        for target in _targets(page)
        if not (page.parent / target).exists()
    ]
    assert not missing, missing


def test_linked_files_are_not_ignored_by_git():
    """A linked figure that git ignores exists here but not in a clone."""
    linked = sorted(
        {
            str((page.parent / t).resolve().relative_to(ROOT))
            for page in _pages()
            for t in _targets(page)
            if (page.parent / t).resolve().is_relative_to(ROOT)
        }
    )
    assert linked, "no relative links found: the pattern no longer matches the pages"
    ignored = subprocess.run(
        ["git", "check-ignore", "--no-index", *linked],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    if ignored.returncode == 128:
        pytest.skip("not a git checkout (an sdist): no .gitignore to check against")
    assert ignored.stdout.strip() == "", ignored.stdout
