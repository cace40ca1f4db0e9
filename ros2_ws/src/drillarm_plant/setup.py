from glob import glob

from setuptools import find_packages, setup

package_name = 'drillarm_plant'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'drillarm_plant': ['scenarios/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/scenarios', glob('drillarm_plant/scenarios/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='drillarm maintainers',
    maintainer_email='maintainers@drillarm.org',
    description='Electro-hydraulic drill-arm plant simulator (slew motor + worm gear, pitch cylinder + linkage), the scenarios and the plant node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = drillarm_plant.plant_node:main'
        ],
    },
)
