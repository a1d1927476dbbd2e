"""The package's shape: layers io <- encoders <- pipeline <- cli, ranked concepts inside the pipeline, and no
import cycles between files."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "text2mesh"
LAYERS = {"io": 0, "encoders": 1, "pipeline": 2}
"""A layer imports only from layers below it (and the package's shared modules: errors, devices, cli_flags,
config_fields, config_dicts)."""


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for path in PACKAGE.rglob("*.py")}


def _imports(path: Path, known: dict[str, Path]) -> set[str]:
    """The package modules ``path`` imports anywhere in the file (a deferred import is an edge too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            # "from a.b import c" imports a.b, and a.b.c when c is a module
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        found.update(name for name in names if name in known)
    return found


def _graph() -> dict[str, set[str]]:
    known = _modules()
    return {name: _imports(path, known) - {name} for name, path in known.items()}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def test_no_layer_imports_from_a_layer_above_it():
    upward = [(source, target) for source, targets in _graph().items() for target in targets
              if _layer(source) is not None and _layer(target) is not None and _layer(target) > _layer(source)]
    assert upward == []


PIPELINE_LAYERS = {
    "settings": 0, "progress": 0, "signals": 0,  # settings and the console
    "render": 1,  # cameras, views, the rasterizers, shading, ray casting, previews
    "field": 2, "anchor": 2,  # the style field; the anchor search (renders through render/)
    "run": 3,  # the run folder as objects: every file's path, record, checkpoint, logs, preview
    "train": 4,  # the scene, augmentations, targets, losses, one step
    "outputs": 5,  # what a finished run makes: score, renders, turntable, meshes, textured copy
    "stylize": 6,  # the loop
    "apply": 7, "bake": 7, "evaluate": 7, "morph": 7, "report": 7, "viewer": 7, "batch": 7, "app": 7,  # the other commands
}
"""Inside the pipeline, a concept imports only from concepts of its rank or below."""


def _concept(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "pipeline" else None


def test_every_pipeline_module_belongs_to_a_concept_of_known_rank():
    unplaced = sorted({_concept(m) for m in _modules() if _concept(m) is not None} - set(PIPELINE_LAYERS))
    assert unplaced == []


def test_no_pipeline_concept_imports_one_above_it():
    upward = [(source, target) for source, targets in _graph().items() for target in targets
              if _concept(source) in PIPELINE_LAYERS and _concept(target) in PIPELINE_LAYERS
              and PIPELINE_LAYERS[_concept(target)] > PIPELINE_LAYERS[_concept(source)]]
    assert upward == []


def test_no_import_cycles_between_files():
    graph = _graph()
    # a package's __init__ re-exporting its modules is not a cycle with them: drop the edges from
    # a submodule to its own package's __init__, which Python resolves by the time it runs
    for source in graph:
        graph[source] = {t for t in graph[source] if not source.startswith(t + ".")}
    state, cycles = {}, []

    def visit(node, trail):
        state[node] = "open"
        for target in sorted(graph[node]):
            if state.get(target) == "open":
                cycles.append(trail[trail.index(target):] + [target])
            elif target not in state:
                visit(target, trail + [target])
        state[node] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == []


LOWER_MODULES = ["text2mesh.io", "text2mesh.encoders", "text2mesh.encoders.clip", "text2mesh.encoders.onnx_scorer",
                 "text2mesh.encoders.demo"]


def test_lower_layers_load_without_the_pipeline():
    # one process imports them in turn and reports what of the pipeline each brought in
    code = ("import importlib, sys, text2mesh.encoders as e\n"
            f"for name in {LOWER_MODULES!r}:\n"
            "    importlib.import_module(name); e.load_encoder; e.onnx_scorer_for\n"
            "    print(name, sorted(m for m in sys.modules if m.startswith('text2mesh.pipeline')))\n")
    shown = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.splitlines() == [f"{name} []" for name in LOWER_MODULES]


def test_the_training_tooling_is_not_part_of_the_runtime_package():
    assert not (PACKAGE / "encoders" / "demo" / "train.py").exists()
    assert (ROOT / "tools" / "demo_encoder" / "train.py").is_file()


def test_the_design_page_layout_names_every_module():
    design = (ROOT / "docs" / "design.md").read_text()
    layout = design.split("## Layout", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"[\w.]+\.py", layout))
    missing = [str(path.relative_to(ROOT)) for path in sorted(PACKAGE.rglob("*.py"))
               if path.name != "__init__.py" and not path.name.startswith("_") and path.name not in named]
    assert missing == []


FOLDERS_MODULE = PACKAGE / "pipeline" / "run" / "folders.py"
_FOLDER_FILE_NAME = re.compile(r"(mesh|field|render|turntable|log|loss|config|preview|metrics|job|apply|summary|batch"
                               r"|report|morph|texture|normal|displacement|mesh_textured|render_textured|morph_sheet"
                               r"|metallic_roughness|roughness|metallic)"
                               r"(_\d+)?\.(ply|obj|glb|pt|png|gif|jsonl|json|csv|log|html|mtl)")
_NOT_FOLDER_FILES = {("text2mesh/pipeline/viewer/web.py", "texture.png")}
"""Names that are no folder's file: the web viewer's address of the texture it serves."""


def test_only_the_folders_module_names_the_files_of_a_folder():
    """Every module asks a folder object (run/folders.py) for a path; none joins a folder's file name itself."""
    found = []
    for path in sorted([*(PACKAGE / "pipeline").rglob("*.py"), ROOT / "cli.py"]):
        if path == FOLDERS_MODULE:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                name = node.value.lstrip("/")  # a name alone, or joined in an f-string
                if _FOLDER_FILE_NAME.fullmatch(name) and (str(path.relative_to(ROOT)), name) not in _NOT_FOLDER_FILES:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.value!r}")
    assert found == []
    assert _FOLDER_FILE_NAME.fullmatch("mesh_textured.obj") and _FOLDER_FILE_NAME.fullmatch("morph_003.glb")


