"""Cost of one stylize iteration against its floor, the encoder's forward + backward.

    python bench/iteration.py [--faces 30000] [--iterations 5] [--encoders ViT-B-32 demo] [--device auto]
                              [--threads N] [--draws FULL LOCAL DISPL] [--precision auto fp32 bf16 fp16]
                              [--profile N] [--material diffuse pbr] [--field nsf xmesh]

Prints one JSON object per encoder, precision, material and field:
    encoder, precision (as resolved on the device), material, field, faces, vertices, views, draws, images, image_size,
    device, threads,
    iteration_s         median wall time of a whole iteration (field, render, augment, encoder,
                        backward, Adam step) with the default recipe (5 views; 1 full, 4 local and
                        4 displacement draws: 45 encoder images), or the --draws given
    encoder_fwd_bwd_s   median time of the encoder alone, forward + backward to its input, on a
                        batch of the same shape (draws x views)
    ratio               iteration_s / encoder_fwd_bwd_s (target: <= 1.15 for ViT-B-32, 30k faces)
    overhead_s          iteration_s - encoder_fwd_bwd_s: what the loop adds to the encoder
    iterations_per_s    1 / iteration_s; projected_1500_iterations_min: a default-length run
    breakdown           median seconds of field, render, augment, encoder, backward, step
    outside_encoder     what the loop adds, each part timed alone, forward + backward, median seconds:
                        field_s (the style field on every vertex), renders_s (the coloured and the gray
                        render of the views), augment_s (every draw of the three terms)
    profile             the N operators of one profiled iteration (torch profiler, CPU) with the most
                        time of their own: op, self_s, calls (--profile 0: none)
``--material pbr`` times the same iteration with the style field's material, the coloured renders
shaded by the BRDF under a turned rig (the gray ones keep the diffuse light). ``--field xmesh`` times
X-Mesh's text-gated field (LayerNorms, the gates' generated layers, free offsets) in place of the
reference's, conditioned on the prompt's embedding.
ViT-B-32 uses random weights (pretrained=None): the cost does not depend on the weights.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from text2mesh.devices import resolve_device  # noqa: E402
from text2mesh.encoders import load_encoder  # noqa: E402
from text2mesh.encoders.precision import PRECISIONS  # noqa: E402
from text2mesh.errors import Text2MeshError  # noqa: E402
from text2mesh.io import mesh_from_arrays  # noqa: E402
from text2mesh.io.procedural import vase  # noqa: E402
from text2mesh.io.statistics import outward_closed  # noqa: E402
from text2mesh.pipeline.field.build import build_field  # noqa: E402
from text2mesh.pipeline.render.cameras import look_at_cameras  # noqa: E402
from text2mesh.pipeline.render.lights import studio_rig, turned_rig  # noqa: E402
from text2mesh.pipeline.render.shading import render  # noqa: E402
from text2mesh.pipeline.render.views import sample_views  # noqa: E402
from text2mesh.pipeline.settings.stylize import (  # noqa: E402
    MATERIALS,
    ARCHITECTURES,
    AugmentConfig,
    EncoderConfig,
    FieldConfig,
    StylizeConfig,
    ViewConfig,
)
from text2mesh.pipeline.settings.stylize import view_spread  # noqa: E402
from text2mesh.pipeline.train.augment import augment_views  # noqa: E402
from text2mesh.pipeline.train.prepare import Scene  # noqa: E402
from text2mesh.pipeline.train.step import field_output, iteration_step, styled_mesh  # noqa: E402
from text2mesh.pipeline.train.stopwatch import Stopwatch  # noqa: E402


def bench_mesh(faces: int):
    """A vase of revolution with about ``faces`` triangles (2 per grid cell plus the caps)."""
    segments = max(8, round((faces / 2) ** 0.5))
    rows = max(3, round((faces - 2 * segments) / (2 * segments)) + 1)
    return mesh_from_arrays(*vase(rows=rows, segments=segments), frame="sphere")  # the stylize frame


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _median_seconds(work, device: torch.device, repeats: int = 3) -> float:
    """Median wall time of ``work()`` over ``repeats`` calls after one warm-up."""
    times = []
    for _ in range(repeats + 1):
        _sync(device)
        start = time.perf_counter()
        work()
        _sync(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:])


def outside_encoder(model, scene: Scene, config: StylizeConfig, draws: tuple[int, int, int],
                    device: torch.device) -> dict:
    """Forward + backward seconds of each part the loop adds to the encoder, each timed alone."""
    generator = torch.Generator().manual_seed(1)
    steps = config.optimizer.iterations

    def field() -> None:
        model.zero_grad(set_to_none=True)
        style, displaced = styled_mesh(field_output(model, scene, steps), scene)
        appearance = (style.colors, style.roughness, style.metallic)
        (displaced.sum() + sum(values.sum() for values in appearance if values is not None)).backward()

    with torch.no_grad():
        style, displaced = styled_mesh(field_output(model, scene, steps), scene)
    style = style.apply(lambda values: values.detach().requires_grad_())
    vertices = displaced.detach().requires_grad_()

    def renders() -> None:
        # the coloured render (with its material, if any) and the gray one, each from its own views
        for shaded, material in ((style.colors, style.material), (None, None)):
            views = sample_views(scene.anchor, config.views.n_views, view_spread(config.views), generator)
            cameras = look_at_cameras(views.azimuth, views.elevation, config.views.camera_distance, device=device)
            lights = None if material is None else turned_rig(studio_rig(), generator)
            render(vertices, scene.faces, cameras, scene.render_size, shaded, config.views.background,
                   cull_backfaces=scene.cull_backfaces, material=material, lights=lights).image.sum().backward()

    images = torch.rand(config.views.n_views, 3, scene.render_size, scene.render_size, device=device,
                        requires_grad=True)
    aug = config.augmentation

    def augment() -> None:
        for crop, count in ((1.0, draws[0]), (aug.crop_scale, draws[1]), (aug.displ_crop_scale, draws[2])):
            for _ in range(count):
                augment_views(images, generator, crop)[0].sum().backward()

    return {name: round(_median_seconds(work, device), 4)
            for name, work in (("field_s", field), ("renders_s", renders), ("augment_s", augment))}


def profile_top(iteration, count: int) -> list[dict]:
    """The ``count`` operators of one ``iteration()`` with the most CPU time of their own."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as profiled:
        iteration()
    ops = sorted(profiled.key_averages(), key=lambda op: op.self_cpu_time_total, reverse=True)[:count]
    return [{"op": op.key, "self_s": round(op.self_cpu_time_total / 1e6, 4), "calls": op.count} for op in ops]


