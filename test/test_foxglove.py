"""Foxglove live view: real WebSocket clients against foxglove_bridge during a replay.

The clients (test/foxglove_support.py) speak the Foxglove WebSocket protocol; what they receive
is checked against what the nodes published over DDS (an rclpy probe with raw subscriptions), the
bag the replay played, and the MCAP the monitor recorded in the same run. Payloads are decoded
with the type store of the bags (io.msgtypes) and with rclpy, independently.
"""
from __future__ import annotations

import re
import socket
import subprocess
import sys
import time

import pytest
from foxglove_support import LEGACY_SUBPROTOCOL, SUBPROTOCOL, FoxgloveClient
from nodes_support import REPO, Probe, smallest_bag, start_nodes, write_weights

pytestmark = pytest.mark.ros

STREAMS = ('/scene_state', '/beliefs', '/decision', '/planned_path', '/comm_planes')
SERVING = re.compile(r'foxglove_bridge: serving (\d+) topics on (ws://[\d.]+:(\d+))')


def bag_frames(bag) -> list[tuple[int, bytes]]:
    """(stamp ns, raw CDR) of the bag's scene states, as stored."""
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/scene_state']
        return [(int(t), bytes(raw)) for _, t, raw in reader.messages(connections=conns)]


def status_texts(client: FoxgloveClient, node: str) -> list[str]:
    from comm_planner.io.msgtypes import get_comm_typestore
    ts = get_comm_typestore()
    out = []
    for raw in client.payloads('/status'):
        m = ts.deserialize_cdr(raw, 'comm_planner_msgs/msg/PlannerStatus')
        if m.node == node:
            out.append(m.message)
    return out


def wait_status(client: FoxgloveClient, text: str, timeout_s: float = 30.0) -> None:
    client.wait(lambda: any(text in s for s in status_texts(client, 'foxglove_bridge')),
                timeout_s, f'foxglove_bridge status "{text}" '
                f'(last: {status_texts(client, "foxglove_bridge")[-1:]})')


def spin_until(probe: Probe, cond, timeout_s: float, what: str, counts) -> None:
    """probe.spin_until, failing fast with the message counts at the time of the timeout."""
    try:
        probe.spin_until(cond, timeout_s, what)
    except AssertionError as exc:
        raise AssertionError(f'{exc}; counts: {counts()}') from None


