"""Lane layouts of the NGSIM sites: THE data table behind lane geometry and lane-change kinds.

Road frame (docs/design.md): x longitudinal = NGSIM Local_Y [m], y lateral = NGSIM Local_X [m]
from the left road edge, positive to the right. Lane numbers are NGSIM's (1 = leftmost).

Symbols: c_l lane-centre y of lane l [m]; w lane width [m]; x_end(l) where lane l ends [m].

Layouts:
- ``us-101``: NGSIM's own US-101 frame (official files and the `shared/ngsim` extract). Centres
  of lanes 1-5 are the histogram peaks of the extract's README (2.10 / 5.77 / 9.16 / 12.58 /
  16.03 m); lanes 6 (auxiliary), 7 (on-ramp), 8 (off-ramp) form one lateral lane to the right,
  centre ASSUMED one lane width right of lane 5. Where the auxiliary lane / on-ramp ends in this
  frame is not published with the data: the converter takes the largest Local_Y observed in that
  lane in the period (recorded in the pair record as ``lane_end_source: observed``).
- ``i-80``: NGSIM's I-80 frame; lanes 1 (HOV) .. 6 main, 7 on-ramp. Centres ASSUMED on a 12 ft
  (3.658 m) grid from the left edge; on-ramp end observed as above.
- ``us-101-commonroad``: the road frame of `shared/ngsim-commonroad` (its README): boundaries
  0 / 3.5 / 7.0 / 10.3 / 13.6 / 17.1 m, auxiliary lane to 20.8 m; lanes 6/7/8 one lateral lane;
  the auxiliary lane (and the on-ramp chain feeding it) ends at the off-ramp gore, x = 410.9 m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from comm_planner.errors import InputDataError

FT_M = 0.3048   # [m/ft], exact


@dataclass(frozen=True)
class SiteLayout:
    name: str
    centres_m: dict[int, float]               # lane -> centre y [m]
    widths_m: dict[int, float]                # lane -> width [m]
    mandatory_origin_lanes: tuple[int, ...]   # leaving one of these lanes is a forced merge
    lane_end_x_m: dict[int, float] = field(default_factory=dict)   # known lane ends [m]
    observed_end_lanes: tuple[int, ...] = ()  # lanes whose end is taken from the data
    assumed: str = ''                         # what in this layout is assumed

    def centre(self, lane: int) -> float:
        if lane not in self.centres_m:
            raise InputDataError(f'lane {lane} is not a lane of layout {self.name!r} '
                                 f'(known lanes: {sorted(self.centres_m)}).')
        return self.centres_m[lane]

    def width(self, origin: int, target: int) -> float:
        """Lane width seen by a change origin -> target: the mean of the two lanes' widths."""
        return 0.5 * (self.widths_m[origin] + self.widths_m[target])

    def kind_of(self, origin_lane: int) -> str:
        """'mandatory' when leaving a lane that ends (aux / on-ramp), else 'discretionary'."""
        return 'mandatory' if origin_lane in self.mandatory_origin_lanes else 'discretionary'

    def lane_end(self, lane: int, observed: dict[int, float] | None = None) -> float:
        """Where `lane` ends [m]; +inf for a through lane."""
        if lane in self.lane_end_x_m:
            return self.lane_end_x_m[lane]
        if lane in self.observed_end_lanes and observed and lane in observed:
            return observed[lane]
        return math.inf


_US101_MAIN = {1: 2.10, 2: 5.77, 3: 9.16, 4: 12.58, 5: 16.03}
_US101_W = 3.5   # [m], README value
_I80_W = 12.0 * FT_M
_CR_BOUNDS = (0.0, 3.5, 7.0, 10.3, 13.6, 17.1, 20.8)   # [m]


def _cr_centres() -> dict[int, float]:
    c = {i + 1: 0.5 * (_CR_BOUNDS[i] + _CR_BOUNDS[i + 1]) for i in range(6)}
    c[7] = c[8] = c[6]
    return c


def _cr_widths() -> dict[int, float]:
    w = {i + 1: _CR_BOUNDS[i + 1] - _CR_BOUNDS[i] for i in range(6)}
    w[7] = w[8] = w[6]
    return w


SITES: dict[str, SiteLayout] = {
    'us-101': SiteLayout(
        name='us-101',
        centres_m={**_US101_MAIN, 6: 16.03 + _US101_W, 7: 16.03 + _US101_W, 8: 16.03 + _US101_W},
        widths_m={lane: _US101_W for lane in range(1, 9)},
        mandatory_origin_lanes=(6, 7),
        observed_end_lanes=(6, 7),
        assumed='lanes 6-8 centre one lane width right of lane 5; aux/on-ramp end observed'),
    'i-80': SiteLayout(
        name='i-80',
        centres_m={lane: (lane - 0.5) * _I80_W for lane in range(1, 8)},
        widths_m={lane: _I80_W for lane in range(1, 8)},
        mandatory_origin_lanes=(7,),
        observed_end_lanes=(7,),
        assumed='lane centres on a 12 ft grid from the left edge; on-ramp end observed'),
    'us-101-commonroad': SiteLayout(
        name='us-101-commonroad',
        centres_m=_cr_centres(),
        widths_m=_cr_widths(),
        mandatory_origin_lanes=(6, 7),
        lane_end_x_m={6: 410.9, 7: 410.9},
        assumed='lanes 7/8 share the auxiliary lane centre (one lateral lane)'),
}

LOCATIONS = ('us-101', 'i-80', 'lankershim', 'peachtree')   # NGSIM `Location` values
FREEWAYS = ('us-101', 'i-80')                                # where lane changes are extracted

# Global_Time - 100 * Frame_ID per NGSIM period file (ms); from shared/ngsim/README.md.
PERIOD_OFFSETS_MS: dict[str, dict[int, str]] = {
    'us-101': {1118846978900: '0750am-0805am', 1118847842000: '0805am-0820am',
               1118848757000: '0820am-0835am'},
}

DEFAULT_LENGTH_M = 4.8   # ASSUMED passenger-car size where the source has none [m]
DEFAULT_WIDTH_M = 1.9


def layout_for(site: str, period: str) -> SiteLayout:
    """Layout of a pair; CommonRoad-derived periods (``USA_US101-...``) have their own frame."""
    if period.startswith('USA_US101'):
        return SITES['us-101-commonroad']
    if site not in SITES:
        raise InputDataError(f'unknown site {site!r}; known: {", ".join(FREEWAYS)}.')
    return SITES[site]
