"""The simulated vehicle as a MAVLink vehicle, read by a pymavlink client, through MAVProxy and by MAVSDK."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from harness import STATE, Client, free_port
from pymavlink.dialects.v20 import common as mavlink2
from scipy.spatial.transform import Rotation

from modular_vtol_allocator.mavlink.telemetry import TelemetryDecoder
from modular_vtol_model.model.frames import euler_from_rotation
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_sim.plant.mavlink_vehicle import VehicleEndpoint

#: Longest wait for a datagram over 127.0.0.1 (s): a deadline, the waits end on their condition.
WAIT_S = 10.0


def serve(endpoint, client, seconds, until=None, state=None):
    """Service the endpoint (feeding it ``state`` each turn, as a running simulation would)."""
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        if state is not None:
            endpoint.update_state(state)
        endpoint.service()
        client.receive()
        if until is not None and until():
            return


def serve_clocked(endpoint, client, seconds, state, step=0.01):
    """Service the endpoint on its own clock: ``seconds`` of it in ``step`` s turns from
    now, however long the machine takes; every datagram sent is read by the client."""
    start = time.monotonic()
    for k in range(int(round(seconds / step))):
        now = start + k * step
        endpoint.update_state(state, now)
        endpoint.service(now)
        client.drain()


def check_state(messages):
    decoder = TelemetryDecoder()
    states = [s for s in (decoder.decode(m, 0.0) for m in messages if m.get_type() != 'ODOMETRY') if s is not None]
    odometry = [decoder.decode(m, 0.0) for m in messages if m.get_type() == 'ODOMETRY']
    assert states and odometry
    for state in (states[-1], odometry[-1]):
        np.testing.assert_allclose(state.position, STATE.position, atol=1e-6)
        np.testing.assert_allclose(state.velocity, STATE.velocity, atol=1e-6)
        np.testing.assert_allclose(state.rotation, STATE.rotation, atol=1e-6)
        np.testing.assert_allclose(state.angular_velocity, STATE.angular_velocity, atol=1e-6)


def test_endpoint_serves_the_state_to_a_client():
    client = Client()
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{client.port}', system_id=3, state_rate=50.0)
    try:
        serve(endpoint, client, WAIT_S, until=lambda: {'HEARTBEAT', 'SYS_STATUS'} <= set(client.kinds()))
        # heartbeat only: no state yet
        assert set(client.kinds()) == {'HEARTBEAT', 'SYS_STATUS'}
        heartbeat = client.messages[0]
        assert heartbeat.get_srcSystem() == 3 and not heartbeat.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        serve(endpoint, client, 2.0, until=lambda: client.kinds().get('ATTITUDE_QUATERNION', 0) >= 20, state=STATE)
        check_state(client.messages)
        attitude = [m for m in client.messages if m.get_type() == 'ATTITUDE'][-1]
        assert (attitude.roll, attitude.pitch, attitude.yaw) == pytest.approx((-0.1, 0.05, 0.7), abs=1e-6)
        # Ask for 5 Hz attitude: acknowledged, and the rate drops.
        client.mav.send(
            mavlink2.MAVLink_command_long_message(
                3,
                1,
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                2e5,
                0,
                0,
                0,
                0,
                0,
            )
        )
        client.messages.clear()
        serve(endpoint, client, WAIT_S, until=lambda: 'COMMAND_ACK' in client.kinds(), state=STATE)
        client.drain()
        acks = [m for m in client.messages if m.get_type() == 'COMMAND_ACK']
        assert [(a.command, a.result) for a in acks] == [
            (mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAV_RESULT_ACCEPTED)
        ]
        # One second of the endpoint's own clock: the rates are the endpoint's, not the machine's.
        client.messages.clear()
        serve_clocked(endpoint, client, 1.0, STATE)
        assert 3 <= client.kinds()['ATTITUDE_QUATERNION'] <= 7
        assert client.kinds()['LOCAL_POSITION_NED'] >= 40
    finally:
        endpoint.close()
        client.close()


def test_endpoint_rejects_non_finite_states_and_arms_only_with_a_state():
    client = Client()
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{client.port}')
    bad = RigidBodyState(STATE.position * math.nan, STATE.velocity, STATE.rotation, STATE.angular_velocity)
    try:
        assert endpoint.update_state(bad) is False and endpoint.counters.rejected_states == 1
        serve(endpoint, client, WAIT_S, until=lambda: client.peer is not None)  # the client learns the endpoint
        client.mav.send(
            mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        serve(endpoint, client, WAIT_S, until=lambda: 'COMMAND_ACK' in client.kinds())
        ack = [m for m in client.messages if m.get_type() == 'COMMAND_ACK'][0]
        assert ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED  # no state: no arming
        assert not endpoint.armed
        assert 'ATTITUDE_QUATERNION' not in client.kinds()
    finally:
        endpoint.close()
        client.close()


def test_euler_angles_of_attitude():
    roll, pitch, yaw = euler_from_rotation(Rotation.from_euler('ZYX', [-2.0, 0.3, 0.2]).as_matrix())
    assert (roll, pitch, yaw) == pytest.approx((0.2, 0.3, -2.0))


def test_mavproxy_watches_the_simulated_vehicle(mavproxy):
    """vehicle endpoint -> MAVProxy (--master) -> client on MAVProxy's --out."""
    client = Client()
    master = free_port()
    process = mavproxy(f'udpin:127.0.0.1:{master}', f'udpout:127.0.0.1:{client.port}')
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{master}', state_rate=20.0)
    try:
        serve(
            endpoint,
            client,
            30.0,
            until=lambda: client.kinds().get('ATTITUDE_QUATERNION', 0) >= 10
            and 'ODOMETRY' in client.kinds()
            and (255, 230) in endpoint.ground_stations,
            state=STATE,
        )
    finally:
        endpoint.close()
        client.close()
    assert process.poll() is None, 'MAVProxy exited'
    check_state(client.messages)
    # MAVProxy talked to the vehicle itself: its GCS heartbeats (255/230) reached the endpoint.
    assert (255, 230) in endpoint.ground_stations
    assert 'Detected vehicle 1:1' in open(process.log_path, encoding='utf-8').read()


