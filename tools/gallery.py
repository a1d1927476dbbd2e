"""Make the gallery of docs/gallery.md: real stylize runs with the built-in demo encoder, and small pictures of them.

    python tools/gallery.py [--out-images docs/images/gallery] [--page docs/gallery.md] [--work outputs/gallery]
                            [--iterations N] [--jobs 2] [--draft]

Each run is the CLI itself (``cli.py stylize ... --encoder demo``, one process per run, one torch thread
each, ``--jobs`` of them at a time), on the bundled ``examples/vase.obj`` or on a procedural mesh that
this script first writes under ``WORK/meshes/``. The pictures copied out of the run folders are
downsized so that the repository stays small; ``gallery.json`` next to them lists each picture with
its caption and the exact command line of its run, and the page shows them with those commands.
``--iterations`` and ``--draft`` (tiny renders and textures) exist for the script's own test: the
committed gallery is made without them (``make gallery``).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = "gallery.json"
ENCODER = "demo"
DRAFT_OPTIONS = ("--preview-size", "64", "--turntable-frames", "3", "--turntable-size", "48", "--texture", "32")
"""What ``--draft`` adds to every run: the outputs' sizes only, so that the test of the script is quick."""


@dataclass(frozen=True)
class Run:
    """One ``stylize`` run of the gallery.

    Attributes:
        name: its folder under the work directory.
        mesh: ``examples/vase.obj``, or the name of a procedural mesh of ``MESHES`` (written to
            ``WORK/meshes/NAME.obj``).
        prompt: the text target, or None for a run of regions alone.
        options: the flags between the prompt and ``--encoder``.
        iterations: its iterations unless ``--iterations`` says otherwise.
    """

    name: str
    mesh: str
    prompt: str | None
    options: tuple[str, ...]
    iterations: int


@dataclass(frozen=True)
class Picture:
    """One picture of the gallery, taken from one run's folder.

    Attributes:
        image: its file name in the images folder (the names docs/ links to).
        run: the name of its ``Run``.
        source: the run folder's file it is made from.
        size: the longest side it is downsized to, in pixels.
        caption: what the page says under it; ``{iterations}`` is the run's count.
    """

    image: str
    run: str
    source: str
    size: int
    caption: str


RUNS = (
    # the reference demo run of `make demo`, as it is
    Run("vase", "examples/vase.obj", "a blue and yellow striped vase", ("--no-progressive",), 300),
    Run("regions", "vase_parts", None,
        ("--region", "neck", "a red vase", "--region", "body", "a blue vase", "--no-progressive"), 200),
    Run("pbr", "sphere", "a red sphere with white spots", ("--material", "pbr", "--no-progressive"), 150),
    # a torus seen edge-on (the anchor search's pick: its scores are flat on a torus) hides its hole
    Run("bumpy", "torus", "a bumpy gray torus", ("--geometry-only", "--anchor", "90", "35", "--no-progressive"), 150),
)

PICTURES = (
    Picture("vase_render.png", "vase", "render.png", 256,
            'The example vase, "a blue and yellow striped vase", {iterations} iterations (demo encoder).'),
    Picture("vase_textured.png", "vase", "render_textured.png", 256,
            "The same run's textured copy (mesh_textured.glb), rendered with its baked texture."),
    Picture("vase_turntable.gif", "vase", "turntable.gif", 160,
            "The same run's turntable.gif."),
    Picture("regions.png", "regions", "render.png", 256,
            'Two OBJ groups, a prompt each: the neck "a red vase", the body "a blue vase" '
            "(demo encoder, {iterations} iterations)."),
    Picture("pbr.png", "pbr", "render.png", 256,
            '--material pbr: base colour, roughness and metallic per vertex, "a red sphere with white spots" '
            "(demo encoder, {iterations} iterations)."),
    Picture("bumpy_torus.png", "bumpy", "render.png", 256,
            '--geometry-only: displacements along the normals alone, "a bumpy gray torus" '
            "(demo encoder, {iterations} iterations)."),
)


def _obj(vertices, faces) -> str:
    from text2mesh.io.writers import write_obj

    return write_obj(vertices, faces, None).decode("ascii")


def _torus() -> str:
    from text2mesh.io import procedural

    # four times the default's vertices (48 x 24): a displacement moves vertices, and the bumps need some to move
    return _obj(*procedural.torus(rings=96, segments=48))


def _sphere() -> str:
    from text2mesh.io import procedural

    return _obj(*procedural.icosphere(4))


def _vase_parts() -> str:
    """The procedural vase (the shape of examples/vase.obj) in two OBJ groups: ``neck`` above the belly, ``body``."""
    from text2mesh.io import procedural

    vertices, faces = procedural.vase()
    below_neck = vertices[faces].mean(axis=1)[:, 1] < 0.15
    return procedural.parts_obj(vertices, faces, below_neck.astype(int), ["neck", "body"])


