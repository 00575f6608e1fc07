from glob import glob

from setuptools import find_packages, setup

package_name = 'amber_driver'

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
    description='AMBER-3M motor-board UDP driver and its MuJoCo-backed simulated board',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'amber_driver_node = amber_driver.node:main',
            'sim_board = amber_driver.sim_board:main',
        ],
        # hardware by name for the controller and the driver nodes (hzd_core.hardware.create_hardware)
        'hzd_hardware': [
            'amber_udp = amber_driver.hardware:create',
        ],
        # the driver and the simulated board for hzd_core.evaluation.network's lockstep channel
        'hzd_protocol_pairs': [
            'amber3m = amber_driver.lockstep:protocol_pair',
        ],
    },
)
