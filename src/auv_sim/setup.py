from glob import glob

from setuptools import find_packages, setup

package_name = 'auv_sim'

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
    description="REMUS 100 6-DOF simulator with the paper's disturbances, ROS-free core and sim_node.",
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'auv-simulate = auv_sim.cli:main',
            'sim_node = auv_sim.node:main',
        ],
    },
)
