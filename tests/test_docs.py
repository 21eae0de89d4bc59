"""The documentation holds together: ``README.md`` stays short (at most 200 lines) and names the
test command, every ``docs/*.md`` page is linked from it, and every relative markdown link in
the README and the pages points to a file that exists (the ``#anchor`` is not checked).

Reads the markdown files only; needs no data and imports nothing of the library."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
MAX_README_LINES = 200

LINK = re.compile(r"\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
"""An inline markdown link or image, ``[text](target)`` or ``[text](target "title")``; the
text may run over a line break."""
FENCE = re.compile(r"^ *```.*?^ *```", re.MULTILINE | re.DOTALL)
EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.IGNORECASE)
"""A target with a scheme (``https:``, ``mailto:``) is not a relative link."""


def _pages() -> list[Path]:
    return sorted(DOCS.glob("*.md"))


def _relative_links(path: Path) -> list[str]:
    """The relative link targets of a markdown file, outside fenced code, anchors stripped;
    links to an anchor of the same file are left out."""
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    targets = []
    for target in LINK.findall(text):
        if EXTERNAL.match(target) or target.startswith("#"):
            continue
        targets.append(target.split("#", 1)[0])
    return targets


def test_readme_is_short():
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_README_LINES, (
        f"README.md has {lines} lines, more than {MAX_README_LINES}: move detail into docs/"
    )


def test_readme_names_the_test_command():
    assert "bash scripts/test.sh" in README.read_text(encoding="utf-8"), (
        "README.md must name the test command `bash scripts/test.sh`"
    )


def test_there_are_docs_pages():
    assert _pages(), f"no markdown pages in {DOCS}"


def test_relative_links_resolve():
    broken = []
    for path in [README, *_pages()]:
        for target in _relative_links(path):
            if not (path.parent / target).exists():
                broken.append(f"{path.relative_to(ROOT)} -> {target}")
    assert not broken, "relative links to missing files:\n" + "\n".join(broken)


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(ROOT / target).resolve() for target in _relative_links(README)}
    unlinked = [str(p.relative_to(ROOT)) for p in _pages() if p.resolve() not in linked]
    assert not unlinked, f"docs pages not linked from README.md: {unlinked}"


def test_docs_pages_link_back_to_the_readme():
    missing = [
        str(p.relative_to(ROOT))
        for p in _pages()
        if (ROOT / "README.md").resolve()
        not in {(p.parent / t).resolve() for t in _relative_links(p)}
    ]
    assert not missing, f"docs pages without a link back to README.md: {missing}"
