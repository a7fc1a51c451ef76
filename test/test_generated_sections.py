"""The sections of README.md and docs/ that a command writes between marker lines
(io.files.generated_section / emit_generated_section)."""
from __future__ import annotations

from pathlib import Path

import pytest

from comm_planner.io.files import emit_generated_section, generated_section

BEGIN = '<!-- begin -->\n'
END = '<!-- end -->\n'


def test_the_section_between_the_markers_is_read_and_replaced_and_nothing_else(
        tmp_path: Path) -> None:
    doc = tmp_path / 'doc.md'
    doc.write_text(f'# title\n\nbefore\n{BEGIN}old line\n{END}after\n')
    assert generated_section(doc.read_text(), BEGIN, END) == 'old line\n'
    assert emit_generated_section(doc, BEGIN, END, 'new\nlines\n', write=True) == 0
    assert doc.read_text() == f'# title\n\nbefore\n{BEGIN}new\nlines\n{END}after\n'
    assert list(tmp_path.iterdir()) == [doc]      # no temp file left beside it


@pytest.mark.parametrize('markers', [BEGIN, END, ''])
def test_a_document_without_both_markers_is_refused_and_left_as_it_was(
        tmp_path: Path, markers: str, capsys: pytest.CaptureFixture[str]) -> None:
    doc = tmp_path / 'doc.md'
    doc.write_text(f'text\n{markers}more\n')
    assert generated_section(doc.read_text(), BEGIN, END) == ''
    assert emit_generated_section(doc, BEGIN, END, 'new\n', write=True) == 2
    assert doc.read_text() == f'text\n{markers}more\n'
    assert 'add the markers first' in capsys.readouterr().err


def test_without_write_the_section_is_printed_and_the_file_not_read(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / 'absent.md'
    assert emit_generated_section(missing, BEGIN, END, 'the section\n', write=False) == 0
    assert capsys.readouterr().out == 'the section\n'
    assert not missing.exists()