def test_clients_get_the_bytes_the_nodes_published(ros_env, tmp_path):
    from comm_planner_msgs.msg import CommPlanes
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message

    from comm_planner.io.msgtypes import get_comm_typestore
    from comm_planner.nodes.comm_monitor import RECORD_TOPICS
    from comm_planner.nodes.common import STATUS_QOS
    from comm_planner.nodes.messages import message_class
    from comm_planner.nodes.runner import ProcessGroup

    ts = get_comm_typestore()
    bag = smallest_bag()
    weights = write_weights(tmp_path / 'weights.yaml', bag)
    frames = bag_frames(bag)
    n_frames = len(frames)
    rec = tmp_path / 'rec'

    probe = Probe(ros_env.domain_id)
    got: dict[str, list[bytes]] = {}
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    for topic, type_name in RECORD_TOPICS.items():
        name = probe.node.resolve_topic_name(topic)
        box: list[bytes] = got.setdefault(name, [])
        qos = STATUS_QOS if topic == 'status' else keep_all
        if topic == '/clock':
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        probe.node.create_subscription(message_class(type_name), topic,
                                       lambda raw, b=box: b.append(bytes(raw)), qos, raw=True)
    lines: list[str] = []
    group = ProcessGroup(lambda name, line: lines.append(f'[{name}] {line}'))
    common = {'use_sim_time': True, 'weights_path': str(weights), 'max_input_age_s': 30.0}
    clients: list[FoxgloveClient] = []
    try:
        start_nodes(group, ['belief_updater', 'planner', 'comm_monitor', 'foxglove_bridge'], {
            'belief_updater': common,
            'planner': {**common, 'beliefs_wait_s': 5.0},
            'comm_monitor': {'use_sim_time': True, 'record_path': str(rec)},
            'foxglove_bridge': {'use_sim_time': True, 'port': 0}})
        probe.spin_until(lambda: any(SERVING.search(ln) for ln in lines), 90.0,
                         'the bridge to serve')
        m = next(SERVING.search(ln) for ln in lines if SERVING.search(ln))
        assert m.group(1) == str(len(RECORD_TOPICS)) and m.group(2).startswith('ws://127.0.0.1:')
        url = m.group(2)

        # -- first client: handshake, server info, advertised channels with ros2msg schemas
        c1 = FoxgloveClient(url)   # offers both names, as current Foxglove apps do
        clients.append(c1)
        assert c1.subprotocol == SUBPROTOCOL
        # a client that offers only the spec's original name is refused at the handshake
        from websockets.exceptions import InvalidStatus
        with pytest.raises(InvalidStatus, match='400'):
            FoxgloveClient(url, subprotocols=(LEGACY_SUBPROTOCOL,))
        c1.wait(lambda: c1.server_info is not None and len(c1.topics()) == len(RECORD_TOPICS),
                30.0, 'serverInfo and the advertised channels')
        assert c1.server_info['name'] == 'comm_planner'
        assert 'time' in c1.server_info['capabilities']
        advertised = c1.topics()
        assert set(advertised) == {probe.node.resolve_topic_name(t) for t in RECORD_TOPICS}
        for topic, type_name in RECORD_TOPICS.items():
            ch = advertised[probe.node.resolve_topic_name(topic)]
            assert (ch['encoding'], ch['schemaEncoding'], ch['schemaName']) == \
                ('cdr', 'ros2msg', type_name)
            assert ch['schema'] == ts.generate_msgdef(type_name, ros_version=2)[0]
        assert 'MSG: visualization_msgs/Marker' in advertised['/markers']['schema']
        c1.subscribe(sorted(advertised))

        # -- discovery: the bridge's and the probe's subscriptions are matched with the nodes
        n = probe.node
        probe.spin_until(lambda: all(
            'foxglove_bridge' in {i.node_name for i in n.get_subscriptions_info_by_topic(t)}
            for t in got) and n.count_subscribers('scene_state') >= 5
            and n.count_subscribers('decision') >= 4 and n.count_publishers('comm_planes') >= 1
            and n.count_publishers('beliefs') >= 1, 90.0, 'node discovery')
        wait_status(c1, '1 client(s) subscribed (8 subscriptions)')
        start_nodes(group, ['perception_replay'], {'perception_replay': {
            'bag': str(bag), 'as_fast_as_planner': True, 'planner_timeout_s': 20.0,
            'wait_for_subscribers': 5}})

        # -- mid-run: a second client joins; a third joins and drops its connection abruptly
        spin_until(probe, lambda: len(c1.payloads('/comm_planes')) >= n_frames // 3, 600.0,
                   f'a third of the {n_frames} plane values at the first client', c1.counts)
        c2 = FoxgloveClient(url, subprotocols=(SUBPROTOCOL,))
        clients.append(c2)
        assert c2.subprotocol == SUBPROTOCOL
        c2.wait(lambda: '/comm_planes' in c2.topics(), 30.0, 'channels at the second client')
        c2.subscribe(['/comm_planes', '/clock'])
        c3 = FoxgloveClient(url)
        c3.wait(lambda: len(c3.topics()) == len(RECORD_TOPICS), 30.0, 'channels at client 3')
        c3.subscribe(sorted(advertised))
        spin_until(probe, lambda: len(c3.payloads('/scene_state')) >= 3, 120.0,
                   'scene states at the third client', c3.counts)
        c3.abort()
        wait_status(c1, '2 client(s) subscribed (10 subscriptions)', 60.0)

        probe.spin_until(lambda: not group.alive('perception_replay'), 600.0,
                         'perception_replay to end at the end of the bag')
        assert group.returncode('perception_replay') == 0
        # every stream is one message per frame (the planner plans every frame here): wait
        # for all of them at the probe, or the comparison below races the last arrivals
        spin_until(probe, lambda: all(len(got[t]) >= n_frames for t in STREAMS), 60.0,
                   f'all {n_frames} frames at the probe',
                   lambda: {t: len(v) for t, v in got.items()})
        c1.wait(lambda: all(len(c1.payloads(t)) >= len(got[t]) for t in STREAMS), 60.0,
                f'the first client to catch up with the probe '
                f'{ {t: len(got[t]) for t in STREAMS} }')
        c2.close()
        wait_status(c1, '1 client(s) subscribed (8 subscriptions)')
        for name in ('belief_updater', 'planner', 'comm_monitor', 'foxglove_bridge'):
            assert group.alive(name), f'{name} died: {group.children[name].lines[-5:]}'
    finally:
        for c in clients:
            c.close()
        codes = group.stop()
        probe.close()
    assert codes['foxglove_bridge'] == 0, (codes, lines[-30:])
    assert any('foxglove_bridge: stopped serving' in ln for ln in lines), lines[-10:]
    assert sum('unsubscribed from' in ln and '[foxglove_bridge]' in ln for ln in lines) >= 10

    # the first client got every message of the streams, byte for byte, in order; the scene
    # states are the bag's bytes (what DDS carried, not a re-encoding)
    for topic in STREAMS:
        assert c1.payloads(topic) == got[topic], (topic, len(c1.payloads(topic)),
                                                  len(got[topic]))
    assert c1.payloads('/scene_state') == [raw for _, raw in frames]
    assert len(c1.payloads('/comm_planes')) == n_frames
    # decoded with the bags' type store, equal to what rclpy decodes from the probe's copy
    for raw_c, raw_p in zip(c1.payloads('/comm_planes'), got['/comm_planes']):
        a = ts.deserialize_cdr(raw_c, 'comm_planner_msgs/msg/CommPlanes')
        b = deserialize_message(raw_p, CommPlanes)
        assert a.valid and b.valid and a.pair_id == b.pair_id
        for f in ('pride', 'inquiry', 'prejudice', 'pi_tendency', 'pp_tendency'):
            assert getattr(a, f) == getattr(b, f)
    # markers (keep-last-1 publishers) and status (transient local): each one is a message the
    # nodes published
    # (a keep-last-1 writer may overwrite a sample before a slow reader has it, so the probe
    # need not hold every marker array the bridge forwarded: require overlap, and that every one
    # decodes into the namespaces the probe saw)
    assert c1.payloads('/markers') and set(c1.payloads('/markers')) & set(got['/markers'])
    probe_ns = {m.ns for raw in got['/markers']
                for m in ts.deserialize_cdr(raw, 'visualization_msgs/msg/MarkerArray').markers}
    for raw in c1.payloads('/markers'):
        arr = ts.deserialize_cdr(raw, 'visualization_msgs/msg/MarkerArray')
        assert {m.ns for m in arr.markers} <= probe_ns
    assert {'perception_replay', 'belief_updater', 'planner', 'comm_monitor',
            'foxglove_bridge'} <= {ts.deserialize_cdr(r, 'comm_planner_msgs/msg/PlannerStatus')
                                   .node for r in c1.payloads('/status')}

    # sim time: the broadcast times are the replay's clock (the bag's stamps), in order; the
    # log times of the messages come from the same clock
    stamps = [t for t, _ in frames]
    assert c1.times and c1.times == sorted(c1.times) and set(c1.times) <= set(stamps)
    assert c1.times[-1] == stamps[-1]
    for topic in STREAMS:
        log_times = [t for t, _ in c1.messages[topic]]
        assert log_times == sorted(log_times) and stamps[0] <= log_times[-1] <= stamps[-1]

    # the client that joined mid-run got every plane value from its subscription on
    planes = got['/comm_planes']
    tail = c2.payloads('/comm_planes')
    assert 0 < len(tail) < n_frames and tail == planes[len(planes) - len(tail):]
    assert c2.times and set(c2.times) <= set(stamps)

    # the recording of the same run carries what Foxglove needs (checked with the mcap library)
    check_recording_opens_in_foxglove(rec, advertised, c1)


