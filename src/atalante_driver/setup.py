from glob import glob

from setuptools import find_packages, setup

package_name = 'atalante_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['models/*.yaml', 'models/*.urdf', 'models/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='HZD stack developers',
    maintainer_email='dev@hzd-stack.invalid',
    description='Atalante current-commanded motor-driver bridge and its simulated exoskeleton',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'atalante_driver_node = atalante_driver.node:main',
            'sim_exo = atalante_driver.sim_exo:main',
        ],
        # hardware by name for the controller and the driver nodes (hzd_core.hardware.create_hardware)
        'hzd_hardware': [
            'atalante_udp = atalante_driver.hardware:create',
        ],
        # the driver and the simulated bridge for hzd_core.evaluation.network's lockstep channel
        'hzd_protocol_pairs': [
            'atalante = atalante_driver.lockstep:protocol_pair',
        ],
    },
)
