"""Generated blocks in hand-written pages: replaced in place, checked, and a page without markers is an error."""

import pytest

from seqrl.config import ConfigError
from research.campaign.docblocks import current_block, replace_block, write_or_check

BEGIN, END = "<!-- t:begin -->", "<!-- t:end -->"


def test_replace_keeps_the_prose_around_the_block():
    text = f"intro\n{BEGIN}\nold\n{END}\noutro\n"
    new = replace_block(text, "new\n", BEGIN, END, "page.md")
    assert new == f"intro\n{BEGIN}\nnew\n{END}\noutro\n" and current_block(new, BEGIN, END, "page.md") == "new\n"


def test_write_or_check(tmp_path, capsys):
    doc = tmp_path / "page.md"
    doc.write_text(f"intro\n{BEGIN}\nold\n{END}\n")
    assert write_or_check(doc, "new\n", BEGIN, END, check=True, command="make-it") == 1
    assert "run make-it" in capsys.readouterr().err and "old" in doc.read_text()  # a check writes nothing
    assert write_or_check(doc, "new\n", BEGIN, END, check=False, command="make-it") == 0
    assert doc.read_text() == f"intro\n{BEGIN}\nnew\n{END}\n"
    assert write_or_check(doc, "new\n", BEGIN, END, check=True, command="make-it") == 0


def test_a_page_without_markers_names_the_page():
    with pytest.raises(ConfigError, match="page.md: no generated block"):
        replace_block("no markers\n", "x\n", BEGIN, END, "page.md")
