"""The Gradio page and the ``/stylize`` endpoint, both driving :class:`~.jobs.Job` (the CLI in a subprocess).

The page: a mesh (upload or bundled example) with what ``info`` says of it and its named parts, the
prompt and per-part prompts, the settings; while a job runs its progress line and bar, the live
preview in a 3D view and the anchor search's sheet; then the result GLB, turntable, loss plot and
downloads. A cancel button stops the user's running job as Ctrl-C does (the checkpoint kept), and
"Your runs" resumes a stopped one. The endpoint takes a mesh file and the same settings and returns
the result GLB first; both go through the same generator (:func:`_job_outputs`).
"""

from __future__ import annotations

import secrets
from pathlib import Path

import gradio as gr

from text2mesh.errors import Text2MeshError
from text2mesh.pipeline.app.jobs import Job, JobError, JobSettings, cli_defaults, make_downloads, parse_regions
from text2mesh.pipeline.app.running import Running
from text2mesh.pipeline.app.store import Store
from text2mesh.pipeline.run.folders import AppJobFolder
from text2mesh.pipeline.settings.presets import PRESETS
from text2mesh.pipeline.settings.sections import MATERIALS

__all__ = ["build_app"]

_ENCODERS = ["ViT-B-32", "demo"]
_TEXTURES = [0, 256, 512, 1024, 2048]


_OUTPUT_NAMES = ("result", "turntable", "plot", "downloads", "status", "live", "sheet", "runs")
"""What the page's job events update, in order."""


class _App:
    """The handlers of one app: its store, its running jobs and the torch threads each job gets."""

    def __init__(self, store: Store, running: Running, threads: int):
        self.store, self.running, self.threads = store, running, threads

    def owner(self, browser_id: str | None, request: gr.Request | None) -> str:
        """Whose job this is: a logged-in user's name, else the browser's own id, else the API client's session."""
        if request is not None and getattr(request, "username", None):
            return f"user:{request.username}"
        if browser_id:
            return f"browser:{browser_id}"
        return f"session:{getattr(request, 'session_hash', None) or secrets.token_hex(8)}"

    def job(self, folder: AppJobFolder, shown_name: str | None = None) -> Job:
        shown = shown_name or _read_request(folder).get("upload_name") or "the mesh"
        return Job(folder, max_faces=self.store.limits.max_faces, threads=self.threads, shown_name=shown)

    def run_choices(self, owner: str) -> list[tuple[str, str]]:
        choices = []
        for folder in self.store.jobs(owner):
            state = folder.run.read_preview_state() or {}
            settings = _read_settings(folder)
            shown = settings.get("prompt") or "; ".join(f"{n}: {p}" for n, p in settings.get("regions", []))
            choices.append((f"{folder.path.name}: {shown or '?'} ({state.get('state', 'not started')}, "
                            f"{state.get('iteration', 0)}/{state.get('iterations', '?')})", folder.path.name))
        return choices

    def outputs(self, owner: str, job: Job, updates, progress) -> tuple:
        """Run ``updates`` of ``job`` for ``owner``: yields the page's outputs (:data:`_OUTPUT_NAMES` order)."""
        self.running.add(owner, job)
        try:
            for update in updates:
                progress(update.fraction, desc=update.text)
                if not update.fresh:
                    yield (gr.skip(),) * len(_OUTPUT_NAMES)
                    continue
                done = update.stage == "done"
                files = make_downloads(job.folder) if done or _resumable(update, job) else None
                run = job.folder.run
                if files is None:
                    result = (gr.skip(),) * 4
                else:  # finished, or stopped with a checkpoint: what there is, the run's zip to resume elsewhere
                    # the view shows the final preview's GLB (trimesh's export of mesh.ply): Gradio's viewer draws
                    # nothing of the writer's mesh.glb, which is the download (and the API's first result)
                    shown = update.live if update.live is not None else run.meshes[2]
                    result = tuple(str(path) if path.is_file() else None
                                   for path in (shown, run.turntable, run.plot)) + ([str(f) for f in files],)
                yield (*result, f"**{update.text}**", str(update.live) if update.live else gr.skip(),
                       str(update.sheet) if update.sheet else gr.skip(),
                       gr.update(choices=self.run_choices(owner)) if update.stage in ("done", "stopped") else gr.skip())
        except Text2MeshError as error:
            raise gr.Error(str(error), print_exception=False) from None
        finally:
            self.running.remove(owner, job)


