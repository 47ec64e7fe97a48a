from glob import glob

from setuptools import find_packages, setup

package_name = "softarm_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
        ("share/" + package_name + "/launch", glob("launch/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="softarm developers",
    maintainer_email="softarm@example.com",
    description="softarm valves, simulated arm, data collection and recorder.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "softarm = softarm_driver.cli:main",
            "valve_bridge = softarm_driver.valve_bridge:main",
            "fake_valve_board = softarm_driver.fake_valve_board:main",
            "fake_hardware = softarm_driver.fake_hardware:main",
            "recorder = softarm_driver.recorder:main",
            "collector = softarm_driver.collector:main",
            "bag_recover = softarm_driver.bag.recover:main",
        ],
    },
)
