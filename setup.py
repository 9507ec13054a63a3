"""ament_python setup for lpv_ident."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'lpv_ident'

# Executables installed into lib/lpv_ident (setup.cfg), so that `ros2 run lpv_ident <name>` works.
# They all go through lpv_ident.utils.entry_points, which sets the numba cache directory and
# takes over Ctrl-C before the heavy imports.
CONSOLE_SCRIPTS = [
    'engine_simulator = lpv_ident.utils.entry_points:engine_simulator',
    'identifier = lpv_ident.utils.entry_points:identifier',
    'predictor = lpv_ident.utils.entry_points:predictor',
    'recorder = lpv_ident.utils.entry_points:recorder',
    'mpc_controller = lpv_ident.utils.entry_points:mpc_controller',
    'fleet_simulator = lpv_ident.utils.entry_points:fleet_simulator',
    'fleet_identifier = lpv_ident.utils.entry_points:fleet_identifier',
    'fleet_predictor = lpv_ident.utils.entry_points:fleet_predictor',
    'run_pipeline = lpv_ident.utils.entry_points:run_pipeline',
    'replay_bag = lpv_ident.utils.entry_points:replay_bag',
    'recover_bag = lpv_ident.utils.entry_points:recover_bag',
    'identify_offline = lpv_ident.utils.entry_points:identify_offline',
    'evaluate = lpv_ident.utils.entry_points:evaluate',
    'train_mpc_identifier = lpv_ident.utils.entry_points:train_mpc_identifier',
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
        ('share/' + PACKAGE + '/security', glob('security/*.xml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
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
