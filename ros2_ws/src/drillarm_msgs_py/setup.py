from setuptools import find_packages, setup

package_name = 'drillarm_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['fastdds_realtime.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='drillarm maintainers',
    maintainer_email='maintainers@drillarm.org',
    description='drillarm graph contract: topic names, QoS, common_interfaces message mapping, units and conversions; node support and node timing statistics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [

        ],
    },
)
