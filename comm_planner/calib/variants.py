"""The model variants of the paper's comparison tables (5-6, 5-7) and the priors (5-5, 5-6).

Each variant is (stage, game switches, feature variant):
    mirl            MIRL: theta_sc fixed [1, 0, 0, 0]                      (Tables md/dis ablation)
    mirl_no_md      MIRL without the mandatory-lane-change reward R_md ("MIRL dis")
    cmirl           C-MIRL: theta_sc with pride and (mutual-information) inquiry
    no_pride        C-MIRL without R_pride                                 ("W/o Pride")
    no_inquiry      C-MIRL without R_inquiry                               ("W/o Inquiry")
    minkl           inquiry = worst-case KL between adjacent theta_THWF bins (ref. yu2023)
    maxkl           inquiry = maximum KL over pairs of theta_THWF bins
    no_expression   C-MIRL without the expression affordance (factor e^0 = 1)
    no_listening    C-MIRL without the listening affordance
    mirl_si         diagnostic (not in the paper): C-MIRL's theta_sc stage with only R_SI on,
                    i.e. MIRL plus a fitted temperature theta_SI; separates what C-MIRL gains
                    from the communication utilities from what it gains by rescaling MIRL
Priors (both beliefs): uniform, normal, bimodal, beta (core/priors.py); the paper's choice is
uniform for mandatory and bimodal for discretionary lane changes (5-5).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from comm_planner.core.names import NAMED_PRIORS
from comm_planner.errors import CalibrationError

PRIORS = NAMED_PRIORS
DEFAULT_PRIOR = {'mandatory': 'uniform', 'discretionary': 'bimodal'}


@dataclass(frozen=True)
class Variant:
    name: str
    stage: str                                   # 'mirl' | 'cmirl'
    game: dict[str, Any] = field(default_factory=dict)
    features: str = ''                           # '' | 'no_md'
    label: str = ''                              # the paper's row name


VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant('mirl', 'mirl', label='MIRL'),
    Variant('mirl_no_md', 'mirl', features='no_md', label='MIRL dis (no R_md)'),
    Variant('cmirl', 'cmirl', label='C-MIRL'),
    Variant('no_pride', 'cmirl', {'use_pride': False}, label='W/o Pride'),
    Variant('no_inquiry', 'cmirl', {'use_inquiry': False}, label='W/o Inquiry'),
    Variant('minkl', 'cmirl', {'inquiry_mode': 'minkl'}, label='minKL Inquiry'),
    Variant('maxkl', 'cmirl', {'inquiry_mode': 'maxkl'}, label='maxKL Inquiry'),
    Variant('no_expression', 'cmirl', {'expression_affordance': False},
            label='W/o Expression Affordance'),
    Variant('no_listening', 'cmirl', {'listening_affordance': False},
            label='W/o Listening Affordance'),
    Variant('mirl_si', 'cmirl', {'use_pride': False, 'use_inquiry': False, 'use_benef': False},
            label='MIRL + fitted θ_SI (diagnostic)'),
)}
MODEL_NAMES = tuple(VARIANTS)
PAPER_MODELS = MODEL_NAMES[:-1]       # the paper's rows (evaluate's default)


def variant(name: str) -> Variant:
    if name not in VARIANTS:
        raise CalibrationError(f'unknown model {name!r}; known models: {", ".join(VARIANTS)}.')
    return VARIANTS[name]


def check_prior(name: str) -> str:
    if name not in PRIORS:
        raise CalibrationError(f'unknown prior {name!r}; known priors: {", ".join(PRIORS)}.')
    return name


def default_prior(kind: str) -> str:
    return DEFAULT_PRIOR.get(kind, 'uniform')
