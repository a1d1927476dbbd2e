"""Small file writers for tests: formats our code only reads, written independently of it."""

from __future__ import annotations

import numpy as np
import open3d as o3d


def open3d_mesh(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None):
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices.astype(np.float64)),
                                     o3d.utility.Vector3iVector(faces.astype(np.int32)))
    if colors is not None:
        mesh.vertex_colors = o3d.utility.Vector3dVector(colors.astype(np.float64))
    mesh.compute_vertex_normals()  # the STL writer insists on them
    return mesh


def write_with_open3d(path, vertices, faces, colors=None, ascii=False) -> None:
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        assert o3d.io.write_triangle_mesh(str(path), open3d_mesh(vertices, faces, colors), write_ascii=ascii)


def ascii_stl(vertices: np.ndarray, faces: np.ndarray) -> str:
    lines = ["solid test"]
    for face in faces:
        lines += ["  facet normal 0 0 0", "    outer loop"]
        lines += [f"      vertex {x!r} {y!r} {z!r}" for x, y, z in vertices[face].astype(float).tolist()]
        lines += ["    endloop", "  endfacet"]
    return "\n".join(lines + ["endsolid test"]) + "\n"


def polygon_obj(vertices, polygons) -> str:
    return "".join(f"v {x} {y} {z}\n" for x, y, z in vertices) + "".join(
        "f " + " ".join(str(i + 1) for i in p) + "\n" for p in polygons)


def polygon_off(vertices, polygons) -> str:
    return (f"OFF\n{len(vertices)} {len(polygons)} 0\n" + "".join(f"{x} {y} {z}\n" for x, y, z in vertices)
            + "".join(f"{len(p)} " + " ".join(map(str, p)) + "\n" for p in polygons))


def polygon_ply_ascii(vertices, polygons) -> str:
    header = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x",
              "property float y", "property float z", f"element face {len(polygons)}",
              "property list uchar int vertex_indices", "end_header"]
    return "\n".join(header) + "\n" + "".join(f"{x} {y} {z}\n" for x, y, z in vertices) + "".join(
        f"{len(p)} " + " ".join(map(str, p)) + "\n" for p in polygons)


def polygon_ply_binary(vertices, polygons, big_endian=False, extras=False) -> bytes:
    """Binary PLY; ``extras`` adds a per-face flag, a per-vertex int and an unrelated element."""
    order = ">" if big_endian else "<"
    header = ["ply", f"format binary_{'big' if big_endian else 'little'}_endian 1.0",
              f"element vertex {len(vertices)}", "property double x", "property double y", "property double z"]
    header += ["property int label"] if extras else []
    header += [f"element face {len(polygons)}", "property list uchar uint vertex_indices"]
    header += ["property uchar flags", "element edge 1", "property int vertex1", "property int vertex2"] if extras else []
    header += ["end_header"]
    body = b""
    for v in vertices:
        body += np.asarray(v, dtype=order + "f8").tobytes() + (np.int32(7).astype(order + "i4").tobytes() if extras else b"")
    for p in polygons:
        body += np.uint8(len(p)).tobytes() + np.asarray(p, dtype=order + "u4").tobytes()
        body += np.uint8(1).tobytes() if extras else b""
    body += np.asarray([0, 1], dtype=order + "i4").tobytes() if extras else b""
    return ("\n".join(header) + "\n").encode() + body


# A unit square split into a quad and two triangles, plus a pentagon beside it: 3 polygons.
POLYGON_VERTICES = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0], [1.5, 1.5, 0], [3, 0.5, 0]]
POLYGONS = [[0, 1, 2, 3], [1, 4, 5], [4, 7, 5, 6, 2]]


def ascii_fbx(vertices, polygons) -> str:
    """A minimal FBX 7.4 ascii file with one mesh (FBX marks a polygon's last index as -(i + 1))."""
    coordinates = ",".join(repr(float(x)) for x in np.asarray(vertices, float).reshape(-1))
    indices = ",".join(str(i if k < len(p) - 1 else -i - 1) for p in polygons for k, i in enumerate(p))
    count = sum(len(p) for p in polygons)
    return f"""; FBX 7.4.0 project file
FBXHeaderExtension:  {{
\tFBXHeaderVersion: 1003
\tFBXVersion: 7400
}}
Objects:  {{
\tGeometry: 1000, "Geometry::shape", "Mesh" {{
\t\tVertices: *{len(vertices) * 3} {{
\t\t\ta: {coordinates}
\t\t}}
\t\tPolygonVertexIndex: *{count} {{
\t\t\ta: {indices}
\t\t}}
\t\tGeometryVersion: 124
\t}}
\tModel: 2000, "Model::shape", "Mesh" {{
\t\tVersion: 232
\t}}
}}
Connections:  {{
\tC: "OO",1000,2000
\tC: "OO",2000,0
}}
"""


