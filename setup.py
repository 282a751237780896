from glob import glob

from setuptools import find_packages, setup

package_name = 'pitch_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/layouts', glob('layouts/*')),
        # pitch-sim on PATH after `source install/setup.bash` (colcon adds install/pitch_sim/bin); the
        # console scripts themselves go to lib/pitch_sim for `ros2 run` (setup.cfg). pip installs its
        # own console script over this one.
        ('bin', ['bin/pitch-sim']),
    ],
    # Only what rosdep cannot be assumed to provide and is safe to pip. Never the ROS
    # wheels: on a machine without ROS they come from requirements-ros.txt.
    # Every non-ROS package pitch_sim imports is listed (test_package_layout checks): MCAP logs are read
    # with mcap (zstd and lz4 chunks) and their other messages decoded with mcap_ros2.
    install_requires=['setuptools', 'numpy', 'scipy', 'matplotlib', 'pyyaml', 'mcap', 'mcap-ros2-support',
                      'zstandard', 'lz4',
                      # pitch-sim sweep: compiled kernel, blocks on Dask, Parquet tables, progress bar
                      'numba', 'dask', 'distributed', 'pyarrow', 'tqdm',
                      # live_view: the Foxglove WebSocket server (MIT, manylinux wheel)
                      'foxglove-sdk'],
    extras_require={'test': ['pytest<9', 'hypothesis']},
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='pitch_sim maintainers',
    maintainer_email='pitch-sim@example.com',
    description='UAV pitch-axis simulation and control for ROS 2 Jazzy.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant = pitch_sim.nodes.entry:plant',
            'pd_controller = pitch_sim.nodes.entry:pd_controller',
            'recorder = pitch_sim.nodes.entry:recorder',
            'replay = pitch_sim.nodes.entry:replay',
            'composed = pitch_sim.nodes.entry:composed',
            'live_view = pitch_sim.nodes.entry:live_view',
            'pitch-sim = pitch_sim.cli:main',
        ],
    },
)
