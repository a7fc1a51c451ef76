"""The readings of the listening channel: each point where the text of paper sec 3-1 / 3-2
leaves the channel open, as a named option of core.game.GameConfig (docs/core.md, "Channel
readings"). Pure data (no torch), so that io/weights.py can validate a weights file's game
settings without importing the game.
"""
from __future__ import annotations

# option -> its allowed values; the first value of each is the legacy reading
READINGS: dict[str, tuple[str, ...]] = {
    'feature_scales': ('dataset', 'scene'),    # "standardized through normalization" (3-1)
    'thwf_feature': ('normalised', 'raw'),     # theta_THWF multiplies vf / scale, or vf itself
    'virtual_mix': ('headway', 'risk'),        # e^-((1-p) THW + p THW') | (1-p) e^-THW + p e^-THW'
    'missing_leader': ('cap', 'none'),         # no real leader: THW = cap, or no leader term
    'next_move': ('gaussian', 'linear'),       # Phi(d / sigma) | clip((1 + d / sigma) / 2, 0, 1)
    'next_md_weight': ('belief', 'own'),       # theta_md bins of the belief | theta_E[md]
}
# The reading every weights file written before the readings existed was calibrated under (a
# file without a reading key gets this value, io/weights.py).
LEGACY_READING = {'feature_scales': 'dataset', 'thwf_feature': 'normalised',
                  'virtual_mix': 'headway', 'missing_leader': 'cap', 'next_move': 'gaussian',
                  'next_md_weight': 'belief', 'sigma_next': 1.0}
