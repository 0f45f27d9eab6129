"""Link bookkeeping without sockets: liveness, interval requests, COMMAND_ACK retries, filtering."""

from __future__ import annotations

from harness import FakeTransport, single_link_map
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.link import AckTracker, AutopilotLink, LinkCounters, LinkSettings, LinkState

AUTOPILOT = mavlink2.MAVLink(None, 1, 1)


def heartbeat(sender=AUTOPILOT) -> bytes:
    return mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3).pack(sender)


def sent_messages(transport):
    parser = mavlink2.MAVLink(None)
    return [m for data in transport.sent for m in parser.parse_buffer(data) or []]


def make_link(**settings):
    transport = FakeTransport()
    spec = single_link_map('udpout:127.0.0.1:9', 'px4_set_actuator').links[0]
    link = AutopilotLink(spec, LinkSettings(**settings), now=0.0, transport=transport)
    return link, transport


def test_liveness_follows_heartbeats_and_requests_intervals_on_link_up():
    link, transport = make_link(link_timeout=3.0, telemetry_rates={'ODOMETRY': 50.0, 'SYS_STATUS': 2.0})
    link.service(0.0)
    assert link.state is LinkState.CONNECTING
    assert [m.get_type() for m in sent_messages(transport)] == ['HEARTBEAT']
    hb = sent_messages(transport)[0]
    assert (hb.type, hb.get_srcSystem(), hb.get_srcComponent()) == (mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 255, 191)
    transport.sent.clear()
    transport.inbox.append((heartbeat(), 'ap'))
    link.poll(0.5)
    link.service(0.5)
    assert link.state is LinkState.UP
    requests = [m for m in sent_messages(transport) if m.get_type() == 'COMMAND_LONG']
    assert [(m.command, m.param1, m.param2) for m in requests] == [
        (mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_ODOMETRY, 20000.0),
        (mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_SYS_STATUS, 500000.0),
    ]
    link.service(3.4)
    assert link.state is LinkState.UP
    link.service(3.6)
    assert link.state is LinkState.DOWN and 'no heartbeat' in link.last_error
    transport.inbox.append((heartbeat(), 'ap'))
    link.poll(4.0)
    link.service(4.0)
    assert link.state is LinkState.UP


def test_heartbeat_period():
    link, transport = make_link(heartbeat_period=1.0)
    for k in range(50):
        link.service(k * 0.1)  # 0 .. 4.9 s
    assert [m.get_type() for m in sent_messages(transport)] == ['HEARTBEAT'] * 5


def test_ack_tracker_retries_supersedes_and_gives_up():
    counters = LinkCounters()
    tracker = AckTracker(timeout=0.1, max_retries=2, counters=counters)
    msg = mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_DO_SET_ACTUATOR, 0, 0, 0, 0, 0, 0, 0, 0)
    tracker.sent((187, 0), msg, 0.0)
    assert tracker.due(0.05) == []
    assert [p.attempts for p in tracker.due(0.1)] == [2] and msg.confirmation == 1
    assert [p.attempts for p in tracker.due(0.2)] == [3] and msg.confirmation == 2
    assert tracker.due(0.31) == [] and counters.ack_timeouts == 1 and counters.retries == 2
    tracker.sent((187, 0), msg, 1.0)
    tracker.sent((187, 0), msg, 1.01)
    assert counters.superseded == 1 and len(tracker.pending) == 1
    assert tracker.acknowledge(mavlink2.MAV_CMD_DO_SET_SERVO, 0) is None  # unsolicited
    assert tracker.acknowledge(187, mavlink2.MAV_RESULT_IN_PROGRESS) is None
    assert tracker.acknowledge(187, mavlink2.MAV_RESULT_ACCEPTED) is not None
    assert counters.acks_accepted == 1 and not tracker.pending


def test_foreign_and_malformed_are_counted_not_accepted():
    link, transport = make_link()
    other = mavlink2.MAVLink(None, 42, 1)
    other_component = mavlink2.MAVLink(None, 1, 154)
    good = heartbeat()
    corrupted = bytearray(good)
    corrupted[-1] ^= 0xFF
    transport.inbox += [
        (heartbeat(other), 'x'),
        (heartbeat(other_component), 'x'),
        (bytes(corrupted), 'x'),
        (b'\x00\x01garbage', 'x'),
        (good, 'ap'),
    ]
    accepted = link.poll(0.0)
    assert [m.get_type() for m in accepted] == ['HEARTBEAT']
    assert (link.counters.foreign_messages, link.counters.accepted, link.counters.datagrams) == (2, 1, 5)
    assert link.counters.malformed == 2


def test_tcp_link_connects_and_exchanges_heartbeats():
    import socket
    import time

    from modular_vtol_allocator.mavlink.transport import TcpTransport

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(('127.0.0.1', 0))
    server.listen(1)
    spec = single_link_map(f'tcp:127.0.0.1:{server.getsockname()[1]}', 'ardupilot_rc_override').links[0]
    link = AutopilotLink(spec, LinkSettings(heartbeat_period=0.05))
    peer, _ = server.accept()
    try:
        assert isinstance(link.transport, TcpTransport)
        peer.sendall(heartbeat() + heartbeat()[:5])  # one frame and a partial one: a stream, not datagrams
        deadline = time.monotonic() + 5.0
        while link.state is not LinkState.UP and time.monotonic() < deadline:
            link.poll(time.monotonic())
            link.service(time.monotonic())
            time.sleep(0.01)
        peer.settimeout(5.0)
        received = mavlink2.MAVLink(None).parse_buffer(peer.recv(4096)) or []
    finally:
        link.close()
        peer.close()
        server.close()
    assert link.state is LinkState.UP and link.counters.malformed == 0
    assert received and received[0].get_type() == 'HEARTBEAT' and received[0].get_srcSystem() == 255
