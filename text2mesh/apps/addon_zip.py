"""``text2mesh blender-addon --out FILE.zip``: the Blender add-on as a zip Blender installs.

The add-on's sources (``blender_addon/``) are plain files of this package that nothing in it imports
(they need Blender's bpy); this packs them under the folder ``text2mesh_blender/``, the add-on's
module name. Only the standard library is used, so the command stays as light as ``--help``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

MODULE = "text2mesh_blender"
SOURCE = Path(__file__).resolve().parent / "blender_addon"


def addon_files() -> list[Path]:
    """The add-on's source files, in a stable order (its Python modules; no caches)."""
    return sorted(path for path in SOURCE.glob("*.py") if path.is_file())


def write_addon_zip(out: str | Path) -> Path:
    """Write the installable add-on zip to ``out`` (replacing it) and return its path.

    Raises:
        OSError: when ``out`` cannot be written (its folder is created when missing).
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    with zipfile.ZipFile(partial, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for path in addon_files():
            # a fixed date: the same sources give the same bytes
            info = zipfile.ZipInfo(f"{MODULE}/{path.name}", date_time=(2020, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            archive.writestr(info, path.read_bytes(), compress_type=zipfile.ZIP_DEFLATED)
    partial.replace(out)  # a failed write leaves no half zip under the name asked for
    return out


def add_command(sub) -> None:
    """Add the ``blender-addon`` subcommand to the CLI's subparsers ``sub``."""
    parser = sub.add_parser(
        "blender-addon", help="write the Blender add-on (stylize from Blender's sidebar) as an installable zip",
        description="Write the text2mesh Blender add-on (module text2mesh_blender, Blender 3.4 or later) as a "
        "zip: install it with Edit > Preferences > Add-ons > Install, then find it in the 3D viewport's "
        "sidebar (N), tab text2mesh. It runs this text2mesh command in a child process.")
    parser.add_argument("--out", metavar="FILE.zip", default="text2mesh_blender.zip",
                        help="the zip to write (default: text2mesh_blender.zip)")

    def run(args) -> int:
        if not args.out.endswith(".zip"):
            from text2mesh.errors import Text2MeshError

            raise Text2MeshError(f"--out {args.out}: Blender installs an add-on from a .zip file; name it FILE.zip")
        print(f"wrote {write_addon_zip(args.out)}: install it in Blender with Edit > Preferences > Add-ons > "
              f"Install, and enable 'text2mesh'")
        return 0

    parser.set_defaults(run=run)
