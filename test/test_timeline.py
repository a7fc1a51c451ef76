"""checks.Timeline: which scene states a node compares with its (sim) clock.

Kills: a pair's last state refused as 'from the future' / its age taken from another pair's
clock because the replay's /clock of the next pair was processed first (the soaks' misses, at
the last frame of S008, S019, S022 and S023); a new pair's first states refused while the clock
still shows the previous pair; and the opposite bugs: a stamp that jumps ahead of its own pair
accepted, a clock that stays off the stamps ignored forever.
"""
from __future__ import annotations

from types import SimpleNamespace

from comm_planner.nodes.checks import NEW_TIMELINE_GRACE, Timeline

S = 1_000_000_000
TOL = 0.5


def _msg(pair: str, t_s: float) -> SimpleNamespace:
    ns = int(round(t_s * S))
    return SimpleNamespace(pair_id=pair, header=SimpleNamespace(
        stamp=SimpleNamespace(sec=ns // S, nanosec=ns % S)))


def _ns(t_s: float) -> int:
    return int(round(t_s * S))


def test_first_state_of_each_pair_is_not_judged_and_the_rest_are_while_the_clock_agrees():
    tl = Timeline()
    assert not tl.judge(_msg('A', 100.0), _ns(0.0), TOL)             # first ever
    assert tl.judge(_msg('A', 100.1), _ns(100.0), TOL)
    assert not tl.judge(_msg('B', 5000.0), _ns(100.1), TOL)          # new pair
    assert tl.judge(_msg('B', 5000.1), _ns(5000.0), TOL)
    assert not tl.judge(_msg('A', 100.0), _ns(5000.1), TOL)          # looped back


def test_last_state_of_a_pair_after_the_next_pairs_clock_is_not_judged_either_way():
    """The soaks: S023's last frame after the loop's /clock of S001 (clock 2430 s behind),
    S008's last frame after the /clock of S019 (539 s ahead)."""
    for clock_s in (100.0 - 2430.0, 100.0 + 539.1):
        tl = Timeline()
        tl.judge(_msg('S023', 99.8), _ns(99.8), TOL)
        assert tl.judge(_msg('S023', 99.9), _ns(99.8), TOL)
        assert not tl.judge(_msg('S023', 100.0), _ns(clock_s), TOL)


def test_second_state_of_a_new_pair_is_not_judged_while_the_clock_still_shows_the_old_pair():
    tl = Timeline()
    tl.judge(_msg('A', 100.0), _ns(100.0), TOL)
    assert not tl.judge(_msg('B', 5000.0), _ns(100.0), TOL)
    assert not tl.judge(_msg('B', 5000.1), _ns(100.0), TOL)
    assert tl.judge(_msg('B', 5000.2), _ns(5000.1), TOL)              # the clock caught up


def test_a_stamp_that_jumps_ahead_of_its_own_pair_is_judged():
    tl = Timeline()
    tl.judge(_msg('A', 100.0), _ns(100.0), TOL)
    assert tl.judge(_msg('A', 110.0), _ns(100.0), TOL)                # 10 s ahead: judged
    assert tl.judge(_msg('A', 99.0), _ns(100.0), TOL)                 # out of order: judged


def test_a_clock_that_stays_off_the_stamps_is_judged_after_the_grace():
    tl = Timeline()
    assert not tl.judge(_msg('A', 9e6), _ns(0.0), TOL)
    verdicts = [tl.judge(_msg('A', 9e6 + 0.1 * (k + 1)), _ns(0.0), TOL)
                for k in range(NEW_TIMELINE_GRACE + 2)]
    assert verdicts[:NEW_TIMELINE_GRACE - 1] == [False] * (NEW_TIMELINE_GRACE - 1)
    assert verdicts[NEW_TIMELINE_GRACE - 1]


def test_a_jump_back_of_more_than_two_seconds_in_a_pair_starts_a_new_pass():
    """Kills: a looped pair's first state judged against the clock that still shows the end of
    the previous pass (and refused as out of order by the nodes); a small step back, or one
    behind a state the node refused (not accepted), stays an ordinary, judged state."""
    tl = Timeline()
    tl.judge(_msg('A', 100.0), _ns(100.0), TOL)
    tl.judge(_msg('A', 115.0), _ns(115.0), TOL, _ns(100.0))
    assert not tl.judge(_msg('A', 100.0), _ns(115.0), TOL, _ns(115.0)) and tl.new_pass
    assert not tl.judge(_msg('A', 100.1), _ns(115.0), TOL, _ns(100.0)) and not tl.new_pass
    assert tl.judge(_msg('A', 100.2), _ns(100.2), TOL, _ns(100.1))    # the clock rewound too
    assert tl.judge(_msg('A', 99.0), _ns(100.2), TOL, _ns(100.2)) and not tl.new_pass
