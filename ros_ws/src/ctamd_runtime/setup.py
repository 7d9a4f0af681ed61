from glob import glob

from setuptools import find_packages, setup

package_name = 'ctamd_runtime'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.xml')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='CTAMD developers',
    maintainer_email='dev@ctamd.example',
    description='The shared main loop of the CTAMD nodes (clean Ctrl-C / SIGTERM shutdown).',
    license='Apache-2.0',
)
