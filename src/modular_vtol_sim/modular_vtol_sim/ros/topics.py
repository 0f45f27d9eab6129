"""The project's topics: one list for the recorder, the player, the plots and the nodes.

Relative names resolve in the vehicle namespace (``/ring4/odom``); absolute names are
global. Frames follow REP-103 unless a frame id ends in ``_frd``/``_ned`` (see
:mod:`modular_vtol_allocator.ros.messages`).

>>> PROJECT_TOPICS[:2]
('odom', 'pose_setpoint')
>>> TOPIC_TYPES['module_commands']
'std_msgs/msg/Float64MultiArray'
"""

from __future__ import annotations

ODOM = 'odom'
POSE_SETPOINT = 'pose_setpoint'
WRENCH_SETPOINT = 'wrench_setpoint'
ACHIEVED_WRENCH = 'achieved_wrench'
TRUE_WRENCH = 'true_wrench'
DISTURBANCE_WRENCH = 'disturbance_wrench'
#: (N, 4) rows [T (N), alpha_x, alpha_y, alpha_z (rad)], row-major.
MODULE_COMMANDS = 'module_commands'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'

#: Message type of each topic (``pkg/msg/Type``), for documentation and plotting; the
#: recorder discovers the types on the graph instead of trusting this table.
TOPIC_TYPES: dict[str, str] = {
    ODOM: 'nav_msgs/msg/Odometry',
    POSE_SETPOINT: 'geometry_msgs/msg/PoseStamped',
    WRENCH_SETPOINT: 'geometry_msgs/msg/WrenchStamped',
    ACHIEVED_WRENCH: 'geometry_msgs/msg/WrenchStamped',
    TRUE_WRENCH: 'geometry_msgs/msg/WrenchStamped',
    DISTURBANCE_WRENCH: 'geometry_msgs/msg/WrenchStamped',
    MODULE_COMMANDS: 'std_msgs/msg/Float64MultiArray',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK: 'rosgraph_msgs/msg/Clock',
}

#: Every topic the recorder takes by default, in this order.
PROJECT_TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)


def resolve(topic: str, namespace: str) -> str:
    """The absolute name of ``topic`` in ``namespace`` (``~`` and substitutions unsupported).

    >>> resolve('odom', '/ring4'), resolve('/clock', '/ring4'), resolve('odom', '/')
    ('/ring4/odom', '/clock', '/odom')
    """
    if topic.startswith('/'):
        return topic
    return namespace.rstrip('/') + '/' + topic


def basename(topic: str) -> str:
    """The last name of an absolute topic: the key of :data:`TOPIC_TYPES` for
    relative project topics, the topic itself for absolute ones.

    >>> basename('/ring4/odom'), basename('/diagnostics'), basename('/a/diagnostics')
    ('odom', '/diagnostics', 'diagnostics')
    """
    if topic in TOPIC_TYPES:
        return topic
    return topic.rsplit('/', 1)[-1]
