from glob import glob

from setuptools import find_packages, setup

package_name = 'ctamd_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/profiles', glob('config/profiles/*.yaml')),
        ('share/' + package_name + '/config/traces', glob('config/traces/*.csv')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools', 'numpy', 'pyyaml', 'matplotlib', 'rosbags'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='CTAMD developers',
    maintainer_email='dev@ctamd.example',
    description='CTAMD suite bringup, recorder and analysis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'engine = ctamd_bringup.engine:main',
            'composed = ctamd_bringup.composed_node:main',
            'recorder = ctamd_bringup.recorder_node:main',
            'speed_profile = ctamd_bringup.profile_node:main',
            'analyze = ctamd_bringup.analyze:main',
            'bag_reindex = ctamd_bringup.bag_io:reindex_main',
        ],
    },
)
