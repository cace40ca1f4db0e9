from setuptools import find_packages, setup

package_name = 'drillarm_sim'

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
    description='drillarm offline tools: the offline closed loop (plant + controllers), the PSO tuner and its objective, and the paper reproduction.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulate = drillarm_sim.simulate:main',
            'tune = drillarm_sim.tune:main',
            'reproduce = drillarm_sim.reproduce:main',
        ],
    },
)
