"""10^4 malformed, random and foreign packets: ignored, counted, no crash, no bad output."""

from __future__ import annotations

import random
import socket

import numpy as np
from harness import (
    COMMAND_ROW,
    FAST_LINK,
    LOOPBACK,
    FakeTransport,
    drive,
    expected_pwm,
    make_bridge,
    single_link_map,
)
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.bridge import MavlinkBridge

PACKETS = 10_000
TARGET = (1, 1)
SEED = 7

#: Message classes the fuzzer fills with random fields.
FUZZ_CLASSES = [
    mavlink2.MAVLink_heartbeat_message,
    mavlink2.MAVLink_odometry_message,
    mavlink2.MAVLink_attitude_quaternion_message,
    mavlink2.MAVLink_local_position_ned_message,
    mavlink2.MAVLink_command_ack_message,
    mavlink2.MAVLink_servo_output_raw_message,
    mavlink2.MAVLink_actuator_output_status_message,
    mavlink2.MAVLink_sys_status_message,
]


#: Integer C types -> (signed, bits).
INTEGER_TYPES = {
    'int8_t': 8,
    'uint8_t': 8,
    'int16_t': 16,
    'uint16_t': 16,
    'int32_t': 32,
    'uint32_t': 32,
    'int64_t': 64,
    'uint64_t': 64,
}
SPECIAL_FLOATS = [float('nan'), float('inf'), -float('inf'), 0.0, 1e30, -1e-30]


def _random_scalar(rng: random.Random, ctype: str):
    if ctype in ('float', 'double'):
        return rng.choice(SPECIAL_FLOATS) if rng.random() < 0.3 else rng.uniform(-1e4, 1e4)
    bits = INTEGER_TYPES[ctype]
    if ctype.startswith('u'):
        return rng.randrange(0, 2**bits)
    return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))


def random_message(rng: random.Random):
    """A message of a random class in FUZZ_CLASSES with random fields of the right C types."""
    cls = rng.choice(FUZZ_CLASSES)
    fields = []
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=False):
        length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if ctype == 'char':
            fields.append(bytes(rng.randrange(32, 127) for _ in range(max(length, 1))))
        elif length:
            fields.append([_random_scalar(rng, ctype) for _ in range(length)])
        else:
            fields.append(_random_scalar(rng, ctype))
    return cls(*fields)


def fuzz_packets(rng: random.Random, n: int):
    """(bytes, kind) with kind in malformed / foreign / target."""
    senders = {sysid: mavlink2.MAVLink(None, sysid, 1) for sysid in (2, 42, 254, 255)}
    target = mavlink2.MAVLink(None, *TARGET)
    packets = []
    for k in range(n):
        choice = k % 5
        if choice == 0:  # random bytes, sometimes with a MAVLink start marker
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            if rng.random() < 0.5:
                data = bytes([rng.choice((0xFD, 0xFE))]) + data
            packets.append((data, 'malformed'))
        elif choice == 1:  # valid frame with a flipped byte (CRC fails) or truncated
            data = bytearray(random_message(rng).pack(senders[42]))
            if rng.random() < 0.5:
                data[rng.randrange(1, len(data))] ^= 1 << rng.randrange(8)  # after the start marker
            else:
                data = data[: rng.randrange(1, len(data))]
            packets.append((bytes(data), 'malformed'))
        elif choice in (2, 3):  # valid message from another system
            packets.append((random_message(rng).pack(rng.choice(list(senders.values()))), 'foreign'))
        else:  # valid message of the target system with random (often non-finite) fields
            packets.append((random_message(rng).pack(target), 'target'))
    return packets


def test_core_counts_every_packet():
    rng = random.Random(SEED)
    transport = FakeTransport()
    output_map = single_link_map('udpout:127.0.0.1:9', 'ardupilot_rc_override')
    bridge = MavlinkBridge(output_map, link_settings=FAST_LINK, now=0.0, transports={'fc': transport})
    link = bridge.link('fc')
    packets = fuzz_packets(rng, PACKETS)
    states = 0
    for k in range(0, PACKETS, 50):
        transport.inbox = [(data, 'x') for data, _ in packets[k : k + 50]]
        bridge.submit(np.array([COMMAND_ROW]), now=k * 1e-4)
        result = bridge.step(now=k * 1e-4)
        if result.state is not None:
            states += 1
            for v in (
                result.state.position,
                result.state.velocity,
                result.state.rotation,
                result.state.angular_velocity,
            ):
                assert np.all(np.isfinite(v))
    counters = link.counters
    kinds = [kind for _, kind in packets]
    assert counters.datagrams == PACKETS
    assert counters.foreign_messages == kinds.count('foreign')
    assert counters.accepted == kinds.count('target')
    assert counters.malformed == kinds.count('malformed')
    assert bridge.outputs['fc'].rejected_telemetry > 0
    # Outputs are still exactly the commanded ones.
    parser = mavlink2.MAVLink(None)
    overrides = [
        m for data in transport.sent for m in parser.parse_buffer(data) or [] if m.get_type() == 'RC_CHANNELS_OVERRIDE'
    ]
    assert overrides and all(
        [m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw] == expected_pwm(COMMAND_ROW) for m in overrides
    )
    bridge.close()


def test_udp_flood_while_flying(emulators):
    """Fuzz the bridge's udpin port from a foreign socket while the emulator flies it."""
    rng = random.Random(SEED + 1)
    bridge = make_bridge(single_link_map('udpin:127.0.0.1:0', 'ardupilot_rc_override'))
    link = bridge.link('fc')
    port = link.local_address[1]
    emulator = emulators(heartbeat_rate=20.0, connect_to=port)
    commands = np.array([COMMAND_ROW])
    fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        drive(bridge, 3.0, commands, until=lambda: bool(emulator.rc_outputs()))
        packets = [data for data, kind in fuzz_packets(rng, PACKETS) if kind != 'target']
        for k in range(0, len(packets), 100):
            for data in packets[k : k + 100]:
                fuzzer.sendto(data, (LOOPBACK, port))
            bridge.submit(commands)
            bridge.step()
        drive(bridge, 0.3, commands)
        overrides_before = emulator.counters.overrides
        drive(bridge, 0.5, commands)
        received = link.counters.malformed + link.counters.foreign_messages
    finally:
        fuzzer.close()
        bridge.close()
    assert received >= 0.9 * len(packets)  # loopback may drop a few under load; none crash us
    assert emulator.counters.overrides > overrides_before  # the autopilot is still being driven
    assert emulator.rc_outputs() == dict(enumerate(expected_pwm(COMMAND_ROW), 1))
    assert link.state.value == 'up'
