"""The page ``view --web`` serves: a self-contained WebGL 2 viewer of the meshes the server sends.

It draws what ``--screenshot`` renders: the stylize loop's camera (look-at on a sphere about the
meshes' centre, +y up, azimuth 0 on +x), the renderer's light ``b0 + b1 (nx + ny + nz)`` of the
view-space *face* normal turned to the camera, on white. The camera starts at the view the server
names (the run's anchor); dragging turns it about the centre, the wheel zooms, keys switch what is
shown as the window's keys do. It polls ``state.json`` and fetches the meshes again when the server
says they changed (``--follow``), keeping the camera. No library and no network beyond the server.
"""

from __future__ import annotations

__all__ = ["page_html"]

_PAGE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>text2mesh</title>
<style>
body { margin: 0; font: 14px sans-serif; background: #fff; color: #222; }
#caption { padding: 6px 8px; white-space: nowrap; overflow: hidden; }
#view { display: block; cursor: grab; touch-action: none; }
#keys { padding: 4px 8px; color: #666; font-size: 12px; }
</style></head>
<body>
<div id="caption">text2mesh: loading the meshes</div>
<canvas id="view" style="width: __WIDTH__px; height: __HEIGHT__px"></canvas>
<div id="keys">drag: turn, wheel: zoom; keys: C colour/gray geometry, O original mesh side by side,
T textured copy/vertex colours, R back to the run's view</div>
<script>
"use strict";
const WIDTH = __WIDTH__, HEIGHT = __HEIGHT__;
const canvas = document.getElementById("view");
const caption = document.getElementById("caption");
canvas.width = Math.round(WIDTH * (window.devicePixelRatio || 1));
canvas.height = Math.round(HEIGHT * (window.devicePixelRatio || 1));
// preserveDrawingBuffer: the picture stays for a screenshot (or a print) taken between two draws
const gl = canvas.getContext("webgl2", {antialias: true, preserveDrawingBuffer: true});

const VERTEX = `#version 300 es
in vec3 position; in vec3 color; in vec2 uv;
uniform mat4 view, projection;
out vec3 vPoint; out vec3 vColor; out vec2 vUv;
void main() {
  vec4 p = view * vec4(position, 1.0);
  vPoint = p.xyz; vColor = color; vUv = uv;
  gl_Position = projection * p;
}`;
// The face normal from the screen-space derivatives of the view-space point: flat shading, as the
// renderer's face normals give; turned to the camera, as the renderer turns it.
const FRAGMENT = `#version 300 es
precision highp float;
in vec3 vPoint; in vec3 vColor; in vec2 vUv;
uniform float band0, band1, gray; uniform int mode; uniform sampler2D image;
out vec4 outColor;
void main() {
  vec3 n = normalize(cross(dFdx(vPoint), dFdy(vPoint)));
  if (dot(vPoint, n) > 0.0) n = -n;
  float shade = band0 + band1 * (n.x + n.y + n.z);
  vec3 albedo = mode == 2 ? texture(image, vUv).rgb : (mode == 1 ? vec3(gray) : vColor);
  outColor = vec4(clamp(albedo * shade, 0.0, 1.0), 1.0);
}`;

let program = null, state = null, version = -1, parts = {}, texture = null;
let view = null;  // {azimuth, elevation, distance} in degrees and the pose's units
let show = {gray: false, original: false, textured: false};
let pending = false;

function compile(type, source) {
  const shader = gl.createShader(type);
  gl.shaderSource(shader, source);
  gl.compileShader(shader);
  if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
  return shader;
}

function setUp() {
  program = gl.createProgram();
  gl.attachShader(program, compile(gl.VERTEX_SHADER, VERTEX));
  gl.attachShader(program, compile(gl.FRAGMENT_SHADER, FRAGMENT));
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
  gl.enable(gl.DEPTH_TEST);
}

// A part's buffer as the server lays it out: positions [V, 3] float32, then colours [V, 3] float32
// (or, for the textured copy, UVs [V, 2]), then triangles [F, 3] uint32.
function upload(name, info, bytes) {
  const old = parts[name];
  if (old) { gl.deleteVertexArray(old.vao); old.buffers.forEach(b => gl.deleteBuffer(b)); }
  const v = info.vertices, width = info.uv ? 2 : 3;
  const positions = new Float32Array(bytes, 0, v * 3);
  const second = new Float32Array(bytes, v * 12, v * width);
  const triangles = new Uint32Array(bytes, v * 12 + v * width * 4, info.faces * 3);
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  const buffers = [gl.createBuffer(), gl.createBuffer(), gl.createBuffer()];
  const attribute = (buffer, data, name, size) => {
    gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    const where = gl.getAttribLocation(program, name);
    if (where < 0) return;
    gl.enableVertexAttribArray(where);
    gl.vertexAttribPointer(where, size, gl.FLOAT, false, 0, 0);
  };
  attribute(buffers[0], positions, "position", 3);
  attribute(buffers[1], second, info.uv ? "uv" : "color", width);
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, buffers[2]);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, triangles, gl.STATIC_DRAW);
  gl.bindVertexArray(null);
  parts[name] = {vao, buffers, count: info.faces * 3};
}