def _resumable(update, job: Job) -> bool:
    return update.stage == "stopped" and job.folder.run.checkpoint.is_file() and job.folder.run.meshes[2].is_file()


def _read_request(folder: AppJobFolder) -> dict:
    from text2mesh.pipeline.run.logs import read_json_object

    return read_json_object(folder.request) or {}


def _read_settings(folder: AppJobFolder) -> dict:
    settings = _read_request(folder).get("settings")
    return settings if isinstance(settings, dict) else {}


def _regions_of(table) -> tuple[tuple[str, str], ...]:
    """The rows of the per-part table that have a prompt, as ``(part, prompt)``."""
    rows = table.values.tolist() if hasattr(table, "values") else (table or [])
    return tuple((str(row[0]).strip(), str(row[1]).strip()) for row in rows
                 if len(row) >= 2 and row[0] and row[1] and str(row[1]).strip())


def build_app(store: Store, running: Running, *, threads: int, concurrency: int) -> gr.Blocks:
    """The Blocks of the app (not launched).

    Args:
        store: the data directory.
        running: the registry of running jobs (cancel, cleanup, shutdown).
        threads: torch threads of each job.
        concurrency: jobs run at once; more wait in the queue.
    """
    app, defaults, examples = _App(store, running, threads), cli_defaults(), store.examples()
    runs = {"concurrency_limit": concurrency, "concurrency_id": "runs"}
    with gr.Blocks(title="text2mesh", analytics_enabled=False) as demo:
        browser_id = gr.BrowserState("", storage_key="text2mesh-user")
        staged, staged_name = gr.State(""), gr.State("")
        gr.Markdown("# text2mesh\nStylize a mesh from a text prompt. Upload a mesh or pick an example, write a "
                    "prompt, press Stylize.")
        with gr.Row():
            with gr.Column(scale=1):
                upload = gr.File(label="Mesh file", type="filepath", elem_id="mesh-upload")
                example = gr.Dropdown([None, *examples], value=None, label="...or a bundled example",
                                      elem_id="example")
                info = gr.Textbox(label="What `info` says of it", lines=8, max_lines=16, interactive=False)
                prompt = gr.Textbox(label="Prompt", placeholder="a vase made of wicker", elem_id="prompt")
                regions = gr.Dataframe(headers=["part", "prompt"], value=[], label="Per-part prompts (optional)",
                                       column_count=2, interactive=True, type="array")
                with gr.Row():
                    preset = gr.Dropdown([None, *PRESETS], value=None, label="Preset")
                    encoder = gr.Dropdown(_ENCODERS, value=defaults["encoder"], allow_custom_value=True,
                                          label="Encoder", elem_id="encoder")
                with gr.Row():
                    iterations = gr.Number(defaults["iterations"], precision=0, minimum=1, label="Iterations",
                                           elem_id="iterations")
                    seed = gr.Number(defaults["seed"], precision=0, minimum=0, label="Seed")
                with gr.Row():
                    texture = gr.Dropdown(_TEXTURES, value=defaults["texture"], label="Texture size (0: none)",
                                          allow_custom_value=True)
                    material = gr.Radio(list(MATERIALS), value=defaults["material"], label="Material")
                with gr.Row():
                    go = gr.Button("Stylize", variant="primary", elem_id="stylize")
                    stop = gr.Button("Cancel", variant="stop", elem_id="cancel")
            with gr.Column(scale=2):
                status = gr.Markdown("", elem_id="status")
                with gr.Row():
                    live = gr.Model3D(label="Live preview", elem_id="live", height=360)
                    sheet = gr.Image(label="Anchor search: every candidate view", type="filepath", height=360)
                result = gr.Model3D(label="Result", elem_id="result", height=360)
                with gr.Row():
                    turntable = gr.Image(label="Turntable", type="filepath")
                    plot = gr.Image(label="Loss", type="filepath")
                downloads = gr.File(label="Downloads", file_count="multiple")
                with gr.Row():
                    mine = gr.Dropdown([], label="Your runs", elem_id="runs", scale=3)
                    refresh = gr.Button("Refresh", scale=1)
                    resume = gr.Button("Resume", scale=1)
        outputs = [result, turntable, plot, downloads, status, live, sheet, mine]

        def start(browser, request: gr.Request):
            browser = browser or secrets.token_hex(16)  # a browser's first visit: its own random id, kept there
            return browser, gr.update(choices=app.run_choices(app.owner(browser, request)))

        demo.load(start, [browser_id], [browser_id, mine], api_visibility="private")

        def take(path, browser, request: gr.Request):
            if not path:
                return "", "", "", []
            try:
                owner = app.owner(browser, request)
                copy = store.stage(owner, path, Path(path).name)
                text, parts = store.mesh_info(copy, Path(path).name)
            except Text2MeshError as error:
                raise gr.Error(str(error), print_exception=False) from None
            return str(copy), Path(path).name, text, [[part, ""] for part in parts]

        upload.upload(take, [upload, browser_id], [staged, staged_name, info, regions], api_visibility="private")
        def take_example(name, browser, request: gr.Request):
            return take(str(examples[name]) if name else None, browser, request)

        example.change(take_example, [example, browser_id], [staged, staged_name, info, regions],
                       api_visibility="private")

        def stylize_from_page(staged_path, prompt_, table, request: gr.Request, progress=gr.Progress(), *, preset_,
                              iterations_, encoder_, seed_, texture_, material_, browser, shown):
            owner = app.owner(browser, request)
            try:
                source = store.staged(staged_path) if staged_path else None
                if source is None:
                    raise JobError("upload a mesh or pick an example first")
                settings = JobSettings(prompt=prompt_ or "", iterations=int(iterations_), encoder=encoder_,
                                       regions=_regions_of(table), preset=preset_ or None, seed=int(seed_),
                                       texture=int(texture_), material=material_)
                folder = store.new_job(owner)
                store.take_upload(source, source.name, folder)
            except (Text2MeshError, ValueError, TypeError) as error:
                raise gr.Error(str(error), print_exception=False) from None
            job = app.job(folder, shown)
            yield from app.outputs(owner, job, job.run(settings), progress)

        # the bar on the progress line only: over the 3D views it would hide the live preview for the whole run
        progress_on = {"show_progress": "full", "show_progress_on": [status]}
        go.click(stylize_from_page, [staged, prompt, regions], outputs, api_visibility="private", **progress_on,
                 inputs_kwargs={"preset_": preset, "iterations_": iterations, "encoder_": encoder, "seed_": seed,
                                "texture_": texture, "material_": material, "browser": browser_id,
                                "shown": staged_name}, **runs)

        def cancel_from_page(browser, request: gr.Request):
            stopped = running.cancel(app.owner(browser, request))
            return "**cancelling: the run saves its checkpoint**" if stopped else "**no run of yours is running**"

        stop.click(cancel_from_page, [browser_id], [status], api_visibility="private", queue=False)

        def resume_run(job_id, browser, request: gr.Request, progress=gr.Progress()):
            owner = app.owner(browser, request)
            try:
                folder = store.job(owner, job_id)
            except Text2MeshError as error:
                raise gr.Error(str(error), print_exception=False) from None
            job = app.job(folder)
            yield from app.outputs(owner, job, job.resume(), progress)

        resume.click(resume_run, [mine, browser_id], outputs, api_visibility="private", **progress_on, **runs)
        def list_runs(browser, request: gr.Request):
            return gr.update(choices=app.run_choices(app.owner(browser, request)))

        refresh.click(list_runs, [browser_id], [mine], api_visibility="private")
        _api_endpoint(app, defaults, runs)
    return demo


