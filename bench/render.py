"""Renderer benchmark: the full training render (colour and gray shading of B views) by the torch
rasterizer, forward and forward+backward, against Open3D ray casting of the same views; prints one
JSON object per line.

    python bench/render.py [--max-faces N] [--views 5] [--size 224] [--repeats 5] [--threads T]
                           [--device cpu|cuda] [--material diffuse|pbr] [--mesh FILE ...]

One line per procedural sphere of about 1k, 10k, 50k, 200k and 1M faces (up to ``--max-faces``),
then one line per ``--mesh`` file, each with the agreement of the two renderers (face ids on the
foreground, depth relative to the camera distance), and ``split_ms``, the forward + backward
split into visibility (the z-buffer), interpolation (the rest of rasterizing), shading and the
backward. Back faces are culled where the stylize loop culls them (closed meshes wound
outwards: ``cull_backfaces``). Times are medians over ``--repeats`` in
milliseconds of wall clock (``forward_backward_cpu_ms``: process CPU time of one iteration, less
sensitive to a busy machine). ``--material pbr`` shades both passes physically (per-vertex
roughness and metallic leaves that receive gradients, a light rig turned per iteration, as
``--material pbr`` training renders) instead of with the diffuse spherical-harmonic light. Each size runs in its own process so that ``peak_mib`` (the highest
resident memory above the level before the first render, sampled every millisecond) belongs to
that size alone.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

SIZES = (1_000, 10_000, 50_000, 200_000, 1_000_000)


def _resident_mib() -> float:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class _PeakMemory:
    """Samples resident memory in a thread; ``peak`` is the highest level above the starting one."""

    def __enter__(self):
        self.start, self.peak, self._stop = _resident_mib(), 0.0, threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.wait(0.001):
            self.peak = max(self.peak, _resident_mib() - self.start)

    def __exit__(self, *error):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _resident_mib() - self.start)


def _timed(function, repeats: int, sync=lambda: None) -> list[float]:
    times = []
    for _ in range(repeats):
        sync()
        start = time.perf_counter()
        function()
        sync()
        times.append((time.perf_counter() - start) * 1000)
    return times


def _sphere(faces: int):
    from text2mesh.io.procedural import uv_sphere

    rings = max(3, round(0.5 + math.sqrt(faces / 4 + 0.25)))  # a uv sphere has 4 r (r - 1) faces
    vertices, triangles = uv_sphere(rings=rings, segments=2 * rings)
    return vertices * 2, triangles  # radius 1: the stylize frame, where a mesh fills the view


def _agreement(ours, oracle, distance: float) -> dict:
    foreground = (ours.face_ids >= 0) | (oracle.face_ids >= 0)
    same = ours.face_ids == oracle.face_ids
    both = same & (ours.face_ids >= 0)
    depth_error = (ours.depth - oracle.depth)[both].abs().max().item() if both.any() else 0.0
    return {"face_id_agreement": round(same[foreground].float().mean().item(), 6),
            "depth_error_rel": float(f"{depth_error / distance:.3g}"),
            "foreground_fraction": round(foreground.float().mean().item(), 4)}


def measure(vertices, faces, views: int, size: int, repeats: int, device: str = "cpu",
            material: str = "diffuse") -> dict:
    """Time the torch render (colour + gray shading, diffuse or PBR) and Open3D's for one mesh."""
    import numpy as np
    import torch

    from text2mesh.io.statistics import outward_closed
    from text2mesh.pipeline.render import rasterizer
    from text2mesh.pipeline.render.cameras import look_at_cameras
    from text2mesh.pipeline.render.rasterizer import rasterize
    from text2mesh.pipeline.render.raycast import raycast_render
    from text2mesh.pipeline.render.lights import studio_rig, turned_rig
    from text2mesh.pipeline.render.shading import Material, shade

    cameras = look_at_cameras(torch.arange(views) * (2 * math.pi / views), torch.full((views,), 0.4), device=device)
    vertex_tensor, face_tensor = torch.tensor(vertices, device=device), torch.tensor(faces, device=device)
    colors = torch.tensor(np.random.default_rng(0).uniform(0.2, 0.8, (len(vertices), 3)), dtype=torch.float32,
                          device=device)
    displacement = torch.zeros(len(vertices), 1, requires_grad=True, device=device)
    color_leaf = colors.clone().requires_grad_()
    normals = torch.nn.functional.normalize(vertex_tensor, dim=1)
    cull = outward_closed(vertices, faces)  # as the stylize loop decides it
    pbr = material == "pbr"
    roughness = torch.full((len(vertices),), 0.6, device=device, requires_grad=True)
    metallic = torch.full((len(vertices),), 0.2, device=device, requires_grad=True)
    rig, generator = studio_rig().to(device), torch.Generator().manual_seed(0)

    def forward():
        displaced = vertex_tensor + displacement * normals
        fragments = rasterize(displaced, face_tensor, cameras, size, cull)
        options = {"material": Material(roughness, metallic), "lights": turned_rig(rig, generator)} if pbr else {}
        coloured = shade(fragments, displaced, face_tensor, cameras, color_leaf, **options)
        gray = shade(fragments, displaced, face_tensor, cameras, None, **options)
        return coloured, gray

    def forward_backward():
        coloured, gray = forward()
        (coloured.image.mean() + gray.image.mean()).backward()

    def open3d():
        return raycast_render(vertices, faces, cameras.to("cpu"), size)

    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)

    with _PeakMemory() as memory:  # from the first call: later ones reuse the allocator's memory
        forward_backward()
    backward_times = _timed(forward_backward, repeats, sync)
    cpu_start = time.process_time()
    forward_backward()
    cpu_ms = (time.process_time() - cpu_start) * 1000
    forward_times = _timed(forward, repeats, sync)

    def visibility():
        with torch.no_grad():
            view = cameras.world_to_view_points(vertex_tensor)
            rasterizer._zbuffer(view, face_tensor, torch.tan(cameras.fov.float() / 2), size, cull)

    visibility_ms = float(np.median(_timed(visibility, repeats, sync)))
    rasterize_ms = float(np.median(_timed(lambda: rasterize(vertex_tensor + displacement * normals, face_tensor,
                                                            cameras, size, cull), repeats, sync)))
    open3d_times = _timed(open3d, max(1, repeats // 2))
    with torch.no_grad():
        ours = forward()[1]
        ours = type(ours)(*(tensor.cpu() for tensor in (ours.image, ours.mask, ours.face_ids, ours.depth)))
    return {
        "faces": len(faces), "views": views, "size": size, "device": device, "material": material,
        "forward_ms": round(float(np.median(forward_times)), 1),
        "forward_backward_ms": round(float(np.median(backward_times)), 1),
        "open3d_ms": round(float(np.median(open3d_times)), 1),
        "split_ms": {"visibility": round(visibility_ms, 1), "interpolation": round(rasterize_ms - visibility_ms, 1),
                     "shading": round(float(np.median(forward_times)) - rasterize_ms, 1),
                     "backward": round(float(np.median(backward_times) - np.median(forward_times)), 1)},
        "peak_mib": round(memory.peak, 1),
        **({"cuda_peak_mib": round(torch.cuda.max_memory_allocated() / 2**20, 1)} if device == "cuda" else {}),
        "forward_backward_ms_min": round(min(backward_times), 1),
        "forward_backward_cpu_ms": round(cpu_ms, 1),
        **_agreement(ours, open3d(), 2.0),
        "threads": torch.get_num_threads(), "cull_backfaces": cull,
    }


def _one(args) -> None:
    import torch

    torch.set_num_threads(args.threads)
    if args.mesh_file:
        from text2mesh.io import load_mesh

        mesh = load_mesh(args.mesh_file, frame="sphere")  # framed as the stylize loop renders it
        result = {"mesh": Path(args.mesh_file).name, **measure(mesh.vertices, mesh.faces, args.views, args.size,
                                                                  args.repeats, args.device, args.material)}
    else:
        vertices, faces = _sphere(args.faces)
        result = {"mesh": "uv_sphere", **measure(vertices, faces, args.views, args.size, args.repeats, args.device,
                                                 args.material)}
    print(json.dumps(result), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--max-faces", type=int, default=SIZES[-1], help="stop after this mesh size")
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--size", type=int, default=224, help="image side in pixels")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads (on a busy 2-core machine a second OpenMP thread spins and is slower)")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="where the torch renderer runs")
    parser.add_argument("--material", default="diffuse", choices=("diffuse", "pbr"),
                        help="shade with the diffuse spherical-harmonic light or the PBR material")
    parser.add_argument("--mesh", nargs="*", default=[], help="mesh files to time and cross-check as well")
    parser.add_argument("--faces", type=int, help=argparse.SUPPRESS)  # one size, in this process
    parser.add_argument("--mesh-file", help=argparse.SUPPRESS)  # one file, in this process
    args = parser.parse_args()
    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root))  # run from a checkout without installing
    if args.faces or args.mesh_file:
        _one(args)
        return
    common = ["--device", args.device, "--views", str(args.views), "--size", str(args.size), "--repeats", str(args.repeats),
              "--threads", str(args.threads), "--material", args.material]
    jobs = [["--faces", str(n)] for n in SIZES if n <= args.max_faces] + [["--mesh-file", m] for m in args.mesh]
    for job in jobs:
        done = subprocess.run([sys.executable, __file__, *job, *common])
        if done.returncode:
            sys.exit(done.returncode)


if __name__ == "__main__":
    main()