function loadTexture(url) {
  const image = new Image();
  image.onload = () => {
    texture = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, texture);
    // glTF's UVs put v = 0 at the image's top row, as WebGL reads an image without flipping it
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGB, gl.RGB, gl.UNSIGNED_BYTE, image);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    draw();
  };
  image.src = url;
}

function pose() { return state.poses[show.original && parts.original ? "original" : "result"]; }

function toView() {
  const p = pose();
  view = {azimuth: p.azimuth, elevation: p.elevation, distance: p.distance};
}

// The stylize loop's look-at camera (render/cameras.py): on a sphere about the centre, +y up.
function viewMatrix() {
  const p = pose(), a = view.azimuth * Math.PI / 180, e = view.elevation * Math.PI / 180;
  const back = [Math.cos(e) * Math.cos(a), Math.sin(e), Math.cos(e) * Math.sin(a)];
  const eye = p.center.map((c, i) => c + view.distance * back[i]);
  const right = [Math.sin(a), 0, -Math.cos(a)];
  const up = [back[1] * right[2] - back[2] * right[1], back[2] * right[0] - back[0] * right[2],
              back[0] * right[1] - back[1] * right[0]];  // back x right = right x forward
  const rows = [right, up, back];
  const m = new Float32Array(16);
  for (let r = 0; r < 3; r++) {
    for (let c = 0; c < 3; c++) m[c * 4 + r] = rows[r][c];
    m[12 + r] = -(rows[r][0] * eye[0] + rows[r][1] * eye[1] + rows[r][2] * eye[2]);
  }
  m[15] = 1;
  return m;
}

function projectionMatrix() {
  // --screenshot renders a square of the larger side and crops it: the crop's vertical field of view
  const p = pose(), f = 1 / (Math.tan(p.fov / 2) * HEIGHT / Math.max(WIDTH, HEIGHT));
  const radius = p.radius, near = Math.max(view.distance - 2 * radius, view.distance * 0.01);
  const far = view.distance + 2 * radius, m = new Float32Array(16);
  m[0] = f * HEIGHT / WIDTH; m[5] = f; m[10] = (far + near) / (near - far); m[11] = -1;
  m[14] = 2 * far * near / (near - far);
  return m;
}

