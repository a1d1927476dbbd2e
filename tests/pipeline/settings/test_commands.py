"""The commands' argparse readers of numbers: a value in range is read, anything else refused in one line."""

import argparse

import pytest

from text2mesh.pipeline.settings.commands import cosine, positive_int, tcp_port


@pytest.mark.parametrize("reader, text, value", [(positive_int, "3", 3), (tcp_port, "65535", 65535),
                                                 (cosine, "-1", -1.0), (cosine, "0.25", 0.25)])
def test_a_number_in_range_is_read(reader, text, value):
    assert reader(text) == value and type(reader(text)) is type(value)


@pytest.mark.parametrize("reader, text, said", [
    (positive_int, "0", "expected a positive integer, got 0"),
    (positive_int, "2.5", "expected a positive integer, got '2.5'"),
    (tcp_port, "0", "expected a TCP port in 1..65535, got 0"),
    (tcp_port, "65536", "expected a TCP port in 1..65535, got 65536"),
    (cosine, "1.5", "expected a cosine in [-1, 1], got 1.5"),
    (cosine, "nan", "expected a cosine in [-1, 1], got nan"),
    (cosine, "high", "expected a cosine in [-1, 1], got 'high'"),
])
def test_anything_else_is_refused_saying_what_was_expected(reader, text, said):
    with pytest.raises(argparse.ArgumentTypeError) as refused:
        reader(text)
    assert str(refused.value) == said


def test_each_reader_is_named_for_argparse_s_messages():
    assert [reader.__name__ for reader in (positive_int, tcp_port, cosine)] == ["positive_int", "tcp_port", "cosine"]
