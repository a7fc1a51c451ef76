"""convert.Timeline: which scene states a node compares with its (sim) clock (issue 9 soak).

Kills: a pair's second state refused as 'from the future' because the /clock of the new pair
was processed after it (the soak's miss at a pair change); and the opposite bug, a pair whose
stamps really are off the clock accepted forever.
"""
from __future__ import annotations

from types import SimpleNamespace

from comm_planner.nodes.convert import NEW_TIMELINE_GRACE, Timeline

S = 1_000_000_000


def _msg(pair: str, t_s: float) -> SimpleNamespace:
    ns = int(round(t_s * S))
    return SimpleNamespace(pair_id=pair, header=SimpleNamespace(
        stamp=SimpleNamespace(sec=ns // S, nanosec=ns % S)))


def test_first_state_of_each_pair_is_not_judged_and_the_rest_are_once_the_clock_agrees():
    tl = Timeline()
    assert not tl.judge(_msg('A', 100.0), now_ns=0, tolerance_s=0.5)       # first ever
    assert tl.judge(_msg('A', 100.1), now_ns=int(100.0 * S), tolerance_s=0.5)
    assert not tl.judge(_msg('B', 5000.0), now_ns=int(100.1 * S), tolerance_s=0.5)  # new pair
    assert tl.judge(_msg('B', 5000.1), now_ns=int(5000.0 * S), tolerance_s=0.5)
    assert not tl.judge(_msg('A', 100.0), now_ns=int(5000.1 * S), tolerance_s=0.5)  # looped


def test_states_of_a_new_pair_are_not_judged_while_the_clock_still_shows_the_old_pair():
    tl = Timeline()
    tl.judge(_msg('A', 100.0), now_ns=int(100.0 * S), tolerance_s=0.5)
    assert not tl.judge(_msg('B', 5000.0), now_ns=int(100.0 * S), tolerance_s=0.5)
    # the second and third states of B arrive before B's /clock: not judged
    assert not tl.judge(_msg('B', 5000.1), now_ns=int(100.0 * S), tolerance_s=0.5)
    assert not tl.judge(_msg('B', 5000.2), now_ns=int(100.1 * S), tolerance_s=0.5)
    # the clock caught up: judged from now on, even if the clock lags again later
    assert tl.judge(_msg('B', 5000.3), now_ns=int(5000.2 * S), tolerance_s=0.5)
    assert tl.judge(_msg('B', 5000.4), now_ns=int(100.0 * S), tolerance_s=0.5)


def test_states_of_a_new_pair_are_not_judged_while_the_clock_is_still_ahead_on_the_old_pair():
    """The soak's second miss: S008 after S002, whose clock was 539 s ahead of S008's stamps;
    the second state of S008 was refused as stale before S008's /clock arrived."""
    tl = Timeline()
    tl.judge(_msg('S002', 1000.0), now_ns=int(1000.0 * S), tolerance_s=0.5)
    assert not tl.judge(_msg('S008', 461.0), now_ns=int(1000.1 * S), tolerance_s=0.5)
    assert not tl.judge(_msg('S008', 461.1), now_ns=int(1000.1 * S), tolerance_s=0.5)
    assert tl.judge(_msg('S008', 461.2), now_ns=int(461.1 * S), tolerance_s=0.5)


def test_a_pair_whose_stamps_stay_off_the_clock_is_judged_after_the_grace():
    tl = Timeline()
    assert not tl.judge(_msg('A', 9e6), now_ns=0, tolerance_s=0.5)
    verdicts = [tl.judge(_msg('A', 9e6 + 0.1 * (k + 1)), now_ns=0, tolerance_s=0.5)
                for k in range(NEW_TIMELINE_GRACE + 3)]
    assert verdicts[:NEW_TIMELINE_GRACE] == [False] * NEW_TIMELINE_GRACE
    assert all(verdicts[NEW_TIMELINE_GRACE:])