function draw() {
  if (!state || !parts.result) return;
  gl.viewport(0, 0, canvas.width, canvas.height);
  gl.clearColor(1, 1, 1, 1);
  gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.useProgram(program);
  gl.uniformMatrix4fv(gl.getUniformLocation(program, "view"), false, viewMatrix());
  gl.uniformMatrix4fv(gl.getUniformLocation(program, "projection"), false, projectionMatrix());
  gl.uniform1f(gl.getUniformLocation(program, "band0"), state.light[0]);
  gl.uniform1f(gl.getUniformLocation(program, "band1"), state.light[1]);
  gl.uniform1f(gl.getUniformLocation(program, "gray"), state.gray);
  const textured = show.textured && parts.textured && texture;
  const shown = [[textured ? "textured" : "result", textured ? 2 : (show.gray ? 1 : 0)]];
  if (show.original && parts.original) shown.push(["original", 1]);
  for (const [name, mode] of shown) {
    gl.uniform1i(gl.getUniformLocation(program, "mode"), mode);
    if (mode === 2) { gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, texture); }
    gl.bindVertexArray(parts[name].vao);
    gl.drawElements(gl.TRIANGLES, parts[name].count, gl.UNSIGNED_INT, 0);
  }
  gl.bindVertexArray(null);
}

async function poll() {
  try {
    const reply = await fetch("state.json", {cache: "no-store"});
    const next = await reply.json();
    caption.textContent = next.caption;
    document.title = next.caption;
    if (next.version !== version) {
      const fetched = {};
      for (const [name, info] of Object.entries(next.parts)) {
        fetched[name] = await (await fetch(info.url, {cache: "no-store"})).arrayBuffer();
      }
      const first = state === null;
      state = next;
      for (const [name, bytes] of Object.entries(fetched)) upload(name, next.parts[name], bytes);
      for (const name of Object.keys(parts)) if (!(name in next.parts)) delete parts[name];
      if (first) {
        show = Object.assign({}, next.start);
        toView();  // the run's view; later previews keep the camera the user set
        if (next.texture) loadTexture(next.texture);
      }
      version = next.version;
      draw();
    }
  } catch (error) {
    caption.textContent = "the viewer's server stopped (Ctrl-C in its terminal?); reload this page once it runs again";
  }
  setTimeout(poll, 500);
}

function toggle(key) {
  if (!state) return;
  if (key === "c") show.gray = !show.gray;
  else if (key === "o") {
    if (!parts.original) { caption.textContent = "no original mesh to show: its config.json names none here"; return; }
    show.original = !show.original;
    toView();  // both framed, as --screenshot --original frames them
  } else if (key === "t") {
    if (!parts.textured) { caption.textContent = "no textured copy to show: bake the run (cli.py bake RUN)"; return; }
    show.textured = !show.textured;
  } else if (key === "r") toView();
  else return;
  draw();
}

let dragged = null;
canvas.addEventListener("pointerdown", event => {
  dragged = [event.clientX, event.clientY];
  canvas.setPointerCapture(event.pointerId);
  canvas.style.cursor = "grabbing";
});
canvas.addEventListener("pointermove", event => {
  if (!dragged || !view) return;
  // the surface follows the pointer: dragging right turns the camera the other way round
  view.azimuth += 0.4 * (event.clientX - dragged[0]);
  view.elevation = Math.max(-89, Math.min(89, view.elevation + 0.4 * (event.clientY - dragged[1])));
  dragged = [event.clientX, event.clientY];
  if (!pending) { pending = true; requestAnimationFrame(() => { pending = false; draw(); }); }
});
canvas.addEventListener("pointerup", () => { dragged = null; canvas.style.cursor = "grab"; });
canvas.addEventListener("wheel", event => {
  if (!view) return;
  event.preventDefault();
  const p = pose();
  view.distance = Math.max(p.distance * 0.2, Math.min(p.distance * 5, view.distance * Math.exp(event.deltaY * 0.001)));
  draw();
}, {passive: false});
window.addEventListener("keydown", event => toggle(event.key.toLowerCase()));

if (!gl) {
  caption.textContent = "this browser has no WebGL 2, which the viewer draws with: open the page in another " +
    "browser, or render a picture with: view DIR --screenshot FILE.png";
} else {
  setUp();
  poll();
}
</script>
</body></html>
"""


def page_html(width: int, height: int) -> bytes:
    """The page for a view of ``width`` x ``height`` CSS pixels, as UTF-8."""
    return _PAGE.replace("__WIDTH__", str(int(width))).replace("__HEIGHT__", str(int(height))).encode("utf-8")