MESHES = {"torus": _torus, "sphere": _sphere, "vase_parts": _vase_parts}
"""The procedural meshes by name: each returns the text of its OBJ file."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line, as the CLI's."""

    def error(self, message: str):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The script's options."""
    parser = _Parser(prog="tools/gallery.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                     allow_abbrev=False)
    parser.add_argument("--out-images", type=Path, default=ROOT / "docs" / "images" / "gallery",
                        help="folder of the pictures and gallery.json (default: docs/images/gallery)")
    parser.add_argument("--page", type=Path, default=ROOT / "docs" / "gallery.md",
                        help="the Markdown page that shows them (default: docs/gallery.md)")
    parser.add_argument("--work", type=Path, default=ROOT / "outputs" / "gallery",
                        help="folder of the procedural meshes, the runs and their logs (default: outputs/gallery)")
    parser.add_argument("--iterations", type=_positive, help="every run's iterations (default: each run's own)")
    parser.add_argument("--jobs", type=_positive, default=2, help="runs at a time (default: 2)")
    parser.add_argument("--draft", action="store_true",
                        help="tiny renders, turntables and textures (for the script's test; not a gallery to commit)")
    return parser


def _shown(path: Path) -> str:
    """``path`` as the commands name it: relative to the repository (the runs' working directory) when inside it."""
    path = path.resolve()
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)


def _mesh_path(run: Run, work: Path) -> str:
    return run.mesh if run.mesh.endswith(".obj") else _shown(work / "meshes" / f"{run.mesh}.obj")


def command(run: Run, work: Path, iterations: int | None = None, draft: bool = False) -> list[str]:
    """The arguments after ``python`` of ``run``'s command line, with its paths as the repository root sees them.

    Args:
        run: the run.
        work: the work directory (its folder is ``work / run.name``).
        iterations: overrides ``run.iterations``.
        draft: adds ``DRAFT_OPTIONS``.
    """
    words = ["cli.py", "stylize", _mesh_path(run, work)]
    words += [] if run.prompt is None else [run.prompt]
    words += [*run.options, "--encoder", ENCODER, "--iterations", str(iterations or run.iterations)]
    words += [*DRAFT_OPTIONS] if draft else []
    return words + ["--out", _shown(work / run.name), "--overwrite"]


def write_meshes(work: Path) -> None:
    """Write the procedural meshes the runs use to ``work/meshes/``."""
    folder = work / "meshes"
    folder.mkdir(parents=True, exist_ok=True)
    for name in sorted({run.mesh for run in RUNS if run.mesh in MESHES}):
        (folder / f"{name}.obj").write_text(MESHES[name]())


def _last_line(log: Path) -> str:
    lines = [line for line in log.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1] if lines else "(no output)"


