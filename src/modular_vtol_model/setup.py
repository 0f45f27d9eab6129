"""ament_python package modular_vtol_model; built by colcon or installed by pip.

Installs the vehicle files (``config/vehicles``, a link to the checkout's) into
``share/modular_vtol_model/config/vehicles``: ``package://modular_vtol_model/config/vehicles/NAME.yaml``.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'modular_vtol_model'

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config/vehicles', sorted(glob('config/vehicles/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='modular-vtol developers',
    maintainer_email='dev@modular-vtol.org',
    description='Vehicle model of modular ducted-fan aerial robots (pure Python, no ROS).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
