"""ament_python package modular_vtol_sim; built by colcon or installed by pip.

Installs the launch file, the scenarios, the parameter files of its nodes (sim,
MAVLink vehicle) and the Fast DDS profile the graph runner gives its nodes into
``share/modular_vtol_sim/{launch,config/scenarios,config/params,config/dds}``
(``config/`` here links to the checkout's files).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'modular_vtol_sim'

#: Parameter files of this package's nodes.
NODE_PARAMS = [f'config/params/{node}.yaml' for node in ('sim', 'mavlink_vehicle')]

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE_NAME + '/config/params', NODE_PARAMS),
        ('share/' + PACKAGE_NAME + '/config/scenarios', sorted(glob('config/scenarios/*.yaml'))),
        ('share/' + PACKAGE_NAME + '/config/dds', ['config/dds/fastdds_writers.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='modular-vtol developers',
    maintainer_email='dev@modular-vtol.org',
    description='SE(3) simulator, bag tools, graph runner and the modular-vtol command line.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = modular_vtol_sim.ros.sim_node:main',
            'recorder_node = modular_vtol_sim.ros.recorder_node:main',
            'player_node = modular_vtol_sim.ros.player_node:main',
            'mavlink_vehicle = modular_vtol_sim.ros.mavlink_vehicle_node:main',
            'modular-vtol = modular_vtol_sim.cli.main:main',
        ],
    },
)
