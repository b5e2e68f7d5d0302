"""GLAMR-ROS: causal GLAMR (global occlusion-aware human mesh recovery) as a ROS 2 node graph."""

from setuptools import find_packages, setup

PACKAGE = "glamr_ros"

# One console entry point per node and tool. `glamr` is the umbrella command line.
NODES = {
    "glamr_bag_player": "glamr_ros.tools.bag_player:main",
    "glamr_recorder": "glamr_ros.tools.recorder:main",
    "glamr_tracker_hmr": "glamr_ros.nodes.tracker_hmr:main",
    "glamr_infiller": "glamr_ros.nodes.infiller:main",
    "glamr_traj_pred": "glamr_ros.nodes.traj_pred:main",
    "glamr_optimizer": "glamr_ros.nodes.optimizer:main",
}

setup(
    name="glamr-ros",
    version="0.1.0",
    description=__doc__,
    packages=find_packages(include=["glamr_core", "glamr_core.*", "glamr_ros", "glamr_ros.*"]),
    package_data={
        "glamr_core": ["py.typed", "data/*"],
        "glamr_ros": ["py.typed", "config/*", "launch/*"],
    },
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    python_requires=">=3.11,<3.13",
    # Dependencies are installed from requirements.txt by scripts/bootstrap.sh (the ROS wheels and
    # the CPU torch build need care that install_requires cannot express); listed here for tools.
    install_requires=[
        "numpy",
        "scipy",
        "torch",
        "smplx",
        "opencv-python-headless",
        "mcap",
        "mcap-ros2-support",
        "rosbags",
        "tqdm",
        "matplotlib",
        "pyyaml",
    ],
    entry_points={
        "console_scripts": ["glamr = glamr_ros.tools.cli:main"]
        + [f"{name} = {target}" for name, target in NODES.items()],
    },
    license="Apache-2.0",
)
