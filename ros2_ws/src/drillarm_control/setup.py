from glob import glob

from setuptools import find_packages, setup

package_name = 'drillarm_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'drillarm_control': ['config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('drillarm_control/config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='drillarm maintainers',
    maintainer_email='maintainers@drillarm.org',
    description='ESO + LTV-MPC (OSQP) with friction feedforward, PID and ADRC baselines, their configurations and the controller node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = drillarm_control.controller_node:main',
        ],
    },
)
