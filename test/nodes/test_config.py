"""config/<node>.yaml lists every parameter each node declares, with the node's own default."""

import math
from pathlib import Path

import pytest
import yaml

from hdb_collab.core import DatabaseConfig
from hdb_collab.nodes.builder import BuilderNode
from hdb_collab.nodes.common import params_sections, section_applies, warn_unmatched_params_files
from hdb_collab.nodes.recogniser import RecogniserNode
from hdb_collab.nodes.sim_robot import SimRobotNode
from hdb_collab.nodes.synthesiser import SynthesiserNode
from test.conftest import ros_context

CONFIG = Path(__file__).parents[2] / "config"
BUILT_IN = {"use_sim_time", "start_type_description_service"}


def same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isinf(a):
        return a == b
    if isinstance(a, (list, tuple)) or hasattr(a, "tolist"):
        return len(list(a)) == len(list(b)) and all(same(x, y) for x, y in zip(list(a), list(b), strict=True))
    return a == b


@pytest.fixture(scope="module")
def context():
    with ros_context() as context:
        yield context


@pytest.mark.parametrize("node_class", [BuilderNode, RecogniserNode, SynthesiserNode, SimRobotNode])
def test_every_parameter_and_default_is_in_the_yaml(node_class, context):
    node = node_class(context=context)
    try:
        name = node.get_name()
        parameters = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())[f"/**/{name}"]["ros__parameters"]
        declared = {p: node.get_parameter(p).value for p in node._parameters if p not in BUILT_IN}
        assert set(parameters) == set(declared)
        for parameter, value in declared.items():
            assert same(value, parameters[parameter]), parameter
            assert node.describe_parameter(parameter).description, f"{parameter} has no description"
    finally:
        node.destroy_node()


@pytest.mark.parametrize("remap", [[], ["-r", "__ns:=/robot1"], ["-r", "__ns:=/cell/robot1"]])
@pytest.mark.parametrize(
    ("node_class", "name"),
    [
        (BuilderNode, "hdb_builder"),
        (RecogniserNode, "hdb_recogniser"),
        (SynthesiserNode, "hdb_synthesiser"),
        (SimRobotNode, "hdb_sim_robot"),
    ],
)
def test_the_installed_params_file_applies_in_any_namespace(node_class, name, remap, context):
    """``--params-file config/<node>.yaml``, as the README runs it; a robot's nodes run in a namespace.

    Keyed ``hdb_synthesiser:`` the file matched ``/hdb_synthesiser`` only: under ``-r __ns:=/robot1``
    it was ignored without a word, every parameter left at its default.
    """
    config = CONFIG / f"{name}.yaml"
    node = node_class(context=context, cli_args=["--ros-args", "--params-file", str(config), *remap])
    try:
        parameters = next(iter(yaml.safe_load(config.read_text()).values()))["ros__parameters"]
        assert set(node._parameter_overrides) == set(parameters), node.get_fully_qualified_name()
    finally:
        node.destroy_node()


def test_the_builder_builds_the_tree_the_python_api_builds(context):
    """The tree's defaults were tuned by LOOCV (DatabaseConfig); the builder once kept older ones."""
    node = BuilderNode(context=context)
    try:
        tree = DatabaseConfig()
        for field in ("min_node_size", "variability_threshold", "max_levels", "seed", "kmeans_restarts"):
            assert node.get_parameter(field).value == getattr(tree, field), field
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ("section", "node", "applies"),
    [
        ("/**/hdb_synthesiser", "/hdb_synthesiser", True),
        ("/**/hdb_synthesiser", "/cell/robot1/hdb_synthesiser", True),
        ("/**/hdb_synthesiser", "/left", False),
        ("/**", "/robot1/left", True),
        ("/hdb_synthesiser", "/hdb_synthesiser", True),
        ("/hdb_synthesiser", "/robot1/hdb_synthesiser", False),
        ("/*/hdb_synthesiser", "/robot1/hdb_synthesiser", True),
        ("/*/hdb_synthesiser", "/cell/robot1/hdb_synthesiser", False),
    ],
)
def test_a_params_file_section_applies_by_rcls_wildcards(section, node, applies):
    assert section_applies(section, node) == applies


def test_nested_params_file_keys_are_namespaces():
    tree = yaml.safe_load("robot1:\n  left:\n    ros__parameters: {rate: 1.0}\n/**:\n  ros__parameters: {}\n")
    assert list(params_sections(tree)) == ["/robot1/left", "/**"]


@pytest.mark.parametrize(("remap", "unmatched"), [("__ns:=/robot1", False), ("__node:=left", True)])
def test_a_params_file_with_no_section_for_the_node_is_named(remap, unmatched, context):
    config = str(CONFIG / "hdb_sim_robot.yaml")
    args = ["--ros-args", "--params-file", config, "-r", remap]
    node = SimRobotNode(context=context, cli_args=args)
    try:
        assert warn_unmatched_params_files(node, args) == ([config] if unmatched else [])
    finally:
        node.destroy_node()