def test_mavsdk_reads_the_simulated_vehicle():
    """MAVSDK (the C++ library through its Python binding) discovers the endpoint and reads its state."""
    import threading

    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.telemetry import Telemetry

    from modular_vtol_allocator.mavlink.telemetry import wxyz_from_rotation

    port = free_port()
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    assert int(mavsdk.add_any_connection(f'udpin://127.0.0.1:{port}')) == 0  # ConnectionResult.SUCCESS
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{port}', state_rate=30.0)
    running = threading.Event()
    running.set()

    def serve_forever():
        while running.is_set():
            endpoint.update_state(STATE)
            endpoint.service()
            time.sleep(0.005)

    server = threading.Thread(target=serve_forever, daemon=True)
    server.start()
    positions, attitudes = [], []
    try:
        system = mavsdk.first_autopilot(10.0)
        assert system is not None, 'MAVSDK found no autopilot'
        telemetry = Telemetry(system)
        telemetry.subscribe_position_velocity_ned(lambda value, *_: positions.append(value))
        telemetry.subscribe_attitude_quaternion(lambda value, *_: attitudes.append(value))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (
            len(positions) < 5 or len(attitudes) < 5 or not endpoint.ground_stations
        ):
            time.sleep(0.05)
        position, attitude = positions[-1], attitudes[-1]
    finally:
        running.clear()
        server.join(timeout=2.0)
        mavsdk.destroy()
        endpoint.close()
    p, v = position.position, position.velocity
    assert (p.north_m, p.east_m, p.down_m) == pytest.approx(tuple(STATE.position), abs=1e-5)
    assert (v.north_m_s, v.east_m_s, v.down_m_s) == pytest.approx(tuple(STATE.velocity), abs=1e-5)
    assert (attitude.w, attitude.x, attitude.y, attitude.z) == pytest.approx(
        wxyz_from_rotation(STATE.rotation), abs=1e-6
    )
    assert any(component == 190 for _, component in endpoint.ground_stations)  # MAVSDK's GCS heartbeat (190)
