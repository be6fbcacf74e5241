"""ament_python package: one distribution, several Python packages (ARCHITECTURE §2)."""
import glob
import os
import re

from setuptools import find_packages, setup

PACKAGE = 'condition_monitoring_sim'
HERE = os.path.dirname(os.path.abspath(__file__))


def requirements(name):
    """(install_requires, extras_require) of a requirements file, which keeps the
    ranges in one place: a '# [extra]' comment starts the lines of that extra."""
    core, extras, section = [], {}, None
    with open(os.path.join(HERE, name)) as f:
        for ln in f:
            header = re.match(r'#\s*\[([\w-]+)\]', ln.strip())
            if header:
                section = extras.setdefault(header.group(1), [])
                continue
            spec = ln.split('#')[0].strip()
            if spec and not spec.startswith('-'):      # '-r file': pip's own options
                (core if section is None else section).append(spec)
    return core, extras


# the runtime extras are what has no rosdep key (package.xml declares the rest)
INSTALL_REQUIRES, EXTRAS = requirements('requirements.txt')
# 'test': colcon test runs pytest only for a package whose 'test' extra names it
EXTRAS.update(requirements('requirements-dev.txt')[1])

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks']),
    package_data={PACKAGE: ['scenarios/*.yaml'], 'arm_sim': ['scenarios/*.yaml'],
                  'cm_base': ['fastdds_profiles.xml', 'fastdds_profiles_host.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', glob.glob('launch/*.py')),
        ('share/' + PACKAGE + '/config', glob.glob('config/*.yaml')),
    ],
    install_requires=INSTALL_REQUIRES,
    extras_require=EXTRAS,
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
            'arm_sim = arm_sim.node:main',
            'recorder = recording.recorder_node:main',
            'player = recording.player_node:main',
            'node_host = condition_monitoring_sim.node_host:main',
        ],
        # the node plugins (cm_base/plugins.py): a new node is its package and a line here
        'condition_monitoring_sim.nodes': [
            'gearbox_sim = gearbox_sim.plugin:PLUGIN',
            'diagnostics = diagnostics.plugin:PLUGIN',
            'compactor_sim = compactor_sim.plugin:PLUGIN',
            'arm_sim = arm_sim.plugin:PLUGIN',
            'recorder = recording.plugin:RECORDER_PLUGIN',
            'player = recording.plugin:PLAYER_PLUGIN',
        ],
    },
)
