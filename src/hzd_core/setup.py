from glob import glob

from setuptools import find_packages, setup

package_name = 'hzd_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['models/*.yaml', 'models/*.urdf', 'models/*.xml', 'models/*.npz', 'models/published/*',
                                'native/*.c', 'native/*.h']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
        # robot descriptions with visual geometry, written from the models' parameter files
        ('share/' + package_name + '/urdf', glob('hzd_core/models/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='HZD stack developers',
    maintainer_email='dev@hzd-stack.invalid',
    description='ROS-free core of the HZD walking stack: robot models, dynamics, hybrid system, saltation, '
    'Bezier outputs, gait NLP, simulation, control law',
    license='Apache-2.0',
    entry_points={
        # robots by name for generic code (hzd_core.robots.robot): the descriptors of the packaged robots
        'hzd_robots': [
            'amber3m = hzd_core.models.packaged:AMBER3M',
            'atalante = hzd_core.models.packaged:ATALANTE',
            'rabbit = hzd_core.models.packaged:RABBIT',
        ],
    },
)
