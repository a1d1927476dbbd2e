"""The command line names every format the reader registry reads."""

import cli
from text2mesh.io.formats import READABLE


def test_the_mesh_help_lists_every_readable_format():
    for suffix in READABLE:
        assert suffix in cli._MESH_FORMATS, suffix
