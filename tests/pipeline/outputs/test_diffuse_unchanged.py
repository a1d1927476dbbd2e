"""A diffuse run's files are exactly what they were before ``--material pbr`` reached the writers.

The digests below were taken from main's code (commit b2636fe) on these same inputs, before the
material was added to the writers and the bake. The meshes, OBJ and MTL are hashed as bytes; the PNG
images (on their own and inside the GLB) by their decoded pixels and text chunks, so that another
zlib's compression of the same pixels does not count as a change.
"""

import hashlib
import io
import json
import struct

import numpy as np
import pytest
import torch
from PIL import Image

from tests.common import procedural
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.io.mesh import Normalization
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.outputs.meshes import save_meshes
from text2mesh.pipeline.outputs.textured import texture_style
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.settings.sections import FieldConfig

GOLDEN = {
    'plain.ply': '05d999217ac34512cd64aee0b5285883694e9c1cc6e0b6f3840312650b613153',
    'colored.ply': 'c9a6419b8765ee3b3b752ee92f138b0b2e2302c6308b8dc5607511f9439df742',
    'plain.obj': '35d801361eee9a8cfb7db0db6f42e38895ecfb797f1bd8ac29773a30b6a014ec',
    'colored.obj': '52659ae22b905f9642f73701a661c11b4f02137f27d9d696609f58c27baa789f',
    'plain.glb': '35d14553b889b5043fbb64f6e36d82d7387a43d4c711a17415a6175ce8258988',
    'colored.glb': 'f4141c2be8ec4e754ed521e07befb4bc29c55f2dafc1ae2b0139811f16f634ae',
    'run/mesh.ply': 'f781556f8c43d1444a9340dd34b0a068e986b103cc3c8c9a972e0bf783a8590d',
    'run/mesh.obj': '57604cf8a84300554c26f44afddfd020b6b7cafa308afb51630757a2d79ae285',
    'run/mesh.glb': 'beb099c21ee0170a3f85037ae21587fa88322ddbd7408151b8538f09547e0e83',
    'interpolate/texture.png': '89f30db8e08cf1d76ae80fd2d37256cc4c5f9ead27f49efafecdc8de93da8c7a',
    'interpolate/normal.png': 'fa2665aeb83eeaae0936b5c2ef81fbdbde5123453e613bacc957d57bd2234c96',
    'interpolate/displacement.png': '0ec0910c92a6c9bf759ee33d1b1345150873dc405ebb51af426a43320b29d1ac',
    'interpolate/mesh_textured.glb': '84b4cd2699cd0e1f7c14cc920ec625f80b92fb1fc12ebed433735fa242f1df11',
    'interpolate/mesh_textured.obj': '0038119f11599bc83b19c0b2916dcd61c92e4490f4f510d051aeb944f17af343',
    'interpolate/mesh_textured.mtl': 'c772f888eb1b08525d08f70beebbe6dee7daee1bf7680a36fb75580f8fad0bf4',
    'interpolate/render_textured.png': '8af4f8621e70a34e5c5f8714d2e3b698c74fce152df933016a92f3b403a99447',
    'field/texture.png': '4cc8822f1f1f53a30c0647f04d8b159cc4a7e6f9bdcc7cec16213d5b9fbc8b26',
    'field/normal.png': 'f562aa541cea057e4c5b9a0dcea13c8db669582138cb4e58373ee219b0f5e730',
    'field/displacement.png': '6554aa2b4058aaa74251f20d93fa0754eeae149d7ad8c60901bb47d6be19f481',
    'field/mesh_textured.glb': '4210aa67f324b6d38a76d4cbd29b8240b177c2f9b38a8182e6660285d2c56f61',
    'field/mesh_textured.obj': '0038119f11599bc83b19c0b2916dcd61c92e4490f4f510d051aeb944f17af343',
    'field/mesh_textured.mtl': 'c772f888eb1b08525d08f70beebbe6dee7daee1bf7680a36fb75580f8fad0bf4',
    'field/render_textured.png': 'f9a77563dc8a62e346672ed660f8e94cff7f7a0f489ec0bc9e1086caaa2f30a0',
}


def _png_digest(data: bytes) -> str:
    image = Image.open(io.BytesIO(data))
    image.load()
    pixels = np.asarray(image)
    text = json.dumps(sorted(getattr(image, "text", {}).items()))
    return hashlib.sha256(f"{image.mode}{pixels.shape}{pixels.dtype}{text}".encode() + pixels.tobytes()).hexdigest()


def _glb_digest(data: bytes) -> str:
    """The JSON chunk and every buffer view, images by their pixels."""
    (length,) = struct.unpack_from("<I", data, 12)
    document = json.loads(data[20:20 + length])
    blob = data[20 + length + 8:]
    images = {picture["bufferView"] for picture in document.get("images", [])}
    parts = [data[20:20 + length]]
    for index, view in enumerate(document["bufferViews"]):
        chunk = blob[view["byteOffset"]:view["byteOffset"] + view["byteLength"]]
        parts.append(_png_digest(chunk).encode() if index in images else chunk)
    return hashlib.sha256(b"|".join(parts)).hexdigest()


def _digest(path) -> str:
    data = path.read_bytes()
    if path.suffix == ".png":
        return _png_digest(data)
    if path.suffix == ".glb":
        return _glb_digest(data)
    return hashlib.sha256(data).hexdigest()


def _diffuse_field(vertices: np.ndarray) -> torch.nn.Module:
    """A small diffuse field whose zero-started last layers are drawn at random, so the colours and relief vary."""
    config = FieldConfig(n_frequencies=16, width=32, depth=1, branch_depth=1, max_displacement=0.05)
    model = build_field(config, torch.from_numpy(vertices), seed=3)
    generator = torch.Generator().manual_seed(5)
    with torch.no_grad():
        for branch in (model.color_branch, model.displacement_branch):
            branch[-1].weight.copy_(torch.randn(branch[-1].weight.shape, generator=generator) * 0.3)
    return model


def written_files(root) -> dict[str, str]:
    """``{name: digest}`` of the diffuse files: save_mesh in each format, save_meshes, and both bakes' copies."""
    vertices, faces = procedural.torus(rings=12, segments=8)
    mesh = mesh_from_arrays(vertices * 3 + np.float32([1, 2, -4]), faces)
    colors = np.random.default_rng(0).random((len(mesh.vertices), 3)).astype(np.float32)
    paths = []
    for suffix in (".ply", ".obj", ".glb"):
        save_mesh(mesh, root / f"plain{suffix}")
        save_mesh(mesh, root / f"colored{suffix}", colors)
        paths += [root / f"plain{suffix}", root / f"colored{suffix}"]
    moved = mesh.vertices + 0.01 * mesh.normals
    paths += save_meshes(mesh, moved, colors, RunFolder(root / "run").meshes)
    sphere = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    model = _diffuse_field(sphere.vertices)
    for mode in ("interpolate", "field"):
        copy = RunFolder(root / mode).textured
        result = texture_style(copy, sphere, Normalization(), model, iteration=0, color_only=False, size=64, mode=mode,
                               anchor=(30.0, 20.0), preview_size=48, progress=False)
        paths += [path for path in result.files]
    return {str(path.relative_to(root)): _digest(path) for path in paths}


def test_a_diffuse_run_writes_the_same_files_as_before(tmp_path):
    found = written_files(tmp_path)
    assert found == GOLDEN


if __name__ == "__main__":  # print the digests of this checkout's code (how GOLDEN was made)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        for name, digest in written_files(Path(folder)).items():
            print(f"    {name!r}: {digest!r},")
