"""ament_python packaging of comm_planner (colcon build on a ROS 2 install, or pip in a venv).

Executables land in lib/comm_planner (see setup.cfg), where `ros2 run comm_planner <exe>` looks;
`pip install -e .` (scripts/setup.sh) puts the same entry points on the venv's bin/.
"""
import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = 'comm_planner'
HERE = Path(__file__).resolve().parent
VERSION = re.search(r"^__version__ = '([^']+)'", (HERE / PACKAGE / '__init__.py').read_text(),
                    re.MULTILINE).group(1)

# ROS executables: name -> module whose main() runs the node (comm_planner/nodes/<name>.py).
# Every node module docs/nodes.md lists is here (test/test_nodes_entry_points.py).
NODES = ('perception_replay', 'belief_updater', 'planner', 'comm_monitor', 'foxglove_bridge',
         'simulator')


def _data_files() -> list[tuple[str, list[str]]]:
    files = [
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),
        (f'share/{PACKAGE}/config/foxglove', sorted(glob('config/foxglove/*.json'))),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
    ]
    return [(dest, srcs) for dest, srcs in files if srcs]


setup(
    name=PACKAGE,
    version=VERSION,
    description='Mutually communicative lane-change planning (MA-IRL-SC) for ROS 2',
    license='Apache-2.0',
    maintainer='comm_planner maintainers',
    maintainer_email='maintainers@comm-planner.invalid',
    python_requires='>=3.11',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    data_files=_data_files(),
    # Runtime dependencies come from ROS (package.xml) or the venv (requirements.lock); pip must
    # not try to resolve ROS packages from an index here.
    install_requires=['setuptools'],
    zip_safe=False,
    entry_points={
        'console_scripts': [
            'comm-planner = comm_planner.cli:main',
            *(f'{name} = comm_planner.nodes.{name}:main' for name in NODES),
        ],
    },
)
