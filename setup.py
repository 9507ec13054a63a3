"""ament_python setup for lpv_ident."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'lpv_ident'

# Executables installed into lib/lpv_ident (setup.cfg), so that `ros2 run lpv_ident <name>` works.
CONSOLE_SCRIPTS = [
    'engine_simulator = lpv_ident.ros.nodes.engine_simulator_node:main',
    'identifier = lpv_ident.ros.nodes.identifier_node:main',
    'predictor = lpv_ident.ros.nodes.predictor_node:main',
    'recorder = lpv_ident.ros.nodes.recorder_node:main',
    'mpc_controller = lpv_ident.ros.nodes.mpc_controller_node:main',
    'fleet_simulator = lpv_ident.ros.nodes.fleet_simulator_node:main',
    'fleet_identifier = lpv_ident.ros.nodes.fleet_identifier_node:main',
    'fleet_predictor = lpv_ident.ros.nodes.fleet_predictor_node:main',
    'run_pipeline = lpv_ident.ros.fleet_runner:main',
    'replay_bag = lpv_ident.ros.fleet_replay:main',
    'identify_offline = lpv_ident.evaluation.offline:main',
    'evaluate = lpv_ident.evaluation.cli:main',
    'train_mpc_identifier = lpv_ident.ros.mpc_training:main',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    package_data={PACKAGE: ['engine/data/*.csv', 'engine/data/*/*.csv', 'engine/data/*/*.txt']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='lpv_ident developers',
    maintainer_email='lpv-ident@example.com',
    description='Online MLOS-ELM LPV identification of a turboshaft engine, with ROS 2 nodes.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
