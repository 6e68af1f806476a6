"""The README's FMU table is the one the code generates."""
from pathlib import Path

from heactv.fmus.catalog import markdown_table

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_fmu_table_matches_the_code():
    text = README.read_text()
    start, end = "<!-- fmu-table -->\n", "\n<!-- /fmu-table -->"
    table = text.split(start, 1)[1].split(end, 1)[0]
    assert table == markdown_table(), (
        "README FMU table is stale: regenerate it with `python -m heactv.fmus.catalog`")
