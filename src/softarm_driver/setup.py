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
        ("lib/" + package_name, ["scripts/valve_bridge"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="softarm developers",
    maintainer_email="softarm@example.com",
    description="softarm proportional-valve bridge over Modbus (TCP or RTU) and its safety rules.",
    license="Apache-2.0",
)
