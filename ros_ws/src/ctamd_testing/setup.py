from setuptools import find_packages, setup

package_name = 'ctamd_testing'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='CTAMD developers',
    maintainer_email='dev@ctamd.example',
    description='Test support of the CTAMD suite: node processes, ROS environment, free domains, '
                'an rclpy harness and a solved-plan cache.',
    license='Apache-2.0',
)
