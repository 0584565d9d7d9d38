"""Parameters are declared once (settings.py): the YAML, docs/PARAMETERS.md's table and the node agree."""
import pathlib

import yaml
from rclpy.parameter import Parameter

from terrain_deform.ros.params import dynamic_parameters
from terrain_deform.shell import settings
from terrain_deform.shell.settings import BodySettings, Limits, declared_fields, default_of, parameters
from terrain_deform.testing import TerrainHarness

REPO = pathlib.Path(__file__).resolve().parents[2]
REGENERATE = "run `python -m terrain_deform.shell.settings` after changing terrain_deform/shell/settings.py"


def test_the_config_file_is_the_generated_one():
    assert (REPO / "config" / "terrain.yaml").read_text() == settings.yaml_text(), REGENERATE


def test_the_parameter_table_is_the_generated_one():
    table = (REPO / settings.PARAMETERS_DOC).read_text()
    assert settings.with_table(table) == table, REGENERATE


def test_the_yaml_holds_every_default_and_the_node_declares_exactly_these(tmp_path):
    values = yaml.safe_load(settings.yaml_text())[settings.PARAMS_KEY]["ros__parameters"]

    def lookup(name):
        node = values
        for part in name.split("."):
            node = node[part]
        return node

    for name, default, _ in parameters():
        assert lookup(name) == default, name
    with TerrainHarness(parameter_overrides=[Parameter("bodies.names", value=["wheel"])]) as h:
        names = h.node.list_parameters([], 0).names
        ros_own = ("use_sim_time", "start_type_description_service")  # declared by rclpy itself
        declared = {n for n in names if not n.startswith("material_constants.") and n not in ros_own}
        expected = {name for name, _, _ in parameters()} | {"bodies.names"} | \
            {f"bodies.wheel.{f.name}" for f in declared_fields(BodySettings)}
        assert declared == expected
        for name, default, spec in parameters():
            got = h.node.describe_parameter(name)
            assert got.read_only == (not spec.dynamic), name
            assert h.node.get_parameter(name).value == default, name
    assert set(dynamic_parameters()) == {n for n, _, s in parameters() if s.dynamic}
    limits = Limits()
    for f in declared_fields(Limits):
        assert getattr(limits, f.name) == default_of(f)