def three_dxml(vertices, faces, matrix=None) -> bytes:
    """A minimal 3DXML archive: one tessellated part placed once (``matrix``: 12 numbers, rotation then translation)."""
    import io
    import zipfile

    relative = " ".join(map(str, matrix if matrix is not None else [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0]))
    positions = " ".join(",".join(repr(float(c)) for c in v) for v in np.asarray(vertices, float))
    normals = " ".join("0,0,1" for _ in vertices)
    product = f"""<?xml version="1.0" encoding="UTF-8"?>
<Model_3dxml xmlns="http://www.3ds.com/xsd/3DXML"><ProductStructure root="1">
<Reference3D id="1" name="Assembly"/>
<Reference3D id="3" name="Part"/>
<ReferenceRep id="2" name="PartRep" format="TESSELLATED" associatedFile="urn:3DXML:Part.3DRep"/>
<InstanceRep id="4"><IsAggregatedBy>3</IsAggregatedBy><IsInstanceOf>2</IsInstanceOf></InstanceRep>
<Instance3D id="5" name="PartInstance"><IsAggregatedBy>1</IsAggregatedBy><IsInstanceOf>3</IsInstanceOf>
<RelativeMatrix>{relative}</RelativeMatrix></Instance3D>
</ProductStructure></Model_3dxml>"""
    rep = f"""<?xml version="1.0" encoding="UTF-8"?>
<XMLRepresentation xmlns="http://www.3ds.com/xsd/3DXML"><Root><Rep>
<Faces><Face triangles="{' '.join(str(int(i)) for i in np.asarray(faces).reshape(-1))}"/></Faces>
<VertexBuffer><Positions>{positions}</Positions><Normals>{normals}</Normals></VertexBuffer>
</Rep></Root></XMLRepresentation>"""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("Manifest.xml", "<Manifest><Root>Product.3dxml</Root></Manifest>")
        archive.writestr("Product.3dxml", product)
        archive.writestr("Part.3DRep", rep)
    return buffer.getvalue()


def xaml(vertices, faces) -> bytes:
    """A minimal WPF XAML 3D scene: one MeshGeometry3D with a diffuse material."""
    positions = " ".join(",".join(repr(float(c)) for c in v) for v in np.asarray(vertices, float))
    indices = " ".join(str(int(i)) for i in np.asarray(faces).reshape(-1))
    normals = " ".join("0,0,1" for _ in vertices)
    return f"""<?xml version="1.0" encoding="utf-8"?>
<Viewport3D xmlns="http://schemas.microsoft.com/winfx/2006/xaml/presentation"><ModelVisual3D><ModelVisual3D.Content>
<GeometryModel3D><GeometryModel3D.Geometry>
<MeshGeometry3D Positions="{positions}" Normals="{normals}" TriangleIndices="{indices}"/>
</GeometryModel3D.Geometry><GeometryModel3D.Material><DiffuseMaterial><DiffuseMaterial.Brush>
<SolidColorBrush Color="#FF8040" Opacity="1"/></DiffuseMaterial.Brush></DiffuseMaterial></GeometryModel3D.Material>
</GeometryModel3D></ModelVisual3D.Content></ModelVisual3D></Viewport3D>""".encode()


def collada_polylist(vertices, polygons) -> bytes:
    """A Collada file with one ``<polylist>`` of polygons (any corner count), written by hand."""
    coordinates = " ".join(repr(float(c)) for c in np.asarray(vertices, float).reshape(-1))
    counts = " ".join(str(len(p)) for p in polygons)
    indices = " ".join(str(i) for p in polygons for i in p)
    return f"""<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
<asset><unit meter="1"/><up_axis>Z_UP</up_axis></asset>
<library_geometries><geometry id="shape"><mesh>
<source id="shape-positions"><float_array id="shape-positions-array" count="{3 * len(vertices)}">{coordinates}</float_array>
<technique_common><accessor source="#shape-positions-array" count="{len(vertices)}" stride="3">
<param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
<vertices id="shape-vertices"><input semantic="POSITION" source="#shape-positions"/></vertices>
<polylist count="{len(polygons)}"><input semantic="VERTEX" source="#shape-vertices" offset="0"/>
<vcount>{counts}</vcount><p>{indices}</p></polylist>
</mesh></geometry></library_geometries>
<library_visual_scenes><visual_scene id="scene"><node id="node"><instance_geometry url="#shape"/></node></visual_scene></library_visual_scenes>
<scene><instance_visual_scene url="#scene"/></scene>
</COLLADA>
""".encode()
