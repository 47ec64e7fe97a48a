from glob import glob

from setuptools import find_packages, setup

package_name = "softarm_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
        ("lib/" + package_name, ["scripts/fake_hardware", "scripts/fake_valve_board"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="softarm developers",
    maintainer_email="softarm@example.com",
    description="The simulated softarm: arm model, fake hardware node, fake Modbus valve board.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "softarm_arm = softarm_sim.armfile:main",
        ],
    },
)
