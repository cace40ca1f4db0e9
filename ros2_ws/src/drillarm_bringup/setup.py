from setuptools import find_packages, setup

package_name = 'drillarm_bringup'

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
    maintainer='drillarm maintainers',
    maintainer_email='maintainers@drillarm.org',
    description='drillarm launcher, composed layouts, MCAP recorder node, bag repair, bag replay analysis and the SPEC 6 metrics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = drillarm_bringup.recorder_node:main',
            'compose = drillarm_bringup.compose:main',
            'launch = drillarm_bringup.launcher:main',
            'analyze = drillarm_bringup.analysis:main',
            'repair = drillarm_bringup.repair:main',
        ],
    },
)
