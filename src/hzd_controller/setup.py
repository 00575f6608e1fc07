from glob import glob

from setuptools import find_packages, setup

package_name = 'hzd_controller'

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
    description='1 kHz HZD controller',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = hzd_controller.node:main',
        ],
        # hardware by name for the controller and the driver nodes (hzd_core.hardware.create_hardware)
        'hzd_hardware': [
            'steady = hzd_controller.steady_hardware:create',
        ],
    },
)
