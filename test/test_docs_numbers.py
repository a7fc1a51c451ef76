"""Figures the documents state about shipped files, held against those files.

docs/calibration.md says what config/default_weights.yaml was fitted on and how to rebuild it;
the weights file records its pairs and the command that made it, and bags/index.yaml the pairs'
periods. A document that copies one of them by hand fails here when the file changes, or the
text does.
"""
from __future__ import annotations

import json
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


# --------------------------------------------------------------------------------------------
# interval figures: 'x [lo, hi]' copied into a document from a results file or page

NUMBER = r'[+−-]?\d+(?:\.\d+)?'
INTERVAL = re.compile(rf'({NUMBER})(?: [a-z%]+)? \[({NUMBER}), ({NUMBER})\]')
RESULTS = REPO / 'docs' / 'results'


def intervals(text: str) -> list[tuple[str, str, str]]:
    """Every 'x [lo, hi]' of a Markdown text (a unit word between x and '[' allowed), as
    written; line breaks count as spaces."""
    return INTERVAL.findall(re.sub(r'\s+', ' ', text))


def value(text: str) -> float:
    return float(text.replace('−', '-'))


def same(written: tuple[str, str, str], triple: tuple[float, float, float]) -> bool:
    """The written figure is `triple` rounded to the decimals it shows."""
    for w, v in zip(written, triple):
        decimals = len(w.split('.')[1]) if '.' in w else 0
        if abs(value(w) - v) > 0.5 * 10 ** -decimals + 1e-9:
            return False
    return True


def json_triples(data: object) -> list[tuple[float, float, float]]:
    """(estimate, low, high) of every interval a results file holds: a paired comparison
    (mean_diff, ci_low, ci_high), a spread (sd or ratio with its _ci), a closed-loop mean (mean,
    lo, hi; also in percent)."""
    out: list[tuple[float, float, float]] = []
    if isinstance(data, dict):
        if {'mean_diff', 'ci_low', 'ci_high'} <= data.keys():
            out.append((data['mean_diff'], data['ci_low'], data['ci_high']))
        for key in ('sd_x', 'sd_y', 'ratio'):
            if key in data:
                out.append((data[key], *data[f'{key}_ci']))
        if {'mean', 'lo', 'hi'} <= data.keys() and all(
                isinstance(data[k], (int, float)) for k in ('mean', 'lo', 'hi')):
            out += [(data['mean'], data['lo'], data['hi']),
                    (100 * data['mean'], 100 * data['lo'], 100 * data['hi'])]
        for v in data.values():
            out += json_triples(v)
    elif isinstance(data, list):
        for v in data:
            out += json_triples(v)
    return out


def unmatched(text: str, pool: list[tuple[float, float, float]]) -> list[str]:
    return [f'{x} [{lo}, {hi}]' for x, lo, hi in intervals(text)
            if not any(same((x, lo, hi), t) for t in pool)]


def test_interval_matching_sees_a_changed_figure() -> None:
    """The matcher: a figure rounded from the file matches, one digit off does not."""
    pool = [(-0.08712, -0.1459, -0.0331)]
    assert unmatched('FDE3 −0.087 m [−0.146, −0.033]', pool) == []
    assert unmatched('FDE3 −0.087 m [−0.146, −0.034]', pool) == ['−0.087 [−0.146, −0.034]']
    assert intervals('+4.5 points\n  [−6.8, +18.2]') == [('+4.5', '−6.8', '+18.2')]
    assert intervals('52 % of the pairs [39, 66]') == []          # not one figure's interval
    assert intervals('52 %\n[39, 66]') == [('52', '39', '66')]


def test_results_notes_figures_are_the_reports() -> None:
    """Every interval of docs/results/notes.md (the hand-written discussion of the report) is
    one that summary.json or the report's own tables hold (Kills: a figure of the discussion
    left at an older run's value)."""
    notes = (RESULTS / 'notes.md').read_text()
    report = (RESULTS / 'README.md').read_text().replace(notes.strip(), '')
    pool = json_triples(json.loads((RESULTS / 'summary.json').read_text()))
    pool += [tuple(value(v) for v in t) for t in intervals(report)]
    assert intervals(notes), 'docs/results/notes.md: no interval figure found'
    assert unmatched(notes, pool) == []


def test_readme_closed_loop_figures_are_the_results_pages() -> None:
    """Every interval of README's closed-loop section is one of the closed-loop results: a
    summary.json under docs/results/closed_loop/ or docs/results/closed_loop.md, the page the
    section cites (Kills: a README figure that the results page does not hold)."""
    readme = (REPO / 'README.md').read_text()
    start = readme.index('## Closed loop: does the planner drive?')
    section = readme[start:readme.index('\n## ', start + 1)]
    pool: list[tuple[float, float, float]] = []
    for path in sorted((RESULTS / 'closed_loop').rglob('*.json')):
        pool += json_triples(json.loads(path.read_text()))
    page = (RESULTS / 'closed_loop.md').read_text()
    pool += [tuple(value(v) for v in t) for t in intervals(page)]
    assert intervals(section), 'README: no interval figure in the closed-loop section'
    assert unmatched(section, pool) == []


def test_the_report_holds_its_notes_and_timings_as_they_are() -> None:
    """docs/results/README.md (written by `comm-planner report --notes ... --timings ...`)
    holds docs/results/notes.md and timings.md word for word: an edit to either is an edit to
    the report, never a second version of the text."""
    report = (RESULTS / 'README.md').read_text()
    for name in ('notes.md', 'timings.md'):
        assert (RESULTS / name).read_text().strip() in report, name
