from glob import glob

from setuptools import find_packages, setup

package_name = 'auv_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='auv-se3 maintainers',
    maintainer_email='maintainers@auv-se3.org',
    description='Energy-optimal SE(3) planner: Pontryagin extremals, Lie group integrator, shooting and time law.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'auv-plan = auv_planner.cli:main',
            'planner_node = auv_planner.node:main',
        ],
    },
)
