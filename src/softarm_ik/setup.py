from glob import glob

from setuptools import find_packages, setup

package_name = "softarm_ik"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config/tasks", glob("config/tasks/*.yaml")),
        (
            "lib/" + package_name,
            ["scripts/collector", "scripts/ik_controller", "scripts/task_node"],
        ),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="softarm developers",
    maintainer_email="softarm@example.com",
    description="softarm data collection, datasets, dual LSTMs, controller, evaluation.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "softarm_train = softarm_ik.learn.train:main",
            "softarm_evaluate = softarm_ik.evaluation.evaluate:main",
            "softarm_ablation = softarm_ik.evaluation.ablation:main",
            "softarm_dataset = softarm_ik.data.dataset:main",
        ],
    },
)
