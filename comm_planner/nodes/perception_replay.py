"""perception_replay: plays pair bags onto `scene_state` as the perception of a live vehicle.

Reads rosbag2 MCAP folders (one per pair, `bags/<pair_id>/`) with rosbags and publishes the
recorded CDR bytes of `/scene_state` unchanged (raw publish: no decode / re-encode, so the
stamps and values the nodes see are exactly the logged ones) at the log's rate times `rate`,
or frame by frame as fast as the planner answers (`as_fast_as_planner`). Publishes `/clock`
(rosgraph_msgs/Clock) with each frame's log stamp so the other nodes can run on sim time.
Can loop, pause (parameter `paused`), select pairs (`pairs`) from a folder of bags, and reports
what it plays on the log and on `status`.

Publishes: scene_state (SceneState), /clock (Clock), status (PlannerStatus).
Subscribes: decision (Decision), beliefs (Beliefs): used when as_fast_as_planner is set.
"""
from __future__ import annotations

import functools
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.node import Node

from comm_planner.errors import BagError
from comm_planner.nodes.common import (LATEST_QOS, OK, STREAM_QOS, WARN, StatusReporter,
                                       ns_to_stamp, run_node, stamp_ns)
from comm_planner.nodes.params import Param, ParamSet

SCENE_TOPIC = '/scene_state'


@dataclass
class PairFrames:
    """The scene-state frames of one pair bag: log stamps [ns] and raw CDR bytes."""

    pair_id: str
    bag: Path
    stamps_ns: list[int]
    raw: list[bytes]


def find_bags(root: str | Path) -> list[Path]:
    """A pair bag folder or a folder of them -> sorted bag folders, each checked against the
    SHA-256 of its pair.yaml (io.bagio.verify_pair_bag: a bag without pair.yaml, or whose bytes
    changed, is refused with the command that replaces it)."""
    from comm_planner.io.bagio import verify_pair_bag
    p = Path(root)
    if p.is_file():
        raise BagError(f'{p}: is a file, not a folder; give the pair bag folder that holds it '
                       f'({p.parent}) or a folder of them, e.g. bags/.')
    if (p / 'metadata.yaml').is_file():
        bags = [p]
    elif not p.is_dir():
        raise BagError(f'{p}: no such bag folder; give a rosbag2 folder (with metadata.yaml) '
                       'or a folder of them, e.g. bags/.')
    else:
        bags = sorted(d for d in p.iterdir() if (d / 'metadata.yaml').is_file())
    if not bags:
        raise BagError(f'{p}: holds no rosbag2 folders (no */metadata.yaml).')
    for bag in bags:
        verify_pair_bag(bag)
    return bags


def header_stamp_ns(raw: bytes | memoryview) -> int:
    """header.stamp of a CDR-encoded message whose first field is a std_msgs/Header [ns]."""
    if len(raw) < 12:
        raise BagError('message too short for a CDR header.')
    endian = '<' if raw[1] == 1 else '>'   # CDR encapsulation: 0x0001 little endian
    sec, nanosec = struct.unpack_from(endian + 'iI', raw, 4)
    return sec * 1_000_000_000 + nanosec


def read_frames(bag: Path) -> PairFrames:
    """All /scene_state messages of one bag, in log order, as raw CDR."""
    from rosbags.rosbag2 import Reader

    from comm_planner.io.bagio import verify_pair_bag
    verify_pair_bag(bag)
    try:
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if c.topic == SCENE_TOPIC]
            if not conns:
                raise BagError(f'{bag}: has no {SCENE_TOPIC} topic; topics: '
                               f'{sorted({c.topic for c in reader.connections})}.')
            stamps, raw = [], []
            for _, _t_ns, data in reader.messages(connections=conns):
                stamps.append(header_stamp_ns(data))
                raw.append(bytes(data))
    except BagError:
        raise
    except Exception as exc:  # rosbags raises several types for broken bags
        raise BagError(f'{bag}: cannot read the bag ({exc}).') from exc
    if not raw:
        raise BagError(f'{bag}: {SCENE_TOPIC} holds no messages.')
    order = sorted(range(len(stamps)), key=stamps.__getitem__)
    return PairFrames(bag.name, bag, [stamps[i] for i in order], [raw[i] for i in order])


