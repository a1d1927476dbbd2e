"""The one rebuild of nested configs from JSON values or flat leaves."""

import dataclasses

import pytest

from text2mesh.config_dicts import config_from_dict, config_from_leaves, config_to_dict
from text2mesh.errors import ConfigError
from text2mesh.pipeline.settings.commands import EvaluateConfig
from text2mesh.pipeline.settings.stylize import FieldConfig, StylizeConfig, ViewConfig
from text2mesh.pipeline.settings.stylize import config_from_dict as stylize_from_dict


def _json_like(value):
    """Tuples as lists, as a config.json read back holds them."""
    if isinstance(value, dict):
        return {k: _json_like(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_like(v) for v in value]
    return value


def test_a_nested_config_round_trips_through_its_json_layout():
    config = StylizeConfig(mesh="m.obj", prompt="a red vase", regions=(("seat", "a red seat"),),
                           views=ViewConfig(anchor=(10.0, 20.0), view_sigma=(30.0,)),
                           network=FieldConfig(symmetry="x", sigma=3.0))
    again = config_from_dict(StylizeConfig, _json_like(config_to_dict(config)))
    assert again == config and again.regions == (("seat", "a red seat"),) and again.views.anchor == (10.0, 20.0)


def test_keys_left_out_keep_their_defaults_and_an_integer_is_taken_for_a_float():
    config = config_from_dict(StylizeConfig, {"network": {"sigma": 2}})
    assert config.network.sigma == 2.0 and isinstance(config.network.sigma, float)
    assert config.views == ViewConfig()


@pytest.mark.parametrize("data, message", [
    ({"netwrok": {}}, r"^config\.json: unknown setting 'netwrok'"),
    ({"network": {"sigmaa": 1.0}}, r"^config\.json: unknown setting network\.'sigmaa'"),
    ({"network": {"width": "wide"}}, r"^config\.json: network\.width must be an integer, got 'wide'$"),
    ({"network": {"field": 1}}, r"network\.field must be true or false, got 1"),
    ({"views": {"anchor": ["a", 2]}}, r"views\.anchor must be a list of 2 values or null"),
    ({"regions": [["seat", 3]]}, r"regions must be a list, got"),
    ({"network": 3}, r"network must be a mapping of settings"),
    ({"prompt": 7}, r"prompt must be a text or null, got 7"),
])
def test_an_unknown_key_or_a_wrong_type_is_one_config_error(data, message):
    with pytest.raises(ConfigError, match=message):
        config_from_dict(StylizeConfig, data, "config.json")


def test_the_stylize_rebuild_is_the_generic_one_over_a_config_json_object():
    assert stylize_from_dict({"resolved": {}, "schema": 2, "seed": 1}) == StylizeConfig()  # the record's keys
    with pytest.raises(ConfigError, match=r"unknown setting network\.'colour'"):
        stylize_from_dict({"network": {"colour": "red"}})


def test_a_required_field_left_out_is_named():
    @dataclasses.dataclass
    class Frame:
        vertices: int
        scale: float = 1.0

    with pytest.raises(ConfigError, match=r"^here: no vertices; give it$"):
        config_from_dict(Frame, {"scale": 2.0}, "here")


def test_flat_leaves_fill_the_nested_sections_and_other_names_are_not_read():
    config = config_from_leaves(StylizeConfig, {"mesh": "m.obj", "sigma": 4.0, "n_views": 3, "command": "stylize",
                                                "view_sigma": [10.0, 20.0]})
    assert config.mesh == "m.obj" and config.network.sigma == 4.0 and config.views.n_views == 3
    assert config.views.view_sigma == (10.0, 20.0)
    assert config_from_leaves(EvaluateConfig, {"runs": ["a", "b"]}).runs == ("a", "b")
    with pytest.raises(ConfigError, match="n_views must be an integer"):
        config_from_leaves(StylizeConfig, {"n_views": "3"}, "row 2")
