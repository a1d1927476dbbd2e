"""Contact sheet and score map of an anchor search."""

import numpy as np
import open3d as o3d
import pytest
from matplotlib import colormaps
from PIL import Image

from tests.common import procedural
from text2mesh.errors import ConfigError
from text2mesh.io import mesh_from_arrays
from text2mesh.pipeline.anchor.report import (
    check_output_path,
    contact_sheet,
    score_map_colors,
    write_contact_sheet,
    write_score_map,
)
from text2mesh.pipeline.anchor.search import AnchorResult, ViewScore

VIRIDIS = colormaps["viridis"]


@pytest.fixture(scope="module")
def sphere():
    return mesh_from_arrays(*procedural.icosphere(3))


def _result(*views):
    views = sorted((ViewScore(*v, v[2]) for v in views), key=lambda v: -v.score)
    return AnchorResult(views[0].azimuth, views[0].elevation, views[0].score, views)


def test_score_map_shape_and_range(sphere):
    colors = score_map_colors(sphere, _result((0.0, 0.0, 0.3), (180.0, 0.0, 0.1)))
    assert colors.shape == (len(sphere.vertices), 3)
    assert colors.dtype == np.float32
    assert colors.min() >= 0 and colors.max() <= 1


def test_score_map_colours_each_side_by_the_view_facing_it(sphere):
    # cameras at azimuth 0 (+x), 90 (+z), 180 (-x), 270 (-z) with four scores
    result = _result((0.0, 0.0, 0.4), (90.0, 0.0, 0.3), (180.0, 0.0, 0.1), (270.0, 0.0, 0.2))
    colors = score_map_colors(sphere, result)
    x, z = sphere.vertices[:, 0], sphere.vertices[:, 2]
    sides = {  # vertices clearly inside each camera's Voronoi cell -> expected normalized score
        1.0: (x > np.abs(z) + 0.05), 2 / 3: (z > np.abs(x) + 0.05),
        0.0: (-x > np.abs(z) + 0.05), 1 / 3: (-z > np.abs(x) + 0.05),
    }
    for unit, inside in sides.items():
        assert inside.sum() > 20
        np.testing.assert_allclose(colors[inside], np.tile(VIRIDIS(unit)[:3], (inside.sum(), 1)), atol=1e-6)


def test_score_map_of_equal_scores_is_uniform(sphere):
    colors = score_map_colors(sphere, _result((0.0, 0.0, 0.2), (180.0, 0.0, 0.2)))
    np.testing.assert_allclose(colors, np.tile(VIRIDIS(0.5)[:3], (len(colors), 1)), atol=1e-6)


def test_write_score_map_round_trips_through_ply(tmp_path, sphere):
    result = _result((0.0, 0.0, 0.4), (180.0, 0.0, 0.1))
    path = write_score_map(sphere, result, tmp_path / "maps" / "score.ply")
    written = o3d.io.read_triangle_mesh(str(path))
    assert len(written.vertices) == len(sphere.vertices)
    assert written.has_vertex_colors()
    np.testing.assert_allclose(np.asarray(written.vertex_colors), score_map_colors(sphere, result), atol=1 / 255 + 1e-6)


def test_contact_sheet_layout_winner_and_content(sphere):
    tile = 96
    views = [(36.0 * i, 10.0, 0.1 + 0.01 * i) for i in range(5)]
    colors = np.tile(np.float32([0.1, 0.2, 0.9]), (len(sphere.vertices), 1))  # blue sphere
    sheet = np.asarray(contact_sheet(sphere, _result(*views), tile_size=tile, colors=colors)).astype(int)
    cell = tile + 26
    assert sheet.shape == (2 * cell, 3 * tile, 3)  # ceil(sqrt(5)) = 3 columns, 2 rows
    red = (sheet[..., 0] > 180) & (sheet[..., 1] < 80) & (sheet[..., 2] < 80)
    assert red[0:cell, 0].all() and red[0, 0:tile].all()  # the winner (rank 1) is framed in red
    assert not red[:, tile:].any()  # nothing else is red
    for rank in range(5):
        y, x = (rank // 3) * cell, (rank % 3) * tile
        inside = sheet[y + 4 : y + tile - 4, x + 4 : x + tile - 4]
        blue = (inside[..., 2] > inside[..., 0] + 60)
        assert blue.mean() > 0.1  # each tile shows the blue mesh (a sphere of diameter 1 covers ~16%)
    assert (sheet[cell + 4 :, 2 * tile + 4 :] == 255).all()  # the sixth cell stays empty


def test_write_contact_sheet_png(tmp_path, sphere):
    path = write_contact_sheet(sphere, _result((0.0, 0.0, 0.3), (120.0, 0.0, 0.2)), tmp_path / "sheet.png", tile_size=96)
    with Image.open(path) as image:
        assert image.format == "PNG"
        assert image.size == (2 * 96, 96 + 26)
    assert [p.name for p in tmp_path.iterdir()] == ["sheet.png"]  # no temporary left behind


def test_bad_sheet_paths_fail_before_anything_is_written(tmp_path, sphere):
    result = _result((0.0, 0.0, 0.3))
    with pytest.raises(ConfigError, match="--sheet"):
        write_contact_sheet(sphere, result, tmp_path / "sheet.jpg")
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(ConfigError, match="directory"):
        write_contact_sheet(sphere, result, tmp_path / "dir.png")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        check_output_path(tmp_path / "file" / "sheet.png", (".png",), "--sheet")
    with pytest.raises(ConfigError):
        contact_sheet(sphere, result, tile_size=64)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.png", "file"]