def _check_bag(value: str, _: dict) -> str | None:
    try:
        find_bags(value)
    except BagError as exc:
        return str(exc)
    return None


PARAMS = (
    Param('bag', 'bags', 'rosbag2 folder of one pair, or a folder of pair bags.',
          read_only=True, check=_check_bag),
    Param('pairs', [''], 'pair ids (bag folder names) to play; empty = all.'),
    Param('rate', 1.0, 'replay speed as a multiple of the log rate (10 Hz log: 1.0 = 10 Hz).',
          min=0.01, max=1000.0),
    Param('as_fast_as_planner', False,
          'publish the next frame as soon as the planner has answered the previous one '
          '(ignores rate).'),
    Param('sync_topics', ['decision', 'beliefs'],
          'as_fast_as_planner: wait for a message with the frame stamp on each of these topics '
          '(those that have a publisher) before the next frame.', read_only=True,
          check=lambda v, _: None if set(v) <= {'decision', 'beliefs'} else
          'sync_topics may hold decision and beliefs only.'),
    Param('planner_timeout_s', 20.0,
          'as_fast_as_planner: wall time to wait for the decision before going on.',
          min=0.01, max=60.0),
    Param('loop', False, 'start again from the first pair after the last one.'),
    Param('paused', False, 'hold playback (set to false to resume).'),
    Param('publish_clock', True, 'publish /clock with the log stamps (for use_sim_time).',
          read_only=True),
    Param('wait_for_subscribers', 0,
          'do not start before scene_state has this many subscribers (discovery).',
          min=0, max=100),
    Param('wait_timeout_s', 10.0, 'give up waiting for subscribers after this long.',
          min=0.0, max=600.0),
    Param('exit_at_end', True, 'end the node after the last frame (unless loop).'),
)


