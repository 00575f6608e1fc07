from glob import glob

from setuptools import find_packages, setup

package_name = 'hzd_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['models/*.yaml', 'models/*.urdf', 'models/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='HZD stack developers',
    maintainer_email='dev@hzd-stack.invalid',
    description='Bring-up of the whole stack as separate processes: the demo and the end-to-end runs',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'demo = hzd_bringup.demo:main',
            'hzd-launch = hzd_bringup.launch_cli:main',
        ],
    },
)
