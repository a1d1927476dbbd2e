"""Write examples/vase.obj: the procedural vase of revolution that `make demo` stylizes.

    python examples/make_vase.py [OUTPUT]

The shape comes from text2mesh.io.procedural.vase (a closed surface of revolution with a belly,
a neck and a lip, about 3.8k triangles), so the example needs no third-party mesh.
"""

from __future__ import annotations

import sys
from pathlib import Path

from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.io.procedural import vase


def main(argv: list[str]) -> int:
    output = Path(argv[0]) if argv else Path(__file__).with_name("vase.obj")
    vertices, faces = vase()
    save_mesh(mesh_from_arrays(vertices, faces, frame=None), output)
    print(f"wrote {output} ({len(vertices)} vertices, {len(faces)} faces)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