def check_recording_opens_in_foxglove(rec, advertised: dict, c1: FoxgloveClient) -> None:
    """Foxglove reads an MCAP file directly: per channel a `cdr` message encoding and a
    `ros2msg` schema named `pkg/msg/Type` whose text holds every dependency, log times in ns,
    and a summary (statistics, chunk indexes) for the timeline and seeking."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    files = list(rec.glob('*.mcap'))
    assert len(files) == 1, files
    with files[0].open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == 'ros2'
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes, 'no chunk index: Foxglove would scan the whole file'
        by_topic = {}
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
            assert schema.name == advertised[ch.topic]['schemaName']
            assert schema.data.decode() == advertised[ch.topic]['schema']   # live == recorded
            by_topic[ch.topic] = ch.id
        assert set(by_topic) == set(advertised)
        counts = summary.statistics.channel_message_counts
        for topic in STREAMS:
            assert counts[by_topic[topic]] == len(c1.payloads(topic)), topic
        raws: dict[str, list[bytes]] = {}
        n_decoded = 0
        t_prev = 0
        for _s, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            raws.setdefault(channel.topic, []).append(message.data)
            assert message.log_time >= t_prev
            t_prev = message.log_time
            n_decoded += decoded is not None
        assert n_decoded == summary.statistics.message_count
    for topic in STREAMS:
        assert raws[topic] == c1.payloads(topic), topic


def cli(env: dict, *args: str, timeout_s: float = 300.0) -> subprocess.Popen:
    from comm_planner.nodes.runner import child_env
    return subprocess.Popen([sys.executable, '-m', 'comm_planner.cli', *args],
                            env={**child_env(), **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO)


def test_run_foxglove_serves_and_a_port_in_use_is_a_clear_error(ros_env):
    bag = smallest_bag()
    # a port in use: the run stops at start-up with the reason, no traceback
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = cli(ros_env.env, 'run', '--bag', str(bag), '--foxglove', '--foxglove-port',
                   str(port), '--quiet')
        _out, err = proc.communicate(timeout=180)
    assert proc.returncode == 2, err[-2000:]
    assert 'foxglove_bridge exited with status 2 during start-up' in err
    assert f'127.0.0.1:{port}' in err and 'in use' in err and '--foxglove-port' in err
    assert 'Traceback' not in err

    # a free port: `run --foxglove` prints where it serves, a client gets the plane values,
    # and the server goes away with the run
    proc = cli(ros_env.env, 'run', '--bag', str(bag), '--foxglove', '--foxglove-port', '0',
               '--rate', '2.0', '--quiet')
    client = None
    try:
        url = None
        t_end = time.monotonic() + 120.0
        while url is None and time.monotonic() < t_end and proc.poll() is None:
            line = proc.stdout.readline()
            m = SERVING.search(line)
            url = m.group(2) if m else None
        assert url is not None, proc.stderr.read()[-2000:] if proc.poll() is not None else ''
        client = FoxgloveClient(url)
        client.wait(lambda: '/comm_planes' in client.topics(), 30.0, 'the channels')
        client.subscribe(['/comm_planes', '/markers', '/clock'])
        client.wait(lambda: len(client.payloads('/comm_planes')) >= 10, 300.0,
                    'plane values at the client')
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    # the run ended on its own with its summary; the bridge stopped cleanly (a compute node
    # that needs longer than the runner's SIGINT grace period on a loaded machine is SIGTERMed
    # and reported in 'exit codes': the runner's matter, not the bridge's)
    assert 'summary:' in out, err[-2000:]
    codes = err.split('exit codes', 1)[1] if 'exit codes' in err else ''
    assert proc.returncode == 0 or (codes and 'foxglove_bridge' not in codes), err[-2000:]
    client.wait(lambda: client.closed is not None, 30.0, 'the server to close the connection')
    assert client.times
    client.close()
