"""README.md's calibration results are docs/results/summary.json's, never typed by hand.

The section between the markers is what `python -m comm_planner.calib.readme_results` renders
from the results files; a figure edited in the README, or a results file changed without the
README regenerated, fails here.
"""
from __future__ import annotations

import copy
import json
import re
from pathlib import Path

from comm_planner.calib import readme_results

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / 'docs' / 'results'


def summary() -> dict:
    return json.loads((RESULTS / 'summary.json').read_text())


def convergence() -> str:
    return (RESULTS / 'convergence.md').read_text()


def readme_text() -> str:
    return (REPO / 'README.md').read_text()


def test_readme_section_is_rendered_from_the_results_files() -> None:
    """README.md's generated section equals the rendering of summary.json and convergence.md
    (Kills: a figure of the README that differs from the file it cites)."""
    held = readme_results.documented(readme_text())
    assert held, 'README.md: the generated results section (its markers) is missing'
    assert held == readme_results.render(summary(), convergence()), \
        'README.md results differ from docs/results: run python -m ' \
        'comm_planner.calib.readme_results --write'


def test_section_names_the_run_and_the_code_revision() -> None:
    """The section says which runs and which code revision it reports, as the file records."""
    prov = summary()['provenance']
    held = readme_results.documented(readme_text())
    assert f'code revision {prov["code_revision"]}' in held
    assert all(f'`{run}`' in held for run in prov['runs'])


def test_every_figure_follows_the_file() -> None:
    """A changed figure in summary.json changes the rendered section there and nowhere else:
    the renderer reads the file, it holds no result of its own."""
    base = summary()
    text = readme_results.render(base, convergence())
    changed = copy.deepcopy(base)
    c = readme_results.claim(changed, 'discretionary',
                             'on new drivers (driver split), C-MIRL beats MIRL (held-out FDE3)')
    c['result']['ci_high'] = 0.5
    changed['discretionary']['cmirl']['fde3_test'] = 9.875
    other = readme_results.render(changed, convergence())
    assert other != text
    assert '+0.500]' in other and '9.875' in other
    assert '+0.500]' not in text and '9.875' not in text
    # and nothing else moved: the lines without those two figures are the same
    same = [a for a, b in zip(text.splitlines(), other.splitlines()) if a == b]
    assert len(same) == len(text.splitlines()) - 2


def test_convergence_counts_come_from_the_table() -> None:
    """fits_converged counts the rows of convergence.md and the **NO** among them."""
    table = ('| pair | model @ prior | stage | iterations | evaluations | seconds | g | rel. | '
             'converged | stopped |\n|---|---|---|---|---|---|---|---|---|---|\n'
             '| S001 | cmirl@bimodal | cmirl_sc | 1 | 1 | 0.1 | 0 | 0 | yes | converged |\n'
             '| S001 | mirl@bimodal | mirl | 3 | 3 | 0.1 | 1 | 1 | **NO** | max_iterations |\n')
    assert readme_results.fits_converged(table) == (1, 2)
    done, fits = readme_results.fits_converged(convergence())
    assert fits == len(re.findall(r'^\| [A-Z]\d{3} \|', convergence(), re.MULTILINE))
    assert 0 < done <= fits
