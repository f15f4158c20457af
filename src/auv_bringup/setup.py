from glob import glob

from setuptools import find_packages, setup

package_name = 'auv_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/rviz', glob('rviz/*.rviz')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='auv-se3 maintainers',
    maintainer_email='maintainers@auv-se3.org',
    description='The auv-se3 application: scenarios, mission runners, launch files, metrics, figures, '
                'auv-mission and auv-bag.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'auv-mission = auv_bringup.cli:main',
            'auv-bag = auv_bringup.bag_cli:main',
            'auv-campaign = auv_bringup.campaign_cli:main',
        ],
    },
)
