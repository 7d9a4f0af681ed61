from glob import glob

from setuptools import find_packages, setup

package_name = 'ctamd_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools', 'numpy', 'pyyaml'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='CTAMD developers',
    maintainer_email='dev@ctamd.example',
    description='CTAMD plant and crank emulator in lock-step simulated time.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = ctamd_sim.sim_node:main',
        ],
    },
)
