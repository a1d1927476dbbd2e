"""A config field's typed Setting: misspelt options and hand-written metadata are errors, flags derive from fields."""

import dataclasses

import pytest

from text2mesh.config_fields import Setting, flag_of, setting, setting_of
from text2mesh.errors import ConfigError
from text2mesh.pipeline.settings.stylize import (
    BATCH_OWNED,
    NOT_IN_JOB_ID,
    RESUME_MAY_SET,
    AnchorConfig,
    AugmentConfig,
    OutputConfig,
    StylizeConfig,
    ViewConfig,
)


def test_a_misspelt_option_is_an_error_when_the_class_is_defined():
    with pytest.raises(TypeError):
        setting(1, flg="--n")  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="resume"):
        setting(1, resume="may-change")
    with pytest.raises(ValueError, match="--"):
        setting(1, flag="views")


def test_hand_written_metadata_is_refused_where_it_is_read():
    @dataclasses.dataclass
    class Loose:
        n: int = dataclasses.field(default=1, metadata={"flag": "--count"})

    with pytest.raises(TypeError, match="setting"):
        setting_of(dataclasses.fields(Loose)[0])


def test_a_plain_field_has_the_plain_setting():
    @dataclasses.dataclass
    class Plain:
        n: int = 1

    assert setting_of(dataclasses.fields(Plain)[0]) == Setting()


def test_the_flag_of_a_field_is_its_command_line_spelling():
    assert flag_of(ViewConfig, "n_views") == "--views"
    assert flag_of(ViewConfig, "camera_distance") == "--camera-distance"
    assert flag_of(AugmentConfig, "crop") == "--no-crop"  # the flag that changes it
    assert flag_of(StylizeConfig, "target_meshes") == "--target-mesh"
    assert flag_of(AnchorConfig, "n_views") == "--views"


def test_messages_name_the_flag_derived_from_the_field():
    with pytest.raises(ConfigError, match=r"^--views must be a positive integer, got 0$"):
        ViewConfig(n_views=0).validate()
    with pytest.raises(ConfigError, match=r"^--texture must be 0 \(no texture\)"):
        OutputConfig(texture=5).validate()
    with pytest.raises(ConfigError, match=r"^--augs must be a positive integer"):
        AugmentConfig(n_augs=0).validate()


def test_the_resume_and_batch_rules_are_read_from_the_settings():
    assert RESUME_MAY_SET == {"mesh", "prompt", "iterations", "preview_every", "out", "overwrite", "resume",
                              "device", "progress"}
    assert BATCH_OWNED == {"out", "overwrite", "resume", "device", "progress"}
    assert NOT_IN_JOB_ID == {"preview_every"}
