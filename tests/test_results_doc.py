"""docs/results.md is what benchmarks/results.py assembles from the pages the measuring
scripts wrote, and a measuring script's write_doc rewrites it."""

from pathlib import Path

import pytest

from benchmarks import _doc, results


def test_results_md_is_what_the_script_writes_now():
    assert results.RESULTS.read_text() == results.render(), "regenerate: python benchmarks/results.py"


def test_every_section_names_its_source_page_and_the_command_that_wrote_it():
    text = results.RESULTS.read_text()
    for name, _ in results.SOURCES:
        page = (results.DOCS / name).read_text().splitlines()
        written_by = next(line for line in page if results.PROVENANCE.match(line))
        assert f"From [docs/{name}]({name})" in text and written_by in text, name
    assert results.LEFT_OUT not in text


@pytest.fixture
def docs(tmp_path, monkeypatch):
    monkeypatch.setattr(results, "DOCS", tmp_path)
    monkeypatch.setattr(results, "RESULTS", tmp_path / "results.md")
    monkeypatch.setattr(results, "SOURCES", (("bench_x.md", "a test page"),))
    return tmp_path


def test_a_page_without_its_provenance_line_is_refused(docs):
    (docs / "bench_x.md").write_text("# A table typed by hand\n\n| a |\n|---|\n| 1 |\n")
    with pytest.raises(ValueError, match="docs/bench_x.md: no 'Written by `COMMAND` on DATE' line"):
        results.render()


def test_write_doc_rewrites_results_md_and_leaves_out_what_the_page_says_is_not_claimed(docs):
    body = ["| N | x |", "|---|---|", "| 1 | 2 |", "", "## Tuning runs (not part of the claim)", "", "| 9 |",
            "", "## Held out", "", "| 3 |"]
    _doc.write_doc(docs / "bench_x.md", "Bench X", body, "load average 0.0")
    text = (docs / "results.md").read_text()
    assert "## Bench X" in text and "From [docs/bench_x.md](bench_x.md) (a test page). Written by `" in text
    assert "| 1 | 2 |" in text and "### Held out" in text and "| 3 |" in text
    assert "Tuning runs" not in text and "| 9 |" not in text
    _doc.write_doc(docs / "other.md", "Other", ["| 7 |"], "load average 0.0")  # not a source: no change
    assert (docs / "results.md").read_text() == text


def test_check_flag_reports_a_stale_page(docs, capsys):
    _doc.write_doc(docs / "bench_x.md", "Bench X", ["| 1 |"], "load average 0.0")
    assert results.main(["--check"]) == 0
    Path(docs / "results.md").write_text("edited by hand\n")
    assert results.main(["--check"]) == 1 and "out of date" in capsys.readouterr().err
