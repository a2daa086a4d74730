"""The README is a front door and the docs hold together: its length, every link, every
page reachable, every command it shows parsed by the command line."""

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").glob("*.md"))
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path: Path) -> set:
    return {_anchor(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", path.read_text(), re.M)}


def test_the_readme_is_at_most_300_lines():
    assert len(README.read_text().splitlines()) <= 300


@pytest.mark.parametrize("doc", [README, *PAGES], ids=lambda p: p.name)
def test_every_relative_link_resolves(doc):
    for target in LINK.findall(doc.read_text()):
        if re.match(r"[a-z]+://", target) or target.startswith("mailto:"):
            continue
        file, _, anchor = target.partition("#")
        path = (doc.parent / file).resolve() if file else doc
        assert path.exists(), f"{doc.name}: link to {target!r}: no such file"
        if anchor and path.suffix == ".md":
            assert anchor in _anchors(path), f"{doc.name}: link to {target!r}: no such heading"


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(README.parent / t.partition("#")[0]).resolve()
              for t in LINK.findall(README.read_text())}
    assert [p.name for p in PAGES if p.resolve() not in linked] == []
    assert len(PAGES) >= 4


def _readme_commands():
    """The ``cosim ...`` commands the README shows (in backticks), as argument lists."""
    text = README.read_text().replace("\n", " ")
    for cmd in re.findall(r"`((?:python -m )?cosim [^`]+)`", text):
        cmd = re.sub(r"\[[^\]]*\]", "", cmd)           # optional parts in brackets
        args = shlex.split(cmd)
        args = args[args.index("cosim") + 1:]
        if args and not args[0].startswith("-"):
            yield args


@pytest.mark.parametrize("args", list(_readme_commands()), ids=" ".join)
def test_every_command_in_the_readme_parses(args):
    """Each command the README shows is accepted by the command line's parser (what it
    does is tested elsewhere)."""
    from cosim.cli.parser import build_parser
    build_parser().parse_args(args)


def test_the_readme_shows_a_command_for_each_job():
    commands = {args[0] for args in _readme_commands()}
    assert {"design", "build", "simulate", "sweep", "bench"} <= commands


def test_nothing_cites_the_internal_notes():
    for doc in [README, *PAGES]:
        assert not re.search(r"NOTES|\.\./shared", doc.read_text()), doc.name
