"""Figures the documents state about shipped files, held against those files.

docs/calibration.md says what config/default_weights.yaml was fitted on and how to rebuild it;
the weights file records its pairs and the command that made it, and bags/index.yaml the pairs'
periods. A document that copies one of them by hand fails here when the file changes, or the
text does.
"""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
CALIBRATION = REPO / 'docs' / 'calibration.md'
NUMBERS = {'one': 1, 'two': 2, 'three': 3, 'four': 4, 'five': 5, 'six': 6, 'seven': 7,
           'eight': 8, 'nine': 9, 'ten': 10}


def shipped_weights() -> dict:
    return yaml.safe_load((REPO / 'config' / 'default_weights.yaml').read_text())


def index_pairs() -> list[dict]:
    return yaml.safe_load((REPO / 'bags' / 'index.yaml').read_text())['pairs']


def number(word: str) -> int:
    return int(word) if word.isdigit() else NUMBERS[word]


def test_rebuild_command_is_the_one_the_weights_file_records() -> None:
    """docs/calibration.md's rebuild command of config/default_weights.yaml is, word for word,
    `provenance.command` of the file (Kills: a documented command that does not reproduce the
    shipped file, e.g. without --workers 1 or with another --description)."""
    text = CALIBRATION.read_text()
    part = text[text.index("**`config/default_weights.yaml`** (the planner's default)"):]
    block = re.search(r'```bash\n(.*?)```', part, re.DOTALL)
    assert block, 'docs/calibration.md: no rebuild command after the shipped weights'
    documented = shlex.split(block.group(1).replace('\\\n', ' '))
    assert documented == shlex.split(shipped_weights()['provenance']['command'])


def test_pairs_of_the_shipped_weights_as_documented() -> None:
    """The count of pairs docs/calibration.md says the shipped weights were fitted on, and how
    many of them come from the 0750-0805 file, are those of the weights file's provenance and
    bags/index.yaml (Kills: "fitted on four 0750-0805 pairs" for six pairs)."""
    text = CALIBRATION.read_text()
    fitted = shipped_weights()['provenance']['pairs']
    periods = {p['pair_id']: p['period'] for p in index_pairs()}
    assert sorted(fitted) == sorted(periods), 'the shipped weights are fitted on bags/'
    stated = re.findall(r'the (\w+) shipped sample pairs', text)
    assert stated and all(number(w) == len(fitted) for w in stated), stated
    match = re.search(r'fitted on the (\w+) pairs of `bags/`, (\w+) of them\s+from the '
                      r'(\d{4})-(\d{4}) file', text)
    assert match, 'docs/calibration.md: no "fitted on the N pairs of `bags/`" sentence'
    assert number(match.group(1)) == len(fitted)
    start = match.group(3)
    assert number(match.group(2)) == sum(periods[p].startswith(start) for p in fitted)
