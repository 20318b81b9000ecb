"""The docs: the CLI reference is current, every link and anchor resolves, the README's commands."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from benchmarks.tables import render
from sonarcal.cli.reference import cli_reference
from tests.conftest import REPO

DOCS = REPO / "docs"
PAGES = [REPO / "README.md", REPO / "data_samples" / "README.md", *sorted(DOCS.glob("*.md"))]
DEMO_COMMAND = "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && sonarcal demo"


def _modulo_typer_rendering(text: str) -> str:
    """The reference without what typer versions render differently: the value part of an option
    (``<int range>`` / ``INTEGER RANGE``) and the case, braces and ellipses (``SAMPLES.npz...`` /
    ``SAMPLES.NPZ......``) of the usage line's arguments."""
    text = re.sub(r"^\| `((?:-{1,2}[\w-]+(?:, )?)+) [^`]*`", r"| `\1`", text, flags=re.M)
    return re.sub(
        r"^sonarcal \w+ \[OPTIONS\].*$",
        lambda m: re.sub(r"\.{3,}", "...", re.sub(r"[{}]", "", m[0])).upper(),
        text,
        flags=re.M,
    )


def test_cli_reference_is_current() -> None:
    """docs/cli.md is what the current typer renders (made with typer >= 0.29, which writes
    ``<path>``); an older typer renders values and usage otherwise: there, the rest is compared."""
    committed, generated = (DOCS / "cli.md").read_text(), cli_reference()
    stale = "docs/cli.md is stale: run `python -m sonarcal.cli.reference docs/cli.md`"
    if "<path>" in generated:
        assert committed == generated, stale
    else:
        assert _modulo_typer_rendering(committed) == _modulo_typer_rendering(generated), stale


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {_slug(m) for m in re.findall(r"^#+ (.+)$", text, flags=re.M)}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_and_anchor_resolves(page: Path) -> None:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    for link in links:
        if re.match(r"[a-z]+://", link):
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        assert path.exists(), f"{page.name}: {link}"
        if anchor:
            assert anchor in _anchors(path), f"{page.name}: {link} (no such heading)"


def test_the_index_maps_every_page() -> None:
    index = (DOCS / "index.md").read_text()
    for page in DOCS.glob("*.md"):
        if page.name != "index.md":
            assert f"]({page.name})" in index, page.name


def test_readme_starts_with_the_demo_and_shows_its_figure() -> None:
    readme = (REPO / "README.md").read_text()
    blocks = re.findall(r"```(?:bash|sh)?\n(.*?)```", readme, flags=re.S)
    assert blocks[0].strip() == DEMO_COMMAND
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", readme)
    assert "docs/img/fig4.png" in images
    assert all((REPO / image).is_file() for image in images)


@pytest.mark.parametrize(
    ("doc", "rendered_row"),
    [
        ("performance.md", "| `tuned-cone` beats every baseline |"),  # the map win table
        ("performance.md", "| `ring-per-sensor` beats `ring-network` |"),  # the ring's
        ("performance.md", "| train | `fast` to a loss every optimiser reaches"),
        ("models.md", "| mini-batch delta rule (numpy), γ tuned |"),
        ("fleet.md", "| `--jobs 2` (`speedup_jobs2`) |"),
    ],
)
def test_the_docs_tables_are_what_the_benchmark_json_renders(doc: str, rendered_row: str) -> None:
    committed = (DOCS / doc).read_text(encoding="utf-8")
    stale = f"docs/{doc} is stale: run `python -m benchmarks.tables`"
    assert render(committed, doc) == committed, stale
    assert rendered_row in committed
