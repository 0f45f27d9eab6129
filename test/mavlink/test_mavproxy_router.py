"""MAVProxy as a router between the bridge and an emulated ArduPilot (all on 127.0.0.1).

emulator --udpout--> MAVProxy --master udpin:P1, --out udpout:P2 --> bridge udpin:P2
"""

from __future__ import annotations

import numpy as np
from harness import COMMAND_ROW, drive, expected_pwm, free_port, make_bridge, single_link_map

from modular_vtol_allocator.mavlink.bridge import OutputMode
from modular_vtol_allocator.mavlink.link import LinkState


def test_bridge_drives_ardupilot_through_mavproxy(emulators, mavproxy):
    bridge = make_bridge(single_link_map('udpin:127.0.0.1:0', 'ardupilot_rc_override'), command_timeout=0.3)
    link = bridge.link('fc')
    master = free_port()
    mavproxy(f'udpin:127.0.0.1:{master}', f'udpout:127.0.0.1:{link.local_address[1]}')
    emulator = emulators(heartbeat_rate=20.0, connect_to=master)
    commands = np.array([COMMAND_ROW])
    states = []
    try:
        drive(bridge, 30.0, until=lambda: link.state is LinkState.UP)
        for _ in range(2000):
            bridge.submit(commands)
            result = bridge.step()
            if result.state is not None:
                states.append(result.state)
            if emulator.rc_outputs() and len(states) >= 5:
                break
            drive(bridge, 0.005)
        outputs = emulator.rc_outputs()
        # Stop commanding: the neutral failsafe goes through MAVProxy as well.
        drive(bridge, 3.0, until=lambda: emulator.rc_outputs() == {1: 1100, 2: 1500, 3: 1500, 4: 1500})
        failsafe = emulator.rc_outputs()
    finally:
        bridge.close()
    assert outputs == dict(enumerate(expected_pwm(COMMAND_ROW), 1))
    assert emulator.counters.override_wrong_sysid == 0  # MAVProxy keeps our system id 255
    assert len(states) >= 5
    np.testing.assert_allclose(states[-1].position, emulator.telemetry.position, atol=1e-6)
    assert failsafe == {1: 1100, 2: 1500, 3: 1500, 4: 1500}
    assert bridge.outputs['fc'].mode is OutputMode.FAILSAFE
