from glob import glob

from setuptools import find_packages, setup

package_name = "hdb_collab"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hdb_collab maintainers",
    maintainer_email="maintainers@users.noreply.hdbcollab.example",
    description="Cooperative human-robot movements through a dual hierarchical database search.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            f"{name} = hdb_collab.nodes.{module}:main"
            for name, module in (
                ("hdb_builder", "builder"),
                ("hdb_recogniser", "recogniser"),
                ("hdb_synthesiser", "synthesiser"),
                ("hdb_replay", "replay"),
                ("hdb_record", "record"),
                ("hdb_sim_robot", "sim_robot"),
                ("hdb_make_bags", "make_bags"),
            )
        ]
        + ["hdb_evaluate = hdb_collab.evaluation.cli:main"],
    },
)
