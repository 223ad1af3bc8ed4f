"""Every relative link in the Markdown documentation resolves: to an existing file and, for ``#anchor`` links
into a Markdown file, to one of its headings (GitHub's slugs)."""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = sorted(
    {ROOT / "README.md", ROOT / "CONTRIBUTING.md", ROOT / "benchmarks" / "RESULTS.md", *(ROOT / "docs").glob("*.md")}
)

_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
_CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1")
_INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*(<[^>]*>|[^\s)]+)(?:\s+[\"'(][^)]*)?\)")
_REFERENCE_DEFINITION = re.compile(r"^ {0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)")
_HEADING = re.compile(r"^ {0,3}#{1,6}\s+(.*?)\s*#*\s*$")
_EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")  # http:, https:, mailto:, ...


def _prose_lines(text: str, blank_code_spans: bool = True) -> list[tuple[int, str]]:
    """The lines outside fenced code blocks, numbered from 1, their code spans blanked unless told not to."""
    lines, fence = [], None
    for number, line in enumerate(text.splitlines(), start=1):
        opening = _FENCE.match(line)
        if fence is None and opening:
            fence = opening.group(1)[0]
            continue
        if fence is not None:
            if opening and opening.group(1)[0] == fence:
                fence = None
            continue
        if blank_code_spans:
            line = _CODE_SPAN.sub(lambda span: " " * len(span.group(0)), line)
        lines.append((number, line))
    return lines


def links(text: str) -> list[tuple[int, str]]:
    """(line, target) of every inline link, image and reference definition outside code."""
    found = []
    for number, line in _prose_lines(text):
        targets = [match.group(1) for match in _INLINE_LINK.finditer(line)]
        definition = _REFERENCE_DEFINITION.match(line)
        if definition:
            targets.append(definition.group(1))
        found.extend((number, target.strip("<>")) for target in targets)
    return found


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: markup dropped, lower case, punctuation removed, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text stays, its target goes
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").lower()
    kept = "".join(c for c in text if c in " -_" or unicodedata.category(c)[0] in "LNM")
    return kept.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a Markdown file's headings, repeated headings numbered as GitHub numbers them."""
    seen: dict[str, int] = {}
    result = set()
    for _, line in _prose_lines(path.read_text(encoding="utf-8"), blank_code_spans=False):
        heading = _HEADING.match(line)
        if not heading:
            continue
        slug = github_slug(heading.group(1))
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        result.add(slug if count == 0 else f"{slug}-{count}")
    return result


def broken_links(path: Path) -> list[str]:
    """One line per relative link of ``path`` that does not resolve."""
    problems = []
    for number, target in links(path.read_text(encoding="utf-8")):
        if _EXTERNAL.match(target):
            continue
        file_part, _, anchor = target.partition("#")
        resolved = (path.parent / file_part).resolve() if file_part else path
        where = f"{path.name}:{number}: {target}"
        if not resolved.exists():
            problems.append(f"{where}: no file {resolved}")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            problems.append(f"{where}: no heading #{anchor} in {resolved.name}")
    return problems


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda path: str(path.relative_to(ROOT)))
def test_every_relative_link_resolves(document):
    assert document.exists(), f"{document.relative_to(ROOT)} is missing"
    assert broken_links(document) == []


def test_the_checker_reports_a_missing_file_and_a_missing_heading(tmp_path):
    other = "# Other page\n\n## The world, ideal & realistic\n## On `a_task`\n"
    (tmp_path / "other.md").write_text(other, encoding="utf-8")
    tmp_path = tmp_path.resolve()
    page = tmp_path / "page.md"
    page.write_text(
        "# Page\n\n"
        "[fine](other.md) [fine too](other.md#the-world-ideal--realistic) [here](#page) [code](other.md#on-a_task)\n"
        "[gone](missing.md) and ![gone too](img/none.png)\n"
        "[no such heading](other.md#the-world)\n"
        "[ext](https://example.org/missing.md) `[in code](missing.md)`\n"
        "```\n[in a block](missing.md)\n```\n"
        "[ref]: nowhere/file.md\n",
        encoding="utf-8",
    )
    assert broken_links(page) == [
        f"page.md:4: missing.md: no file {tmp_path / 'missing.md'}",
        f"page.md:4: img/none.png: no file {tmp_path / 'img' / 'none.png'}",
        "page.md:5: other.md#the-world: no heading #the-world in other.md",
        f"page.md:10: nowhere/file.md: no file {tmp_path / 'nowhere' / 'file.md'}",
    ]


def test_github_slugs():
    assert github_slug("Clusters and Monte Carlo") == "clusters-and-monte-carlo"
    assert github_slug("`pd-max`: the best PD") == "pd-max-the-best-pd"
    assert github_slug("Inputs, outputs, locks (Ctrl-C)") == "inputs-outputs-locks-ctrl-c"
    assert github_slug("The world's step: 125 µs") == "the-worlds-step-125-µs"
