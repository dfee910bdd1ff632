"""A fresh clone shows the README whole (issue 24): every image and file it links is in git."""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _tracked() -> set[str]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return set(out.splitlines())


def _local_links(text: str) -> list[str]:
    return [m for m in LINK.findall(text) if not re.match(r"[a-z]+:", m) and not m.startswith("#")]


def test_every_file_the_readme_links_is_tracked():
    tracked = _tracked()
    links = _local_links((ROOT / "README.md").read_text())
    images = [link for link in links if link.endswith((".png", ".svg", ".gif", ".jpg"))]
    assert len(images) >= 10, "the README shows its figures"
    missing = [link for link in links if link.split("#")[0] not in tracked]
    assert not missing, f"linked from README.md but not in git: {missing}"


def test_the_link_check_sees_a_missing_file():
    """The check fails on a link to a file git does not have (and ignores web links and anchors)."""
    text = "![a](docs/figures/none_such.png) [b](https://example.org/x.png) [c](#speed) ![d](docs/figures/grasp.png)"
    links = _local_links(text)
    assert links == ["docs/figures/none_such.png", "docs/figures/grasp.png"]
    tracked = _tracked()
    assert [link for link in links if link not in tracked] == ["docs/figures/none_such.png"]
