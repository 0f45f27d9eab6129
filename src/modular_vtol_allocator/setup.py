"""ament_python package modular_vtol_allocator; built by colcon or installed by pip.

Installs the parameter files of its nodes (allocator, controller, MAVLink bridge, payload
estimator, failure detector) and the MAVLink output maps into
``share/modular_vtol_allocator/config/{params,mavlink}`` (``config/`` here links to the
checkout's files).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'modular_vtol_allocator'

#: Parameter files of this package's nodes.
NODE_PARAMS = [
    f'config/params/{node}.yaml'
    for node in ('allocator', 'controller', 'mavlink_bridge', 'payload_estimator', 'failure_detector')
]

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config/params', NODE_PARAMS),
        ('share/' + PACKAGE_NAME + '/config/mavlink', sorted(glob('config/mavlink/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='modular-vtol developers',
    maintainer_email='dev@modular-vtol.org',
    description=(
        'Constrained control allocation, pose controller and MAVLink bridge for modular ducted-fan aerial robots.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'allocator_node = modular_vtol_allocator.ros.allocator_node:main',
            'controller_node = modular_vtol_allocator.ros.controller_node:main',
            'mavlink_bridge = modular_vtol_allocator.ros.mavlink_bridge_node:main',
            'payload_estimator = modular_vtol_allocator.ros.payload_estimator_node:main',
            'failure_detector = modular_vtol_allocator.ros.failure_detector_node:main',
        ],
    },
)
