"""docs/RESULTS.md stays a page a reader can take in (the dated history lives in docs/results/LOG.md), and
every raw CSV in docs/ is referenced from one of the two pages."""

from __future__ import annotations

from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"
RESULTS, LOG = DOCS / "RESULTS.md", DOCS / "results" / "LOG.md"


def test_results_page_is_short_and_points_to_the_log() -> None:
    text = RESULTS.read_text()
    assert len(text.splitlines()) < 250
    assert "docs/results/LOG.md" in text and LOG.is_file()


def test_every_csv_in_docs_is_referenced_from_results_or_the_log() -> None:
    pages = RESULTS.read_text() + LOG.read_text()
    unreferenced = [p.name for p in sorted(DOCS.glob("*.csv")) if f"docs/{p.name}" not in pages]
    assert not unreferenced, f"not referenced from docs/RESULTS.md or docs/results/LOG.md: {unreferenced}"