class PerceptionReplay(Node):
    """Bag player; playback runs in its own thread, the executor serves parameters."""

    def __init__(self) -> None:
        super().__init__('perception_replay')
        from comm_planner_msgs.msg import Beliefs, Decision, SceneState
        from rosgraph_msgs.msg import Clock
        self._clock_cls = Clock
        self.p = ParamSet(self, PARAMS, self._on_change)
        self.status = StatusReporter(self)
        self.pub = self.create_publisher(SceneState, 'scene_state', STREAM_QOS)
        self.clock_pub = (self.create_publisher(Clock, '/clock', LATEST_QOS)
                          if self.p['publish_clock'] else None)
        self._answered = threading.Event()
        self._waiting_ns = -1
        self._seen: set[str] = set()
        self._sync_subs = {}
        for topic in self.p['sync_topics']:
            cls = Decision if topic == 'decision' else Beliefs
            self._sync_subs[topic] = self.create_subscription(
                cls, topic, functools.partial(self._on_answer, topic), STREAM_QOS)
        self.bags = find_bags(self.p['bag'])
        self._wake = threading.Event()
        self.done = False
        self.exit_code = 0
        self.played = 0
        self.timeouts = 0
        self.status.diagnostics.values_from(lambda: {'played': self.played,
                                                     'timeouts': self.timeouts})
        self._stop = threading.Event()
        self.get_logger().info(
            f'{len(self.bags)} bag(s) under {self.p["bag"]}: '
            f'{", ".join(b.name for b in self.bags[:8])}{" ..." if len(self.bags) > 8 else ""}')
        self._thread = threading.Thread(target=self._play_all, daemon=True)
        self._thread.start()

    # -- callbacks ----------------------------------------------------------------------------
    def _on_change(self, changed: dict) -> None:
        self.get_logger().info(f'parameters changed: {changed}')
        self._wake.set()

    def _on_answer(self, topic: str, msg: Any) -> None:
        if stamp_ns(msg.header.stamp) != self._waiting_ns:
            return
        self._seen.add(topic)
        want = {t for t, sub in self._sync_subs.items() if self.count_publishers(t) > 0}
        if want <= self._seen:
            self._answered.set()

    # -- playback -----------------------------------------------------------------------------
    def _selected(self) -> list[Path]:
        want = {s for s in self.p['pairs'] if s}
        return [b for b in self.bags if not want or b.name in want]

    def _play_all(self) -> None:
        try:
            self._wait_for_subscribers()
            while not self._stop.is_set():
                bags = self._selected()
                if not bags:
                    self.status.set(WARN, f'no bag matches pairs={self.p["pairs"]}')
                    if self._stop.wait(1.0):
                        return
                    continue
                for bag in bags:
                    if self._stop.is_set():
                        return
                    self._play(read_frames(bag))
                if not self.p['loop']:
                    break
            if self._stop.is_set():   # stopped mid-pass: never reported as finished
                self.status.set(WARN, f'stopped after {self.played} frames (not finished)')
                return
            self.status.set(OK, f'finished: {self.played} frames from {len(self._selected())} '
                                f'pair(s)')
            self.get_logger().info(f'finished: played {self.played} frames'
                                   + (f', {self.timeouts} planner timeouts'
                                      if self.timeouts else ''))
            if self.p['exit_at_end'] and not self.p['loop']:
                self.status.force_update()   # /diagnostics with the final counts
                time.sleep(0.2)   # let the last messages leave before the node goes away
                self.done = True
        except BagError as exc:
            self.get_logger().error(str(exc))
            self.status.set(2, str(exc))
            self.status.force_update()
            self.exit_code = 2
            self.done = True

    def _wait_for_subscribers(self) -> None:
        n = self.p['wait_for_subscribers']
        if n <= 0:
            return
        t_end = time.monotonic() + self.p['wait_timeout_s']
        while self.pub.get_subscription_count() < n and time.monotonic() < t_end:
            if self._stop.wait(0.02):
                return
        got = self.pub.get_subscription_count()
        if got < n:
            self.get_logger().warning(f'only {got} of {n} scene_state subscribers after '
                                      f'{self.p["wait_timeout_s"]} s; playing anyway')

    def _play(self, pf: PairFrames) -> None:
        n = len(pf.raw)
        dur_s = (pf.stamps_ns[-1] - pf.stamps_ns[0]) * 1e-9
        self.get_logger().info(f'playing {pf.pair_id}: {n} frames, {dur_s:.1f} s of log '
                               f'from {pf.bag}, rate {self.p["rate"]}x'
                               + (' (as fast as the planner)' if self.p['as_fast_as_planner']
                                  else ''))
        base_log = pf.stamps_ns[0]
        base_wall = time.monotonic()
        rate = self.p['rate']
        for i in range(n):
            # pause: hold, then re-base timing so that playback resumes without a burst
            if self.p['paused']:
                self.status.set(OK, f'paused at {pf.pair_id} frame {i}/{n}')
                while self.p['paused'] and not self._stop.is_set():
                    self._wake.wait(0.1)
                    self._wake.clear()
                base_log, base_wall, rate = pf.stamps_ns[i], time.monotonic(), self.p['rate']
            if self._stop.is_set():
                return
            if self.p['rate'] != rate:   # live rate change: re-base at this frame
                base_log, base_wall, rate = pf.stamps_ns[i], time.monotonic(), self.p['rate']
            if not self.p['as_fast_as_planner']:
                due = base_wall + (pf.stamps_ns[i] - base_log) * 1e-9 / rate
                delay = due - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return
            self._publish(pf.stamps_ns[i], pf.raw[i])
            if i % 50 == 0:
                self.status.set(OK, f'playing {pf.pair_id} frame {i + 1}/{n}')
            if self.p['as_fast_as_planner']:
                if not self._answered.wait(self.p['planner_timeout_s']):
                    self.timeouts += 1
                    self.get_logger().warning(
                        f'no decision for {pf.pair_id} frame {i} within '
                        f'{self.p["planner_timeout_s"]} s; going on', throttle_duration_sec=5.0)
                base_log, base_wall = pf.stamps_ns[i], time.monotonic()

    def _publish(self, t_ns: int, raw: bytes) -> None:
        self._answered.clear()
        self._seen = set()
        self._waiting_ns = t_ns
        if self.clock_pub is not None:
            self.clock_pub.publish(self._clock_cls(clock=ns_to_stamp(t_ns)))
        self.pub.publish(raw)
        self.played += 1

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    return run_node(PerceptionReplay, args)


if __name__ == '__main__':
    raise SystemExit(main())
