from setuptools import find_packages, setup

package_name = 'hzd_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='HZD stack developers',
    maintainer_email='dev@hzd-stack.invalid',
    description='The ROS 2 layer the nodes share: declared parameters, diagnostics, the lifecycle driver node',
    license='Apache-2.0',
)
