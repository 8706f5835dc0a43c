"""ament_python package of the bowsim ROS 2 nodes."""

from glob import glob

from setuptools import find_packages, setup

package_name = "bowsim_nodes"

# ros2 run bowsim_nodes <executable>: bowsim_nodes.entry.<executable> imports the node's
# module and runs its main() (a Ctrl-C while the imports run: one line, no traceback)
EXECUTABLES = ("recorder", "replay", "rerun_bridge", "simulator", "gesture", "classifier",
               "bringup")

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.csv")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="bowsim developers",
    maintainer_email="bowsim@example.org",
    description="ROS 2 nodes of the bowsim bowed-string simulator",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = bowsim_nodes.entry:{name}" for name in EXECUTABLES],
    },
)
