"""The documentation holds together: relative links resolve and docs/CONTRACT.md is the shared contract."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_CONTRACT = ROOT.parent / "shared" / "CONTRACT.md"
#: [text](target) outside code spans; the target up to a space, a title or the closing parenthesis.
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)[^)]*\)")


def _markdown_files() -> list[Path]:
    """README.md and docs/, less the report.md of committed runs: tool output whose figures were not all kept."""
    docs = [p for p in sorted((ROOT / "docs").rglob("*.md")) if not (p.parent / "report.json").exists()]
    return [ROOT / "README.md", *docs]


def _links(text: str) -> list[str]:
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    return LINK.findall(text)


def _anchors(md: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"```.*?```", "", md.read_text(), flags=re.S)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
            for h in re.findall(r"^#{1,6}\s+(.*)$", text, flags=re.M)}


def test_every_relative_link_in_the_readme_and_docs_resolves():
    broken = []
    for md in _markdown_files():
        for target in _links(md.read_text()):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):
                continue
            path, _, anchor = target.partition("#")
            file = md.parent / path if path else md
            if not file.exists() or (anchor and file.suffix == ".md" and anchor not in _anchors(file)):
                broken.append(f"{md.relative_to(ROOT)}: {target}")
    assert not broken, "\n".join(broken)


def test_the_link_check_reads_links_and_anchors(tmp_path):
    assert _links("see [a](docs/nowhere.md#x), `[b](c)` and [web](https://x.org)") == ["docs/nowhere.md#x",
                                                                                       "https://x.org"]
    md = tmp_path / "a.md"
    md.write_text("# Vote weight (`vote_weight`, default `rays`)\n```\n# not a heading\n```\n")
    assert _anchors(md) == {"vote-weight-vote_weight-default-rays"}


@pytest.mark.skipif(not SHARED_CONTRACT.is_file(), reason=f"no shared contract at {SHARED_CONTRACT}")
def test_docs_contract_is_the_shared_contract_byte_for_byte():
    assert (ROOT / "docs" / "CONTRACT.md").read_bytes() == SHARED_CONTRACT.read_bytes()
