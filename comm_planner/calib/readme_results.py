"""README.md's calibration results, generated from the results file docs/results/summary.json.

    python -m comm_planner.calib.readme_results            # print the section
    python -m comm_planner.calib.readme_results --write    # replace it in README.md

Run it after `comm-planner report ... --out docs/results` (docs/results/README.md, "How to
regenerate"). Every figure of the section comes from summary.json (model means per kind, the
claims with their intervals and verdicts, the choice shares; the runs and the code revision
from its `provenance`) or from convergence.md beside it (how many fits converged); the paper's
figures from calib.report's tables of the paper.
test/test_readme_results.py fails when README.md's section and this output differ.
"""
from __future__ import annotations

import argparse
import json
from typing import Any

from comm_planner.calib.report import PAPER_ABLATION, PAPER_N
from comm_planner.io.files import emit_generated_section, generated_section
from comm_planner.resources import checkout_root

BEGIN = ('<!-- generated from docs/results/summary.json by python -m '
         'comm_planner.calib.readme_results: do not edit -->\n')
END = '<!-- end of the generated results -->\n'
README = checkout_root() / 'README.md'
SUMMARY = checkout_root() / 'docs' / 'results' / 'summary.json'
CONVERGENCE = SUMMARY.with_name('convergence.md')
# the claims of the discretionary table, in the order shown: (claim text in summary.json, label)
CLAIM_ROWS = (
    ('C-MIRL beats MIRL (test FDE3)', 'C-MIRL − MIRL, test FDE3'),
    ('C-MIRL beats MIRL (test H)', 'C-MIRL − MIRL, test H'),
    ('inquiry matters: without it the model is worse (test FDE3)',
     'without inquiry − C-MIRL, test FDE3'),
    ('inquiry matters: without it the model is worse (test H)',
     'without inquiry − C-MIRL, test H'),
    ('without inquiry is worse than without pride (test H)',
     'without inquiry − without pride, test H'),
    ('the listening affordance matters: without it the model is worse (test H)',
     'without listening affordance − C-MIRL, test H'),
    ('θ_inquiry varies more across drivers than θ_pride (sd over pairs)',
     'sd θ_inquiry / sd θ_pride over pairs'),
    ('θ_pride is negative (mean over pairs)', 'mean θ_pride over pairs'),
    ('on new drivers (driver split), C-MIRL beats MIRL (held-out FDE3)',
     'new drivers: C-MIRL − MIRL, held-out FDE3'),
    ('on new drivers (driver split), C-MIRL beats MIRL (held-out H)',
     'new drivers: C-MIRL − MIRL, held-out H'),
)


def claim(summary: dict[str, Any], kind: str, text: str) -> dict[str, Any]:
    """The claim of `kind` whose text is `text` (KeyError naming it when the file lacks it)."""
    for c in summary['uncertainty']['claims']:
        if c['kind'] == kind and c['claim'] == text:
            return c
    raise KeyError(f'summary.json has no {kind} claim {text!r}')


def result_text(c: dict[str, Any]) -> str:
    """'+0.011 m [−0.010, +0.044]' (a difference or a mean), or 'ratio 0.77 [0.54, 1.16]'."""
    r = c['result']
    if 'ratio' in r:
        lo, hi = r['ratio_ci']
        return f'ratio {r["ratio"]:.2f} [{lo:.2f}, {hi:.2f}]'
    unit = {'m': ' m', 'nats': ' nats'}.get(c.get('unit', ''), '')
    return (f'{r["mean_diff"]:+.3f}{unit} [{r["ci_low"]:+.3f}, {r["ci_high"]:+.3f}]'
            .replace('-', '−'))


def paper(kind: str, model: str, column: int) -> float:
    """The paper's figure of `model` (Tables md/dis ablation): column 1 test FDE3 [m], 2 H."""
    row = PAPER_ABLATION[kind][model]
    assert row is not None, f'the paper has no {kind} row for {model}'
    return row[column]


def model_text(summary: dict[str, Any], kind: str, unit: bool = True) -> str:
    """'1.162 / 2.447 -> 1.074 m / 2.319 nats': MIRL's then C-MIRL's test FDE3 / H of `kind`."""
    m, c = summary[kind]['mirl'], summary[kind]['cmirl']
    m_unit, h_unit = (' m', ' nats') if unit else ('', '')
    return (f'{m["fde3_test"]:.3f} / {m["h_test"]:.3f} -> {c["fde3_test"]:.3f}{m_unit} / '
            f'{c["h_test"]:.3f}{h_unit}')


