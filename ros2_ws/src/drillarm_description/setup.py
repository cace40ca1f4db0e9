from setuptools import find_packages, setup

package_name = 'drillarm_description'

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
    description='Nominal drill-arm machine data (typed plant parameters, SPEC 1) shared by the plant simulator and the controller model.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [

        ],
    },
)
