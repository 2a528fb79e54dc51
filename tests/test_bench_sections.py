"""The benchmark report: combined sections render from the saved results, one column per variant."""

from bench import _report, dm
from bench.research import dm_ceiling


def test_write_markdown_replaces_appends_above_notes_and_drops(tmp_path):
    docs = tmp_path / "benchmarks.md"
    docs.write_text(
        "# Benchmarks\n\n<!-- section:a -->\nold a\n<!-- /section:a -->\n\n<!-- section:b -->\nb\n"
        f"<!-- /section:b -->\n\n{_report.HAND_WRITTEN_TAIL}\n\nnotes\n"
    )
    _report.write_markdown("a", "new a", docs=docs, drop=("a", "b"))
    _report.write_markdown("c", "c", docs=docs)
    text = docs.read_text()
    assert "new a" in text and "old a" not in text and "section:b" not in text
    assert text.index("section:a") < text.index("section:c") < text.index(_report.HAND_WRITTEN_TAIL)
    assert text.rstrip().endswith("notes")


def test_table_leaves_out_empty_columns():
    assert _report.table(["x", "p", "q"], [["1", "-", "2"], ["3", "-", "-"]]) == [
        "| x | q |",
        "|---|---|",
        "| 1 | 2 |",
        "| 3 | - |",
    ]


def test_dm_section_has_a_column_per_saved_variant():
    variants = dm.saved_variants()
    assert list(variants)[:4] == list(dm.VARIANTS)  # the research script's files are not variants
    md = dm.markdown(variants)
    header = next(line for line in md.splitlines() if line.startswith("| method |"))
    assert all(label in header for label in dm.VARIANTS.values())
    assert md.count("### Table 4(b)") == 1


def test_ceiling_section_has_a_column_per_saved_variant():
    variants = _report.load_results(list(dm_ceiling.VARIANTS), has=("pseudo", "true", "fit"))
    md = dm_ceiling.markdown(variants)
    header = next(line for line in md.splitlines() if line.startswith("| epoch |"))
    assert all(f"{label}: true poses" in header for label in dm_ceiling.VARIANTS.values())