def fits_converged(convergence_md: str) -> tuple[int, int]:
    """(converged, all) fit stages of a report's convergence.md (one table row per pair,
    model and stage; the converged column says yes or **NO**)."""
    rows = [line.split('|') for line in convergence_md.splitlines()
            if line.startswith('| ') and not line.startswith('| pair ')]
    return sum(r[-3].strip() == 'yes' for r in rows), len(rows)


def render(summary: dict[str, Any], convergence_md: str) -> str:
    """The README section (Markdown) of a summary.json and the convergence.md beside it."""
    converged, fits = fits_converged(convergence_md)
    prov = summary.get('provenance', {})
    runs = ', '.join(f'`{r}`' for r in prov.get('runs', ())) or '(not recorded)'
    n_dis = summary['discretionary']['cmirl']['pairs']
    n_man = summary['mandatory']['cmirl']['pairs']
    dis_paper = (f'{paper("discretionary", "mirl", 1):.3f} -> '
                 f'{paper("discretionary", "cmirl", 1):.3f} m, '
                 f'{paper("discretionary", "mirl", 2):.3f} -> '
                 f'{paper("discretionary", "cmirl", 2):.3f}')
    man_paper = f'{paper("mandatory", "mirl", 1):.3f} -> {paper("mandatory", "cmirl", 1):.3f} m'
    shares = summary['uncertainty']['choice']['cmirl']
    si, pride, inquiry, _ = shares['pshare']
    out = [
        f'Reported from `docs/results/summary.json`, written by `comm-planner report` at code '
        f'revision {prov.get("code_revision", "unknown")} from the evaluate runs {runs} (their '
        'commands: [docs/results/README.md](docs/results/README.md)); '
        f'{converged} of its {fits} fit stages stopped by their optimality test '
        '([docs/results/convergence.md](docs/results/convergence.md)).', '',
        f'C-MIRL against MIRL on all {n_dis + n_man} real pairs of the shared NGSIM extracts '
        f'({n_dis} discretionary, {n_man} mandatory; the paper: {PAPER_N["discretionary"]} and '
        f'{PAPER_N["mandatory"]}), under the default channel reading, test best-of-3 FDE / '
        f'cross-entropy H: discretionary {model_text(summary, "discretionary")} (paper '
        f'{dis_paper}), mandatory {model_text(summary, "mandatory", unit=False)} (paper '
        f'{man_paper}). Every claim carries a paired difference over pairs with a 95 % '
        "bootstrap interval and a verdict against the paper's direction (`calib/stats.py`). "
        'Over the discretionary pairs, with the same drivers in train and test, and on new '
        'drivers (`evaluate --split drivers 3`: each pair held out once, fitted on the pooled '
        'pairs of the folds that share no driver or time window with it):', '',
        '| claim | difference [95 %] | pairs | verdict |', '|---|---|---|---|']
    for text, label in CLAIM_ROWS:
        c = claim(summary, 'discretionary', text)
        out.append(f'| {label} | {result_text(c)} | {c["result"]["n"]} | '
                   f'{c["result"]["verdict"]} |')
    out += ['', f"Inquiry barely enters the choice: it carries {100 * inquiry:.1f} % of the "
            f"spread of C-MIRL's log-odds among the candidates it weighs (pride "
            f'{100 * pride:.1f} %, the functional reward {100 * si:.0f} %), and the chosen '
            f'candidate offers {shares["mi_chosen_mean"]:.2f} nats of information about the '
            f'other driver where the best offers {shares["mi_best_mean"]:.2f}.']
    return '\n'.join(out) + '\n'


def documented(text: str) -> str:
    """The generated section as README.md holds it ('' when the markers are missing)."""
    return generated_section(text, BEGIN, END)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="print (or write into README.md) README's "
                                             'calibration results from docs/results/summary.json')
    ap.add_argument('--write', action='store_true', help='replace the section in README.md')
    args = ap.parse_args(argv)
    text = render(json.loads(SUMMARY.read_text()), CONVERGENCE.read_text())
    return emit_generated_section(README, BEGIN, END, text, args.write)

if __name__ == '__main__':
    raise SystemExit(main())
