import os
from glob import glob

from setuptools import find_packages, setup

package_name = "hdb_collab"


def tree(folder):
    """``data_files`` entries installing ``folder`` (every file under it) to share/hdb_collab/folder."""
    return [
        (f"share/{package_name}/{root}", sorted(os.path.join(root, name) for name in files))
        for root, _, files in sorted(os.walk(folder))
        if files
    ]


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.xml")),
        *tree("bags"),  # the demonstrations the README builds from, for an install without the sources
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hdb_collab maintainers",
    maintainer_email="maintainers@users.noreply.hdbcollab.example",
    description="Cooperative human-robot movements through a dual hierarchical database search.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [  # each started through hdb_collab.entry (a Ctrl-C while importing: one line)
            f"{name} = hdb_collab.entry:{name}"
            for name in (
                "hdb_builder",
                "hdb_recogniser",
                "hdb_synthesiser",
                "hdb_replay",
                "hdb_record",
                "hdb_sim_robot",
                "hdb_make_bags",
                "hdb_evaluate",
            )
        ],
    },
)
