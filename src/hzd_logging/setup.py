from glob import glob

from setuptools import find_packages, setup

package_name = 'hzd_logging'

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
    description='MCAP recording in rosbag2 layout, replay and analysis plots',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = hzd_logging.recorder:main',
            'replay = hzd_logging.replay:main',
            'hzd-analyze = hzd_logging.analysis:main',
            'foxglove_bridge = hzd_logging.foxglove_bridge:main',
        ],
    },
)