def _api_endpoint(app: _App, defaults: dict, runs: dict) -> None:
    """``/stylize``: hidden components give the endpoint its parameters and return values (the GLB first)."""
    with gr.Column(visible=False):
        inputs = [gr.File(label="mesh", type="filepath"), gr.Textbox(label="prompt"),
                  gr.Number(defaults["iterations"], label="iterations", precision=0),
                  gr.Textbox(defaults["encoder"], label="encoder")]
        optional = {"regions": gr.Textbox("", label="regions"), "preset": gr.Textbox("", label="preset"),
                    "seed": gr.Number(defaults["seed"], label="seed", precision=0),
                    "texture": gr.Number(defaults["texture"], label="texture", precision=0),
                    "material": gr.Textbox(defaults["material"], label="material"),
                    "anchor": gr.Textbox("", label="anchor"),
                    "turntable_frames": gr.Number(defaults["turntable_frames"], label="turntable_frames", precision=0)}
        outputs = [gr.File(label="glb"), gr.File(label="textured_obj_zip"), gr.File(label="run_zip"),
                   gr.File(label="turntable"), gr.File(label="loss_plot"), gr.Textbox(label="message")]
        trigger = gr.Button()

    def stylize(mesh: str, prompt: str, iterations: int, encoder: str, request: gr.Request, *, regions: str, preset: str,
                seed: int, texture: int, material: str, anchor: str, turntable_frames: int):
        """Stylize ``mesh`` toward ``prompt``: returns the GLB, the textured OBJ zip, the run zip, the turntable,
        the loss plot and a message. ``regions``: ``NAME=PROMPT; ...``; ``anchor``: ``AZIM ELEV``."""
        owner = app.owner(None, request)
        try:
            angles = tuple(float(value) for value in anchor.split()) if anchor and anchor.strip() else None
            if angles is not None and len(angles) != 2:
                raise JobError(f"anchor: give 'AZIM ELEV' in degrees, got {anchor!r}")
            settings = JobSettings(prompt=prompt or "", iterations=int(iterations), encoder=encoder,
                                   regions=parse_regions(regions), preset=preset or None, seed=int(seed),
                                   texture=int(texture), material=material, anchor=angles,
                                   turntable_frames=int(turntable_frames))
            if not mesh:
                raise JobError("no mesh file was uploaded")
            folder = app.store.new_job(owner)
            app.store.take_upload(mesh, Path(mesh).name, folder)
        except (Text2MeshError, ValueError, TypeError) as error:
            raise gr.Error(str(error), print_exception=False) from None
        job = app.job(folder, Path(mesh).name)
        for values in app.outputs(owner, job, job.run(settings), lambda *args, **kwargs: None):
            glb, turntable, plot, files, text = values[:5]
            if not isinstance(text, str):  # a heartbeat: nothing new, but a yield (where a cancel can close the run)
                yield (gr.skip(),) * 6
                continue
            if isinstance(files, list):
                zips = {Path(file).name: file for file in files}
                yield (glb, zips.get(folder.textured_zip.name), zips.get(folder.run_zip.name), turntable, plot,
                       text.strip("*"))
            else:
                yield (None, None, None, None, None, text.strip("*"))

    trigger.click(stylize, inputs, outputs, api_name="stylize", inputs_kwargs=optional, **runs)

    def cancel(request: gr.Request) -> str:
        """Cancel this client's running /stylize calls as the page's button does: each run keeps its checkpoint."""
        stopped = app.running.cancel(app.owner(None, request))
        return f"cancelled {stopped} run(s); each keeps its checkpoint" if stopped else "no run of yours is running"

    stopper = gr.Button(visible=False)
    stopper.click(cancel, [], [gr.Textbox(visible=False)], api_name="cancel", queue=False)
