"""The documentation: a short README for users, the reference pages in docs/, no project history in any
text, a block table whose files exist, and relative links that resolve."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
BLOCKS = ("PiezoPlant", "HinfController", "LinearFilter", "CgLp", "Sum", "Reference")
LAYERS = ("numeric core", "parameters", "pythonfmu slave", "C model", "tests")

# Built from pieces, so that this file does not match its own patterns.
HISTORY = re.compile("|".join((
    "iss" + r"ue\s*#?\d+",
    "this" + r"\s+round",
    "mu" + r"st[- ]show",
    "an" + r"\s+earlier\s+version",
)), re.IGNORECASE)
SOURCE_SUFFIXES = {".py", ".c", ".h", ".md"}


def _texts():
    files = [README, *sorted(DOCS.rglob("*.md"))]
    for top in ("components", "orchestrator", "tests"):
        files += sorted(p for p in (ROOT / top).rglob("*") if p.suffix in SOURCE_SUFFIXES and p.is_file())
    return files


def test_readme_is_at_most_250_lines():
    assert len(README.read_text().splitlines()) <= 250


def test_no_text_speaks_of_the_projects_history():
    hits = []
    for path in _texts():
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
            if HISTORY.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not hits, "\n".join(hits)


def _block_table():
    """{block: {layer: [file, ...]}} from the table after the block-table mark of docs/architecture.md."""
    text = (DOCS / "architecture.md").read_text()
    lines = text.split("<!-- block-table -->")[1].strip().split("\n\n")[0].splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == ["block", *LAYERS]
    rows = {}
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0]] = {layer: re.findall(r"`([^`]+)`", cell) for layer, cell in zip(LAYERS, cells[1:])}
    return rows


def test_block_table_names_the_files_of_every_block_in_every_layer():
    rows = _block_table()
    assert set(rows) == set(BLOCKS)
    for block, layers in rows.items():
        for layer, files in layers.items():
            assert files, f"{block}: no file named for {layer}"
            missing = [f for f in files if not (ROOT / f).is_file()]
            assert not missing, f"{block}, {layer}: {missing} do not exist"
    assert all(rows[b]["parameters"] == ["components/model/cores.py"] for b in BLOCKS)
    assert all(f.startswith("components/native/models/") for f in (rows[b]["C model"][0] for b in BLOCKS))


LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", [README, *sorted(DOCS.glob("*.md"))], ids=lambda p: p.name)
def test_relative_links_point_to_existing_files(page):
    targets = [t for t in LINK.findall(page.read_text()) if not re.match(r"[a-z][a-z0-9+.-]*:", t)]
    broken = [t for t in targets if not t.startswith("#") and not (page.parent / t.split("#")[0]).exists()]
    assert not broken, f"{page.name}: {broken}"