def bench_encoder(name: str, mesh, iterations: int, device: torch.device, draws: tuple[int, int, int],
                  precision: str = "fp32", profile: int = 0, material: str = "diffuse", *, field: str = "nsf") -> dict:
    encoder = load_encoder(name, None, device=device, precision=precision)
    augmentation = AugmentConfig(n_augs=draws[0], local_augs=draws[1], displ_augs=draws[2])
    config = StylizeConfig(mesh="bench", prompt="a vase made of wicker", views=ViewConfig(anchor=(90.0, 15.0)),
                           augmentation=augmentation, clip=EncoderConfig(precision=encoder.precision),
                           network=FieldConfig(material=material, architecture=field,
                                               displacement="free" if field == "xmesh" else "normal"))
    scene = Scene(
        mesh=mesh,
        vertices=torch.as_tensor(mesh.vertices, device=device),
        normals=torch.as_tensor(mesh.normals, device=device),
        faces=torch.as_tensor(mesh.faces, device=device),
        encoder=encoder,
        targets=encoder.encode_text([config.prompt]),
        anchor=config.views.anchor,
        render_size=encoder.image_size,
        cull_backfaces=outward_closed(mesh.vertices, mesh.faces),  # as the stylize loop decides it
    )
    model = build_field(config.network, scene.vertices.cpu(), seed=0, iterations=config.optimizer.iterations,
                        conditioning=scene.targets.cpu() if field == "xmesh" else None).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.optimizer.lr)
    generator = torch.Generator().manual_seed(0)

    batch = sum(draws) * config.views.n_views

    def timed_iteration() -> tuple[float, dict]:
        watch = Stopwatch(device)
        _sync(device)
        start = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        iteration_step(model, scene, config, generator, watch, step=config.optimizer.iterations)
        with watch("step"):
            optimizer.step()
        _sync(device)
        return time.perf_counter() - start, watch.seconds

    def timed_floor() -> float:
        images = torch.rand(batch, 3, encoder.image_size, encoder.image_size, device=device, requires_grad=True)
        _sync(device)
        start = time.perf_counter()
        encoder.encode_image(images).sum().backward()
        _sync(device)
        return time.perf_counter() - start

    # Iterations and floors alternate, after two warm-ups of each (allocators, caches, thread
    # pools), so that both see the same machine state: on a shared CPU the speed drifts.
    totals, sections, floor = [], [], []
    for index in range(iterations + 2):
        seconds, parts = timed_iteration()
        floor_seconds = timed_floor()
        if index >= 2:
            totals.append(seconds)
            sections.append(parts)
            floor.append(floor_seconds)

    iteration_s, floor_s = statistics.median(totals), statistics.median(floor)
    return {
        "encoder": name,
        "precision": encoder.precision,
        "material": material,
        "field": field,
        "parameters": sum(p.numel() for p in model.parameters()),
        "faces": int(len(mesh.faces)),
        "vertices": int(len(mesh.vertices)),
        "views": config.views.n_views,
        "draws": {"full": draws[0], "local": draws[1], "displ": draws[2]},
        "images": batch,
        "image_size": encoder.image_size,
        "device": str(device),
        "threads": torch.get_num_threads(),
        "iterations": iterations,
        "iteration_s": round(iteration_s, 4),
        "encoder_fwd_bwd_s": round(floor_s, 4),
        "ratio": round(iteration_s / floor_s, 4),
        "overhead_s": round(iteration_s - floor_s, 4),
        "iterations_per_s": round(1 / iteration_s, 3),
        "projected_1500_iterations_min": round(1500 * iteration_s / 60, 1),
        "breakdown": {key: round(statistics.median(s[key] for s in sections), 4)
                      for key in ("field", "render", "augment", "encoder", "backward", "step")},
        "outside_encoder": outside_encoder(model, scene, config, draws, device),
        "profile": profile_top(timed_iteration, profile) if profile else [],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=30_000, help="triangles of the benchmark mesh")
    parser.add_argument("--iterations", type=int, default=5, help="timed iterations (after two warm-ups)")
    parser.add_argument("--encoders", nargs="+", default=["ViT-B-32", "demo"], help="encoders to time")
    parser.add_argument("--device", default="auto", help="auto, cpu or cuda")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (default: torch's choice; on a busy machine 1 can be faster)")
    parser.add_argument("--draws", type=int, nargs=3, default=(1, 4, 4), metavar=("FULL", "LOCAL", "DISPL"),
                        help="augmentation draws per term (default: the reference recipe's 1 4 4)")
    parser.add_argument("--precision", nargs="+", default=["fp32"], choices=PRECISIONS,
                        help="the encoder's arithmetic, each timed in turn (default: fp32)")
    parser.add_argument("--profile", type=int, default=12, metavar="N",
                        help="report the N operators of one profiled iteration with the most time of their own (0: none)")
    parser.add_argument("--material", nargs="+", default=["diffuse"], choices=MATERIALS,
                        help="the style field's material, each timed in turn (default: diffuse, the reference's)")
    parser.add_argument("--field", nargs="+", default=["nsf"], choices=ARCHITECTURES,
                        help="the style field's network, each timed in turn (default: nsf, the reference's)")
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    mesh = bench_mesh(args.faces)
    for name in args.encoders:
        for precision in args.precision:
            for material in args.material:
                for field in args.field:
                    try:
                        result = bench_encoder(name, mesh, args.iterations, device, tuple(args.draws), precision,
                                               args.profile, material, field=field)
                    except Text2MeshError as error:
                        result = {"encoder": name, "precision": precision, "material": material, "field": field,
                                  "faces": int(len(mesh.faces)), "error": str(error)}
                    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
