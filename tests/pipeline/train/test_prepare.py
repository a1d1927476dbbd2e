"""What identifies a run's guiding encoder (runs with equal keys share one loaded encoder)."""

import dataclasses

import torch

from text2mesh.pipeline.settings.stylize import EncoderConfig, OptimConfig, StylizeConfig
from text2mesh.pipeline.train.prepare import guide_encoder_key


def test_random_weights_are_keyed_by_the_seed_they_are_drawn_from():
    cpu = torch.device("cpu")
    for spelling in ("none", "None", "NONE"):  # --pretrained none, however it is written
        config = StylizeConfig(clip=EncoderConfig(encoder="ViT-B-32", pretrained=spelling), optimizer=OptimConfig(seed=7))
        assert guide_encoder_key(config, cpu)[-1] == 7
        other_seed = dataclasses.replace(config, optimizer=OptimConfig(seed=8))
        assert guide_encoder_key(other_seed, cpu) != guide_encoder_key(config, cpu)
    trained = StylizeConfig(clip=EncoderConfig(encoder="ViT-B-32", pretrained="openai"), optimizer=OptimConfig(seed=7))
    assert guide_encoder_key(trained, cpu)[-1] is None  # trained weights are the same whatever the seed
    assert guide_encoder_key(trained, cpu) == guide_encoder_key(
        dataclasses.replace(trained, optimizer=OptimConfig(seed=8)), cpu)
