"""ament_python package: one distribution, several Python packages (ARCHITECTURE §2)."""
import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'condition_monitoring_sim'
HERE = os.path.dirname(os.path.abspath(__file__))


def requirements():
    """Pinned runtime dependencies, kept in one place: requirements.txt."""
    with open(os.path.join(HERE, 'requirements.txt')) as f:
        return [ln.split('#')[0].strip() for ln in f if ln.split('#')[0].strip()]


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks']),
    package_data={PACKAGE: ['scenarios/*.yaml', 'fastdds_profiles.xml', 'fastdds_profiles_host.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', glob.glob('launch/*.py')),
        ('share/' + PACKAGE + '/config', glob.glob('config/*.yaml')),
    ],
    install_requires=requirements(),
    python_requires='>=3.10,<3.14',
    zip_safe=False,
    maintainer='condition_monitoring_sim maintainers',
    maintainer_email='maintainers@users.noreply.github.com',
    description='Simulated planetary gearbox and soil compactor with known faults, '
                'diagnostics by modal tracking, rosbag2-compatible MCAP recording.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'cm_sim = condition_monitoring_sim.cli:main',
            'gearbox_sim = gearbox_sim.node:main',
            'diagnostics = diagnostics.node:main',
            'compactor_sim = compactor_sim.node:main',
            'recorder = recording.recorder_node:main',
            'player = recording.player_node:main',
            'node_host = condition_monitoring_sim.node_host:main',
        ],
    },
)
