"""The demo encoder's vocabulary check of prompts."""

import re
import warnings

import numpy as np
import pytest

from text2mesh.encoders.demo.vocabulary import CONTENT_WORDS, FUNCTION_WORDS, check_demo_prompt
from text2mesh.errors import EncoderError
from tools.demo_encoder.data import caption, sample_style


def test_the_vocabulary_is_exactly_the_training_captions_words():
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(20000):
        seen.update(re.findall(r"[a-z]+", caption(sample_style(rng), rng)))
    assert seen == CONTENT_WORDS | FUNCTION_WORDS


def test_known_prompt_passes_silently():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_demo_prompt("A blue and yellow striped sphere") == []


def test_unknown_words_are_named_once_with_what_is_known():
    with pytest.warns(UserWarning) as caught:
        unknown = check_demo_prompt("a vase made of wicker, of wicker")
    assert unknown == ["made", "of", "wicker"]
    message = str(caught[0].message)
    assert "'made', 'of', 'wicker'" in message and "striped" in message and "bumpy" in message


@pytest.mark.parametrize("prompt", ["made of wicker", "a lamp", "!!!"])
def test_a_prompt_without_any_known_word_is_refused_unless_allowed(prompt):
    with pytest.raises(EncoderError, match="knows none of its words.*--allow-unknown-words"):
        check_demo_prompt(prompt, "PROMPT")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_demo_prompt(prompt, "PROMPT", allow_unknown=True)
