"""Per-phase figures of a recorded flight with events: the phases, the formation version
the allocator ran on, the formation updates at their simulated times, and the plot's
markers, from a bag written here (no DDS)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.reconfiguration import (
    FlightFormation,
    apply_update,
    change_message,
    formation_message,
)
from modular_vtol_model.model.vehicle import Payload
from modular_vtol_sim.bags.writer import BagWriter
from modular_vtol_sim.cli.commands.bag import extract_series, series_figure
from modular_vtol_sim.cli.plots.time_series import EVENT, TimeMarker
from modular_vtol_sim.loop.flight_phases import (
    DETECTED,
    ESTIMATED,
    flight_figures,
    formation_change,
    phases_from_events,
    read_flight,
)
from modular_vtol_sim.plant.events import AttachPayload, DetachPayload, ScheduledEvent, StopFan
from modular_vtol_sim.plant.scenario import scenario_from_mapping

REPO = Path(__file__).resolve().parents[2]
RING8 = load_vehicle(REPO / 'config' / 'vehicles' / 'ring8.yaml')
NS = 1_000_000_000
#: The recording: /clock every 10 ms of wall time from T0, simulated time at half that rate.
T0 = 2 * 10**18
TICKS = 200  # 2 s of recording, 1 s simulated
EVENTS = {'payload': 0.3, 'fan': 0.6}  # simulated s


def sim_ns(k: int) -> int:
    return k * 5_000_000


def wall_ns(k: int) -> int:
    return T0 + k * 10_000_000


def formations() -> tuple[FlightFormation, FlightFormation, FlightFormation]:
    start = FlightFormation(RING8)
    loaded = apply_update(start, change_message(start, [{'attach_payload': {'mass': 0.497, 'position': [0.05, 0, 0]}}]))
    failed = apply_update(loaded, change_message(loaded, [{'fail_module': 4}]))
    return start, loaded, failed


@pytest.fixture
def flight_bag(tmp_path: Path) -> Path:
    return write_flight_bag(tmp_path / 'flight')


def write_flight_bag(path: Path, clock: bool = True) -> Path:
    """ring8 hovering at NED (0, 0, -1): 0.2 m off in y while it carries the payload, the
    allocations saturated after the fan stops; v1 received at tick 80 + 3 ms (sim 0.4 s),
    v2 at tick 121 + 3 ms (sim 0.605 s), a repeat of v1 and a refused text in between;
    the allocator reports its version every 0.1 s of simulated time. Without ``clock``
    the graph ran on the system clock: no ``/clock``, the header stamps are wall times."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    _, loaded, failed = formations()
    with BagWriter(path) as bag:
        handles = {
            'clock': bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock'),
            'odom': bag.add_topic('/v/odom', 'nav_msgs/msg/Odometry'),
            'setpoint': bag.add_topic('/v/wrench_setpoint', 'geometry_msgs/msg/WrenchStamped'),
            'achieved': bag.add_topic('/v/achieved_wrench', 'geometry_msgs/msg/WrenchStamped'),
            'diagnostics': bag.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
            'update': bag.add_topic('/v/formation_update', 'std_msgs/msg/String'),
        }
        updates = {
            80: formation_message(loaded),
            100: formation_message(loaded),
            110: '{"version": 9',
            121: formation_message(failed),
        }
        for k in range(TICKS):
            t = sim_ns(k) if clock else wall_ns(k)
            stamp = Time(sec=t // NS, nanosec=t % NS)
            if clock:
                bag.write(handles['clock'], wall_ns(k), serialize_message(Clock(clock=stamp)))
            odom = Odometry()
            odom.header.stamp = stamp
            odom.pose.pose.position.z = 1.0  # ENU: 1 m up
            odom.pose.pose.position.x = -0.2 if EVENTS['payload'] * NS <= t < EVENTS['fan'] * NS else 0.0  # NED y
            odom.pose.pose.orientation.w = 1.0
            bag.write(handles['odom'], wall_ns(k) + 1_000_000, serialize_message(odom))
            setpoint, achieved = WrenchStamped(), WrenchStamped()
            setpoint.header.stamp = achieved.header.stamp = stamp
            setpoint.wrench.force.z = 120.0
            achieved.wrench.force.z = 119.0 if t >= EVENTS['fan'] * NS else 120.0
            bag.write(handles['setpoint'], wall_ns(k) + 1_000_000, serialize_message(setpoint))
            bag.write(handles['achieved'], wall_ns(k) + 2_000_000, serialize_message(achieved))
            if k in updates:
                bag.write(handles['update'], wall_ns(k) + 3_000_000, serialize_message(String(data=updates[k])))
            if k % 20 == 0:
                version = 0 if k < 81 else 1 if k < 122 else 2
                status = DiagnosticStatus(
                    name='allocator_node: allocation',
                    values=[KeyValue(key='formation_version', value=str(version))],
                )
                diagnostics = DiagnosticArray(status=[status])
                diagnostics.header.stamp = stamp
                bag.write(handles['diagnostics'], wall_ns(k) + 4_000_000, serialize_message(diagnostics))
    return path


def test_phases_are_hover_then_one_per_event() -> None:
    events = [
        ScheduledEvent(0.0, StopFan(2)),
        ScheduledEvent(2.0, AttachPayload(Payload(mass=0.5, position=np.zeros(3)))),
        ScheduledEvent(2.0, DetachPayload()),
        ScheduledEvent(5.0, StopFan(1)),
        ScheduledEvent(9.0, StopFan(3)),
    ]
    phases = phases_from_events(6.0, events)
    assert [(p.name, p.start, p.end) for p in phases] == [
        ('module 2 fan stopped', 0.0, 2.0),
        ('payload attached 0.5 kg, payload let go', 2.0, 5.0),
        ('module 1 fan stopped', 5.0, 6.0),
    ]
    assert [(p.name, p.start, p.end) for p in phases_from_events(4.0, [])] == [('hover', 0.0, 4.0)]


def test_an_update_is_detected_when_the_failures_change_else_estimated() -> None:
    start, loaded, failed = formations()
    assert formation_change(start, loaded) == (ESTIMATED, 'payload 0.497 kg at [0.050, 0.000, 0.000] m')
    assert formation_change(loaded, failed) == (DETECTED, 'module 4 fan stopped')
    stuck = apply_update(
        failed, change_message(failed, [{'stick_actuator': {'module': 0, 'actuator': 'thrust', 'thrust': 6.0}}])
    )
    assert formation_change(failed, stuck) == (DETECTED, 'module 0 thrust stuck at 6')


def test_figures_per_event_phase_from_the_bag(flight_bag: Path) -> None:
    start, loaded, failed = formations()
    scenario = scenario_from_mapping(
        {
            'duration': 1.0,
            'events': [
                {'time': EVENTS['payload'], 'attach_payload': {'mass': 0.5, 'position': [0.05, 0, 0]}},
                {'time': EVENTS['fan'], 'stop_fan': 4},
            ],
        }
    )
    phases = phases_from_events(scenario.duration, scenario.events)
    hover, carrying, stopped = flight_figures(flight_bag, phases, scenario.setpoint.position, start)
    assert [f.phase.name for f in (hover, carrying, stopped)] == [
        'hover',
        'payload attached 0.5 kg',
        'module 4 fan stopped',
    ]
    assert hover.max_position_error == 0.0 and carrying.max_position_error == pytest.approx(0.2)
    assert (hover.saturated_fraction, carrying.saturated_fraction, stopped.saturated_fraction) == (0.0, 0.0, 1.0)
    assert (hover.samples, carrying.samples) == (60, 60)  # 5 ms apart in simulated time
    # the allocator's last report at or before each phase's end (every 0.1 s)
    assert (hover.formation_version, carrying.formation_version, stopped.formation_version) == (0, 1, 2)
    # each update at the simulated time of the /clock received last before it; the
    # repeat of v1 (stale) and the refused text are not updates
    assert hover.formation_updates == ()
    (estimated,) = carrying.formation_updates
    (detected,) = stopped.formation_updates
    assert (estimated.version, estimated.kind, estimated.time) == (1, ESTIMATED, pytest.approx(sim_ns(80) / NS))
    assert (detected.version, detected.kind, detected.time) == (2, DETECTED, pytest.approx(sim_ns(121) / NS))
    assert detected.change == 'module 4 fan stopped' and detected.formation == failed.describe()
    assert estimated.formation == loaded.describe()


def test_without_clock_an_update_is_on_the_stamps_axis_at_its_receipt(tmp_path: Path) -> None:
    """The recorder receives odometry 1 ms after its stamp: an update received 3 ms after
    tick k's stamp is at 2 ms after it on the stamps' axis."""
    start, _, _ = formations()
    record = read_flight(write_flight_bag(tmp_path / 'flight', clock=False), start)
    assert [(u.version, u.time) for u in record.formation_updates] == [
        (
            1,
            pytest.approx((wall_ns(80) + 2_000_000) / NS, abs=1e-6),
        ),  # seconds since the epoch: float resolution 0.2 us
        (
            2,
            pytest.approx((wall_ns(121) + 2_000_000) / NS, abs=1e-6),
        ),  # seconds since the epoch: float resolution 0.2 us
    ]
    assert record.odom_time[80] < record.formation_updates[0].time < record.odom_time[81]


def test_without_the_start_formation_no_update_is_read(flight_bag: Path) -> None:
    record = read_flight(flight_bag)
    assert record.formation_updates == ()
    assert record.allocator_versions[-1] == (pytest.approx(sim_ns(180) / NS), 2)


def test_the_plot_marks_events_and_updates_on_every_panel(flight_bag: Path) -> None:
    import matplotlib.pyplot as plt

    markers = [
        TimeMarker(EVENTS['payload'], 'payload attached 0.5 kg', EVENT),
        TimeMarker(0.4, 'v1 estimated', ESTIMATED),
        TimeMarker(EVENTS['fan'], 'module 4 fan stopped', EVENT),
        TimeMarker(0.605, 'v2 detected', DETECTED),
        TimeMarker(math.nan, 'never', DETECTED),
    ]
    fig = series_figure(extract_series(str(flight_bag)), markers)
    try:
        for ax in fig.axes:
            lines = {
                (line.get_gid(), float(line.get_xdata()[0]))
                for line in ax.get_lines()
                if str(line.get_gid()).startswith('marker:')
            }
            assert lines == {
                ('marker:event', 0.3),
                ('marker:estimated', 0.4),
                ('marker:event', 0.6),
                ('marker:detected', 0.605),
            }
        labels = [text.get_text() for text in fig.axes[0].texts]
        assert labels == ['payload attached 0.5 kg', 'v1 estimated', 'module 4 fan stopped', 'v2 detected']
    finally:
        plt.close(fig)


def test_windows_beyond_a_shortened_flight_or_overlapping_make_no_backward_phase() -> None:
    from modular_vtol_sim.loop.flight_phases import phases_from_windows

    windows = [('1 N push', 3.0, 8.0), ('6 N push', 10.0, 13.0)]
    assert [(p.name, p.start, p.end) for p in phases_from_windows(5.0, windows)] == [
        ('hover', 0.0, 3.0),
        ('1 N push', 3.0, 5.0),
    ]
    overlapping = [('a', 1.0, 4.0), ('b', 3.0, 6.0)]
    assert [(p.name, p.start, p.end) for p in phases_from_windows(8.0, overlapping)] == [
        ('hover', 0.0, 1.0),
        ('a', 1.0, 4.0),
        ('b', 4.0, 6.0),
        ('recovery', 6.0, 8.0),
    ]
