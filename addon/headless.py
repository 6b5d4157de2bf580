"""What headless jobs run inside Blender (`hoikit bake`, the demo): a take imported and saved as
a `.blend`, and Workbench previews (Workbench renders without a GPU, EEVEE may not)."""
import math
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

SKIN = (0.80, 0.56, 0.45, 1.0)
PROP = (0.35, 0.55, 0.80, 1.0)
BACKGROUND = (0.92, 0.93, 0.95)


def add_material(obj, colour, name):
    material = bpy.data.materials.new(name)
    material.diffuse_color = colour  # what Workbench shows with color_type 'MATERIAL'
    obj.data.materials.append(material)


def mesh_bounds(objects, frames):
    """World-space bounding box of the evaluated meshes over `frames`."""
    scene, points = bpy.context.scene, []
    for frame in frames:
        scene.frame_set(frame)
        for obj in objects:
            evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
            mesh = evaluated.to_mesh()
            co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
            mesh.vertices.foreach_get("co", co)
            evaluated.to_mesh_clear()
            m = np.array(obj.matrix_world)
            points.append(co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3])
    points = np.concatenate(points)
    return points.min(axis=0), points.max(axis=0)


def add_camera(lo, hi, aspect, direction=(0.45, -1.0, 0.12), margin=1.25):
    """A camera looking along −`direction` that fits the bounding box."""
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(camera)
    camera.data.lens, camera.data.sensor_fit = 50, 'VERTICAL'
    centre, size = Vector((lo + hi) / 2), Vector(hi - lo)
    half_tan_y = math.tan(camera.data.angle_y / 2)
    half_width = 0.5 * math.hypot(size.x, size.y)  # seen from the side, depth adds to width
    distance = margin * max(size.z / 2 / half_tan_y, half_width / (half_tan_y * aspect))
    direction = Vector(direction).normalized()
    camera.location = centre + direction * (distance + half_width)
    camera.rotation_euler = (-direction).to_track_quat('-Z', 'Y').to_euler()
    bpy.context.scene.camera = camera
    return camera


def setup_workbench(scene, width, height):
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = 'PNG'
    scene.view_settings.view_transform = 'Standard'  # show the material colour as set
    shading = scene.display.shading
    shading.light, shading.color_type = 'STUDIO', 'MATERIAL'
    shading.show_shadows, shading.show_cavity = False, True  # hard shadows streak the torso
    scene.world = scene.world or bpy.data.worlds.new("World")
    scene.world.color = BACKGROUND  # Workbench's render background


def render_frames(scene, out, frames, prefix="frame"):
    paths = []
    for frame in frames:
        scene.frame_set(frame)
        scene.render.filepath = str(Path(out) / f"{prefix}_{frame:04d}.png")
        bpy.ops.render.render(write_still=True)
        paths.append(Path(scene.render.filepath))
    return paths


def bake(take, blend, render_dir=None, frames=(), resolution=(960, 720)):
    """The take imported into an empty scene and saved as `blend` (written under a temporary name,
    renamed when saved); with `render_dir`, Workbench previews of `frames` (default: the first, the
    middle and the last) from the front and the side. Returns the PNG paths."""
    bpy.ops.wm.read_homefile(use_empty=True)
    result = bpy.ops.hoikit.import_take(filepath=str(take))
    if result != {'FINISHED'}:
        raise RuntimeError(f"{take}: the import did not finish")
    scene = bpy.context.scene
    meshes = [o for o in scene.objects if o.type == 'MESH']
    body = [o for o in meshes if o.parent is not None and o.parent.type == 'ARMATURE']
    for obj in meshes:
        add_material(obj, SKIN if obj in body else PROP, "hoikit_skin" if obj in body else "hoikit_prop")
    scene.frame_set(scene.frame_start)
    blend = Path(blend)
    blend.parent.mkdir(parents=True, exist_ok=True)
    tmp = blend.with_name(f".{blend.stem}.partial.blend")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp), check_existing=False)
    tmp.replace(blend)
    if render_dir is None:
        return []
    frames = list(frames) or [scene.frame_start, (scene.frame_start + scene.frame_end) // 2, scene.frame_end]
    setup_workbench(scene, *resolution)
    pngs = []
    for frame in frames:  # each frame framed on its own: the body fills the picture wherever it walked
        lo, hi = mesh_bounds(meshes, [frame])
        for view, direction in (("front", (0.0, -1.0, 0.1)), ("side", (1.0, 0.0, 0.1))):
            camera = add_camera(lo, hi, resolution[0] / resolution[1], direction, margin=1.1)
            pngs += render_frames(scene, render_dir, [frame], prefix=view)
            bpy.data.objects.remove(camera)
    return sorted(pngs)