def _stylize(words: list[str], log: Path) -> tuple[int, float]:
    """Run one command (its output to ``log``); returns its exit status and seconds."""
    # one thread a run: the demo encoder's small ops gain nothing from a second (as `make demo`)
    environment = {**os.environ, "OMP_NUM_THREADS": "1",
                   "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    start = time.monotonic()
    with open(log, "w") as out:
        status = subprocess.run([sys.executable, *words], cwd=ROOT, env=environment, stdout=out,
                                stderr=subprocess.STDOUT).returncode
    return status, time.monotonic() - start


def run_all(work: Path, iterations: int | None, draft: bool, jobs: int) -> None:
    """Make every run's folder under ``work``, the longest first; raises RuntimeError naming a failed run."""
    ordered = sorted(RUNS, key=lambda run: -(iterations or run.iterations))
    commands = {run.name: command(run, work, iterations, draft) for run in ordered}
    logs = {run.name: work / f"{run.name}.log" for run in ordered}
    print(f"{len(ordered)} stylize runs, {jobs} at a time (their logs: {work}/NAME.log)", flush=True)
    results = {}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        # each run announced as it ends: the whole gallery takes minutes
        running = {pool.submit(_stylize, commands[name], logs[name]): name for name in commands}
        for done in as_completed(running):
            status, seconds = results[running[done]] = done.result()
            print(f"{running[done]}: {'done' if status == 0 else f'failed (exit {status})'} in {seconds:.0f} s",
                  flush=True)
    failed = [name for name in commands if results[name][0] != 0]
    if failed:
        name = failed[0]
        raise RuntimeError(f"the run {name!r} failed: {_last_line(logs[name])} (its log: {logs[name]})")


def _downsized(image, size: int):
    from PIL import Image

    image = image.convert("RGB")
    image.thumbnail((size, size), Image.LANCZOS)  # never enlarges a draft's small render
    return image


def save_picture(source: Path, target: Path, size: int) -> None:
    """``source`` (a PNG, or an animated GIF) downsized to ``size`` pixels on its longest side, as ``target``."""
    from PIL import Image, ImageSequence

    with Image.open(source) as image:
        if target.suffix == ".gif":
            frames = [_downsized(frame, size) for frame in ImageSequence.Iterator(image)]
            frames[0].save(target, save_all=True, append_images=frames[1:], loop=0,
                           duration=image.info.get("duration", 100), optimize=True)
        else:
            _downsized(image, size).save(target, optimize=True)


def _quoted(word: str) -> str:
    """``word`` as a shell reads it back: in double quotes where it needs quoting, as the README writes prompts."""
    if shlex.quote(word) == word or any(c in word for c in '"$`\\!'):
        return shlex.quote(word)
    return f'"{word}"'


def _commands(work: Path, iterations: int | None, draft: bool) -> dict[str, str]:
    return {run.name: " ".join(_quoted(word) for word in ["python", *command(run, work, iterations, draft)])
            for run in RUNS}


def manifest(work: Path, iterations: int | None = None, draft: bool = False) -> list[dict]:
    """The entries of ``gallery.json``: per picture its file name, caption, command line and encoder."""
    counts = {run.name: iterations or run.iterations for run in RUNS}
    commands = _commands(work, iterations, draft)
    return [{"image": picture.image, "caption": picture.caption.format(iterations=counts[picture.run]),
             "command": commands[picture.run], "encoder": ENCODER} for picture in PICTURES]


def page(entries: list[dict], images: str, meshes: str) -> str:
    """The Markdown of the gallery page.

    Args:
        entries: the manifest's.
        images: the images folder relative to the page.
        meshes: the procedural meshes' folder as the commands name it.
    """
    lines = ["# Gallery", "",
             "Every picture here was made by `make gallery` (`tools/gallery.py`) with the built-in demo encoder "
             "(`--encoder demo`), not CLIP: it knows only a few colours and patterns (its model card, "
             "`text2mesh/encoders/demo/MODEL_CARD.md`, lists them), so these show what the tool does, not what "
             "CLIP would make.", "",
             f"The meshes under `{meshes}/` are procedural ones (`text2mesh/io/procedural.py`) that "
             "the script writes before the runs; `examples/vase.obj` is the bundled example.", ""]
    for entry in entries:
        lines += [f"![{entry['caption']}]({images}/{entry['image']})", "", entry["caption"], "",
                  "```console", entry["command"], "```", ""]
    return "\n".join(lines)


def _remove_stale(folder: Path, keep: set[str]) -> None:
    """Remove the pictures an earlier gallery.json in ``folder`` listed that this one does not."""
    try:
        earlier = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return
    for entry in earlier if isinstance(earlier, list) else []:
        name = entry.get("image") if isinstance(entry, dict) else None
        if isinstance(name, str) and name not in keep and Path(name).name == name:
            (folder / name).unlink(missing_ok=True)


def write_gallery(args) -> None:
    """Write the meshes, make the runs, then the pictures, gallery.json and the page (only once every run is made)."""
    work, images, page_path = args.work, args.out_images, args.page
    for folder in (work, images, page_path.parent):
        if folder.exists() and not folder.is_dir():
            raise RuntimeError(f"{folder} is a file, not a folder")
    if page_path.is_dir():
        raise RuntimeError(f"--page {page_path} is a folder, not a Markdown file")
    write_meshes(work)
    run_all(work, args.iterations, args.draft, args.jobs)
    entries = manifest(work, args.iterations, args.draft)
    images.mkdir(parents=True, exist_ok=True)
    _remove_stale(images, {entry["image"] for entry in entries})
    for picture in PICTURES:
        save_picture(work / picture.run / picture.source, images / picture.image, picture.size)
    (images / MANIFEST).write_text(json.dumps(entries, indent=2) + "\n")
    page_path.parent.mkdir(parents=True, exist_ok=True)
    relative = Path(os.path.relpath(images.resolve(), page_path.parent.resolve())).as_posix()
    page_path.write_text(page(entries, relative, _shown(work / "meshes")))
    for picture in PICTURES:
        print(f"{images / picture.image}: {(images / picture.image).stat().st_size / 1024:.0f} KiB")
    print(f"wrote {images / MANIFEST} and {page_path}")


def main(argv: list[str] | None = None) -> int:
    """Run the script; returns the exit status."""
    args = build_parser().parse_args(argv)
    # `python tools/gallery.py` puts tools/ first on the path, not the repository whose meshes it writes
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    start = time.monotonic()
    try:
        write_gallery(args)
    except (RuntimeError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"gallery made in {time.monotonic() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
