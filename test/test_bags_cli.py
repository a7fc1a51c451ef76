"""`comm-planner convert-ngsim` and `bag-info`: outputs, exit codes and messages."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from comm_planner.cli import main

FIX = Path(__file__).resolve().parent / 'fixtures'
COMBINED = FIX / 'ngsim_official' / 'combined_us101_i80.csv'
EXTRACT = FIX / 'ngsim_extract'
REPO = Path(__file__).resolve().parents[1]


def test_convert_and_bag_info(tmp_path, capsys):
    out = tmp_path / 'bags'
    assert main(['convert-ngsim', str(COMBINED), str(EXTRACT), '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert '6 pairs (6 discretionary), 300 scenes' in text
    assert 'skipped row: location i-80 (not us-101)' in text
    assert (out / 'index.yaml').is_file() and (out / 'S001' / 'pair.yaml').is_file()
    assert main(['bag-info', str(out)]) == 0
    info = capsys.readouterr().out
    assert 'us-101-0750am-0805am_v124_f465' in info and 'S002' in info
    assert '6 pairs (6 discretionary), 300 scenes, 902 messages' in info
    assert main(['bag-info', str(out / 'S001')]) == 0
    assert '1 pairs (1 discretionary), 50 scenes, 151 messages' in capsys.readouterr().out


def test_existing_output_needs_force(tmp_path, capsys):
    out = tmp_path / 'bags'
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(out)]) == 0
    capsys.readouterr()
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert 'exist(s) already, not overwriting (use --force' in err
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(out), '--force', '--seed', '3']) == 0


def test_pair_selection(tmp_path, capsys):
    out = tmp_path / 'bags'
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(out), '--pairs', 'S002']) == 0
    assert sorted(p.name for p in out.iterdir()) == ['S002', 'index.yaml', 'summary.yaml']
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(out), '--pairs', 'S9']) == 2
    assert 'S9 not among the converted pairs' in capsys.readouterr().err


@pytest.mark.parametrize('args, message', [
    (['--location', 'us-99'], "unknown location 'us-99'"),
    (['--location', 'peachtree'], 'arterial'),
])
def test_location_errors(tmp_path, capsys, args, message):
    assert main(['convert-ngsim', str(COMBINED), '--out', str(tmp_path / 'o'), *args]) == 2
    assert message in capsys.readouterr().err


def test_bad_cell_and_unwritable_out(tmp_path, capsys):
    lines = COMBINED.read_text().splitlines()
    cells = lines[3].split(',')
    cells[11] = 'n/a'
    lines[3] = ','.join(cells)
    bad = tmp_path / 'bad.csv'
    bad.write_text('\n'.join(lines) + '\n')
    assert main(['convert-ngsim', str(bad), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert "bad.csv: line 4, column 12 (v_Vel): 'n/a' is not a number" in err
    blocker = tmp_path / 'f'
    blocker.write_text('')
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(blocker / 'x')]) == 2
    assert 'cannot create the output folder' in capsys.readouterr().err
    assert main(['convert-ngsim', str(tmp_path / 'nothing.csv'), '--out', str(tmp_path)]) == 2
    assert 'no such file' in capsys.readouterr().err
    assert main(['bag-info', str(tmp_path / 'nope')]) == 2


def test_installed_style_invocation(tmp_path):
    """The module entry point exits non-zero with one clear line on bad input."""
    r = subprocess.run([sys.executable, '-m', 'comm_planner.cli', 'convert-ngsim', str(COMBINED),
                        '--out', str(tmp_path / 'o'), '--location', 'mars'],
                       capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith('comm-planner convert-ngsim: error:')


def test_unused_rows_are_counted(tmp_path, capsys):
    """Rows that go into no written pair are reported, never dropped silently."""
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(tmp_path / 'a')]) == 0
    assert 'not used' not in capsys.readouterr().out   # the fixture holds only pair rows
    assert main(['convert-ngsim', str(EXTRACT), '--out', str(tmp_path / 'b'),
                 '--pairs', 'S002']) == 0
    out = capsys.readouterr().out
    n_s001_only = 2 * 151   # ego 124 and object 125 of S001, 151 frames each
    assert f'{n_s001_only:8d}  not used: row in no pair' in out