def _sources() -> list[Path]:
    return [*sorted(PACKAGE.rglob("*.py")), ROOT / "cli.py"]


MAX_LINES = 500
MAX_POSITIONAL = 7


def test_no_file_is_longer_than_the_limit():
    long = {str(path.relative_to(ROOT)): n for path in _sources() if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_no_function_takes_more_positional_parameters_than_the_limit():
    """Beyond the limit, the trailing parameters are keyword-only (or one typed object); self and cls do not count."""
    found = {}
    for path in _sources():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                names = [a.arg for a in (*node.args.posonlyargs, *node.args.args)]
                if names and names[0] in ("self", "cls"):
                    names = names[1:]
                if len(names) > MAX_POSITIONAL:
                    found[f"{path.relative_to(ROOT)}::{getattr(node, 'name', 'lambda')}"] = len(names)
    assert found == {}


ADDON = PACKAGE / "apps" / "blender_addon"
"""The Blender add-on's sources: files of the package that run only inside Blender (they import bpy) and import
nothing of text2mesh (Blender's Python has no torch). So it names the run folder's files itself, by the
names the CLI writes: the folder-names test above scans the pipeline and cli.py only, and
tests/apps/test_blender_addon_runner.py checks that the add-on's names are the folders module's."""


def test_nothing_of_the_package_imports_the_blender_addon():
    importers = sorted(source for source, targets in _graph().items()
                       if any(t.startswith("text2mesh.apps.blender_addon") for t in targets)
                       and not source.startswith("text2mesh.apps.blender_addon"))
    assert importers == []
    bpy_users = sorted(str(path.relative_to(ROOT)) for path in _sources() if "import bpy" in path.read_text()
                       and ADDON not in path.parents)
    assert bpy_users == []


def test_a_new_file_in_any_folder_of_the_source_would_be_committed():
    # an ignore pattern such as "outputs/" also matches text2mesh/pipeline/outputs/: the files already
    # tracked there stay, but a new module or test beside them never reaches a clone
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: there is no .gitignore to read")
    folders = [ROOT, *(path for top in ("text2mesh", "tests", "tools", "docs", "bench", "scripts", "examples")
                       for path in [ROOT / top, *(ROOT / top).rglob("*")]
                       if path.is_dir() and "__pycache__" not in path.parts and "_build" not in path.parts)]
    candidates = "\n".join(str((folder / "a_new_file.py").relative_to(ROOT)) for folder in folders)
    done = subprocess.run(["git", "check-ignore", "--no-index", "--stdin"], input=candidates, cwd=ROOT,
                          capture_output=True, text=True)
    assert done.returncode in (0, 1), done.stderr
    assert done.stdout.split() == [], f"new files here would be ignored by .gitignore: {done.stdout.split()}"
