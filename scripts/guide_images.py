#!/usr/bin/env python3
"""Every picture of the user guide (docs/guide/), made by the real pipeline, headless.

    .venv/bin/python scripts/guide_images.py [--out docs/guide/images] [--work out/guide]

Each picture is the step it illustrates, run the way a user runs it: the add-on's operators in
Blender (the bpy wheel) on the open body and the repository's own data, rendered with Workbench.
The sidebar panels are drawn by the add-on's own ``draw`` code into a recording layout and written
as pictures Blender renders itself (it cannot draw its UI headless; see scripts/guide_panels.py). Rerunning the script makes
every image again, so the guide cannot drift from the code. PNGs stay under 200 KB.

- animator: *Add body*, *Import C3D markers* (CMU 01_01, a real capture), *Fit body to markers*
  with its residuals, *Auto-grasp* of the YCB mustard bottle, the GOAL panel without checkpoints,
  and the fit exported (File > Export > hoikit scene, glTF) and read back by Blender's importer;
- fx: the synthetic capture with its dummy box (``hoikit.synthetic.write_capture``, a real C3D),
  the body and box fits, GRAB's contacts as a heatmap, *Swap prop* before and after, and the
  Swap panel with its report;
- farm: a Workbench preview written by ``hoikit run`` (the demo's job, ``bake`` step);
- licensed: the checkpoint folder as ``hoikit.checkpoints`` lists it;
- readme: the capture beside the fitted body holding the swapped prop.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))

import bpy  # noqa: E402

import guide_panels  # noqa: E402
from source_addon import enable_source_addon  # noqa: E402

DATA = REPO / "tests" / "data"
MUSTARD = DATA / "meshes" / "ycb_006_mustard_bottle.obj"
CMU = DATA / "c3d" / "cmu_01_01.c3d"
SIZE = (640, 400)
MARKER = (0.85, 0.15, 0.15, 1.0)
MUSTARD_COLOUR = (0.95, 0.78, 0.15, 1.0)
MAX_BYTES = 200_000
FRONT = (0.35, -1.0, 0.15)  # a camera in front of a body facing -Y, a little to its left and above


class Guide:
    def __init__(self, out: Path, work: Path, demo: Path | None = None):
        self.out, self.work, self.demo = out, work, demo
        self.addon = enable_source_addon("hoikit_guide", "guide_images")
        self.headless = self.addon.headless  # the add-on's own render set-up (addon/headless.py)
        self.written = []

    # ------------------------------------------------------------------ scene helpers

    def new_scene(self):
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        self.headless.setup_workbench(scene, *SIZE)
        guide_panels.png_output(scene)
        scene.display.shading.show_cavity = False
        return scene

    def colour(self, obj, rgba, name):
        if obj.type == 'MESH' and not obj.data.materials:
            self.headless.add_material(obj, rgba, name)

    def shot(self, name, objects, frame, direction=FRONT, margin=1.2, focus=None):
        """Render `objects` (framed on their bounds at `frame`, or on `focus` (lo, hi)) to NAME.png."""
        scene = bpy.context.scene
        scene.frame_set(frame)
        lo, hi = focus if focus is not None else self.headless.mesh_bounds(objects, [frame])
        camera = self.headless.add_camera(np.asarray(lo), np.asarray(hi), SIZE[0] / SIZE[1], direction, margin=margin)
        path = self.out / f"{name}.png"
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        bpy.data.objects.remove(camera)
        self.keep(path)

    def keep(self, path: Path):
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise SystemExit(f"guide_images: {path.name} is {size} bytes (limit {MAX_BYTES})")
        self.written.append(path)
        print(f"guide_images: {path.relative_to(REPO) if path.is_relative_to(REPO) else path} ({size // 1000} KB)")

    def panel(self, name, panel_cls, width=320):
        rec = guide_panels.draw_panel(panel_cls, bpy.context)
        self.picture(name, guide_panels.panel_parts(f"hoikit › {panel_cls.bl_label}", rec, width))

    def picture(self, name, parts):
        path = self.out / f"{name}.png"
        guide_panels.render_png(*parts, path)
        self.keep(path)

    def view(self, armature, frame, side=0.35, up=0.15, turn=0.0):
        """A camera direction that sees the body at `frame` from its front (`turn` radians round
        it towards its left: pi/2 shows its left side)."""
        bpy.context.scene.frame_set(frame)
        m = np.asarray(armature.matrix_world, dtype=np.float64)
        head = lambda n: m[:3, :3] @ np.asarray(armature.pose.bones[n].head) + m[:3, 3]  # noqa: E731
        left = head("left_hip") - head("right_hip")
        left[2] = 0.0
        left /= np.linalg.norm(left)
        front = np.cross(left, (0.0, 0.0, 1.0))
        a = front * math.cos(turn) + left * math.sin(turn)
        b = -front * math.sin(turn) + left * math.cos(turn)
        return tuple(a + side * b + (0.0, 0.0, up))

    def marker_balls(self, armature, frame, radius=0.012, name="markers"):
        """A mesh of small spheres where the capture saw its markers at `frame` (armatures do not
        render); markers not seen then, or stray ones over 1.5 m from the rest, are left out."""
        import bmesh
        from mathutils import Matrix

        frames, _, _, positions = self.addon.fitting.marker_samples(armature)
        points = positions[int(np.searchsorted(frames, frame))]
        points = points[np.all(np.isfinite(points), axis=1)]
        points = points[np.linalg.norm(points - np.median(points, axis=0), axis=1) < 1.5]
        matrix = np.asarray(armature.matrix_world, dtype=np.float64)
        points = points @ matrix[:3, :3].T + matrix[:3, 3]
        mesh, bm = bpy.data.meshes.new(name), bmesh.new()
        for where in points:
            bmesh.ops.create_icosphere(bm, subdivisions=2, radius=radius, matrix=Matrix.Translation(where.tolist()))
        bm.to_mesh(mesh)
        bm.free()
        obj = bpy.data.objects.new(name, mesh)
        bpy.context.scene.collection.objects.link(obj)
        self.colour(obj, MARKER, "marker")
        return obj

    def body_meshes(self):
        return [o for o in bpy.context.scene.objects if o.type == 'MESH' and o.parent is not None
                and o.parent.type == 'ARMATURE' and "hoikit_kind" in o]

    def skin_bodies(self):
        for obj in self.body_meshes():
            self.colour(obj, self.headless.SKIN, "skin")

    def import_obj(self, path, name, rgba=None):
        bpy.ops.wm.obj_import(filepath=str(path))  # OBJ Y up → Blender Z up, as hoikit's model axes
        obj = bpy.context.selected_objects[0]
        obj.name = name
        obj.data.materials.clear()
        self.colour(obj, rgba or self.headless.PROP, name)
        return obj

    # ------------------------------------------------------------------ the animator's page

    def animator(self):
        scene = self.new_scene()
        assert bpy.ops.hoikit.add_body(source='OPEN') == {'FINISHED'}
        self.skin_bodies()
        self.shot("animator-1-body", self.body_meshes(), 1)
        self.panel("panel-body", self.addon.panels.HOIKIT_PT_body)

        scene = self.new_scene()
        assert bpy.ops.hoikit.import_c3d(filepath=str(CMU)) == {'FINISHED'}
        markers = bpy.context.active_object
        frame = 1376  # standing still between two jumps
        self.marker_balls(markers, frame)  # drawn in every picture of this take
        assert bpy.ops.hoikit.fit_body(layout_name="cmu41") == {'FINISHED'}
        body = bpy.context.active_object
        front, side, frame_on = self.view(body, frame), self.view(body, frame, turn=math.pi / 2), self.body_meshes()
        for obj in frame_on:
            obj.hide_render = True
        self.shot("animator-2-markers", frame_on, frame, front, margin=1.15)
        for obj in frame_on:
            obj.hide_render = False
        self.skin_bodies()
        self.shot("animator-3-fit", frame_on, frame, front, margin=1.1)
        self.shot("animator-3-fit-side", frame_on, frame, side, margin=1.1)
        scene.frame_set(frame)
        self.panel("panel-fitting", self.addon.fitting.HOIKIT_PT_fitting, width=420)
        export = self.work / "cmu_01_01.glb"
        for obj in scene.objects:  # the body, as a user selects it (the marker spheres are the guide's own)
            obj.select_set(obj == body or obj in frame_on)
        assert bpy.ops.hoikit.export_scene(filepath=str(export), preset='GLB') == {'FINISHED'}
        self.picture("options-export", guide_panels.panel_parts("File › Export › hoikit scene",
                                                                guide_panels.operator_rows("hoikit.export_scene"), width=600))
        self.handoff(export, frame, scene.render.fps)
        self.autograsp()
        self.new_scene()
        prefs = bpy.context.preferences.addons["hoikit_guide"].preferences
        saved, prefs.checkpoints_dir = prefs.checkpoints_dir, str(self.work / "no_checkpoints")
        self.panel("panel-generate", self.addon.generating.HOIKIT_PT_generate, width=480)
        prefs.checkpoints_dir = saved

    def handoff(self, glb, frame, fps):
        """The exported GLB read back by Blender's own glTF importer, as another DCC would."""
        self.new_scene().render.fps = fps  # the importer turns the file's seconds into this scene's frames
        bpy.ops.import_scene.gltf(filepath=str(glb))
        # the importer adds an icosphere of its own as the bones' display shape: only skinned meshes
        meshes = [o for o in bpy.context.scene.objects if o.type == 'MESH' and o.parent is not None]
        for obj in meshes:
            obj.data.materials.clear()
            self.colour(obj, (0.62, 0.70, 0.62, 1.0), "gltf")
        scene = bpy.context.scene
        scene.frame_start, scene.frame_end = 1, max(scene.frame_end, frame)
        armature = next(o for o in scene.objects if o.type == 'ARMATURE')
        self.shot("animator-5-gltf", meshes, frame, self.view(armature, frame), margin=1.1)

    def autograsp(self):
        """A prop put in front of the rest body's right palm, then *Auto-grasp*."""
        import hoikit
        from hoikit import grasp, layouts, mesh as meshes, rotations

        scene = self.new_scene()
        assert bpy.ops.hoikit.add_body(source='OPEN') == {'FINISHED'}
        self.skin_bodies()
        model = hoikit.open_body()
        v, f = meshes.load_mesh(MUSTARD)
        pose, transl = grasp.place_hand(model, v, f, approach=(0.0, 0.0, -1.0))
        # place_hand moves the body to the object; the inverse motion brings the object to the body
        turn = rotations.aa_to_matrix(pose[0].astype(np.float32)).astype(np.float64)
        pelvis = model.joints_rest()[0].astype(np.float64)
        placed = (np.asarray(v, np.float64) - pelvis - transl) @ turn + pelvis
        obj = self.import_obj(MUSTARD, "mustard", MUSTARD_COLOUR)
        co = layouts.model_to_world(placed, up="z").ravel()  # Blender's world is Z up
        obj.data.vertices.foreach_set("co", co)  # the imported OBJ keeps its vertex order
        obj.data.update()
        obj.rotation_euler = (0.0, 0.0, 0.0)
        scene.hoikit_grasp.object, scene.hoikit_grasp.side = obj, 'RIGHT'
        armature = next(o for o in scene.objects if o.type == 'ARMATURE')
        bpy.context.view_layer.objects.active = armature
        focus = self.focus_on(obj, 1, pad=0.06)
        self.shot("animator-4-placed", self.body_meshes() + [obj], 1, (0.9, -1.0, 0.3), margin=1.0, focus=focus)
        assert bpy.ops.hoikit.auto_grasp() == {'FINISHED'}
        self.shot("animator-4-grasped", self.body_meshes() + [obj], 1, (0.9, -1.0, 0.3), margin=1.0, focus=focus)
        self.shot("animator-4-grasped-back", self.body_meshes() + [obj], 1, (-0.6, 1.0, 0.2), margin=1.0, focus=focus)
        self.panel("panel-grasp", self.addon.grasping.HOIKIT_PT_grasp, width=360)

    # ------------------------------------------------------------------ the FX artist's page

    def fx(self):
        from hoikit import synthetic

        inputs = synthetic.write_capture(self.work / "inputs", carry_s=1.5, hands=True)
        scene = self.new_scene()
        assert bpy.ops.hoikit.import_c3d(filepath=str(inputs["c3d"])) == {'FINISHED'}
        markers = bpy.context.active_object
        carry = int(scene.frame_start + 0.55 * (scene.frame_end - scene.frame_start))
        balls = self.marker_balls(markers, carry, radius=0.01)
        self.shot("fx-1-capture", [balls], carry, margin=1.15)
        bpy.context.view_layer.objects.active = markers
        assert bpy.ops.hoikit.fit_body(layout_name='FILE', layout_file=str(inputs["layout"])) == {'FINISHED'}
        body_armature = bpy.context.active_object
        box = self.import_obj(inputs["mesh"], "dummy box")
        bpy.context.view_layer.objects.active = markers
        assert bpy.ops.hoikit.fit_object(source='SUBJECT', subject="box", mesh_name=box.name,
                                         correspondence=str(inputs["correspondence"])) == {'FINISHED'}
        bpy.data.objects.remove(box)  # the fit placed a copy of it on the markers: that is the dummy now
        box = bpy.context.active_object
        self.skin_bodies()
        self.shot("fx-2-fit", self.body_meshes() + [box, balls], carry, margin=1.1)
        balls.hide_render = True
        scene.hoikit_contacts.object = box
        bpy.context.view_layer.objects.active = body_armature
        assert bpy.ops.hoikit.compute_contacts() == {'FINISHED'}
        self.show_heatmap()
        hand = self.focus_on(box, carry)
        self.shot("fx-3-contacts", self.body_meshes(), carry, (0.8, -1.0, 0.25), margin=1.0, focus=hand)
        self.panel("panel-contacts", self.addon.contacts.HOIKIT_PT_contacts, width=360)
        scene.display.shading.color_type = 'MATERIAL'
        self.shot("fx-4-before", self.body_meshes() + [box], carry, (0.8, -1.0, 0.25), margin=1.0, focus=hand)
        mustard = self.import_obj(MUSTARD, "mustard", MUSTARD_COLOUR)
        settings = scene.hoikit_swap
        settings.dummy, settings.replacement, settings.align = box, mustard, 'PRINCIPAL'
        settings.physics_every = 10
        bpy.context.view_layer.objects.active = body_armature
        assert bpy.ops.hoikit.swap_prop() == {'FINISHED'}
        self.shot("fx-5-after", self.body_meshes() + [mustard], carry, (0.8, -1.0, 0.25), margin=1.0, focus=hand)
        self.shot("fx-5-after-back", self.body_meshes() + [mustard], carry, (-0.8, 1.0, 0.25), margin=1.0, focus=hand)
        self.panel("panel-swap", self.addon.swapping.HOIKIT_PT_swap, width=380)
        self.readme(markers, carry, mustard)

    def show_heatmap(self):
        scene = bpy.context.scene
        scene.hoikit_contacts.display = 'HEATMAP'
        scene.display.shading.color_type = 'VERTEX'

    def focus_on(self, obj, frame, pad=0.09):
        """The box of `obj` at `frame`, grown by `pad` metres: a close-up of a hand on it."""
        lo, hi = self.headless.mesh_bounds([obj], [frame])
        return lo - pad, hi + pad

    def readme(self, markers, frame, prop):
        """The capture (markers, shifted left) beside the fitted body holding the swapped prop."""
        balls = self.marker_balls(markers, frame, radius=0.011, name="capture")
        balls.location.x -= 1.3  # beside the body, clear of its arms
        balls.hide_render = False
        objects = self.body_meshes() + [prop, balls]
        self.shot("readme-before-after", objects, frame, (0.25, -1.0, 0.12), margin=1.05)

    # ------------------------------------------------------------------ farm and licences

    def farm(self):
        """A preview the demo's job wrote (``hoikit run``, its ``bake`` step), kept small."""
        demo = self.demo or self.work / "demo"
        if not (demo / "carry" / "result.json").exists():
            import subprocess

            subprocess.run([sys.executable, str(REPO / "scripts" / "demo.py"), "--out", str(demo)], check=True)
        preview = sorted((demo / "carry" / "previews").glob("side_*.png"))[1]
        scene = self.new_scene()  # before loading: a new scene frees the images loaded earlier
        image = bpy.data.images.load(str(preview))
        side = 560  # its soft shading compresses less well than the guide's own renders
        image.scale(side * image.size[0] // max(image.size), side * image.size[1] // max(image.size))
        path = self.out / "farm-1-preview.png"
        image.save_render(str(path), scene=scene)  # the scene's PNG settings: RGB, compressed
        self.keep(path)
        result = json.loads((demo / "carry" / "result.json").read_text())
        rows = guide_panels.Recorder()
        rows.label(f"take: {result['take']}   status: {result['status']}   {result['seconds']:.0f} s")
        for k, step in enumerate(result["steps"], 1):
            rows.items.append(("prop", {"kind": "value", "label": f"{k:02d} {step['run']}",
                                        "value": f"exit {step['exit']}, {step['seconds']:.1f} s → {Path(step['output']).name}"}, True))
        self.picture("farm-2-result", guide_panels.panel_parts("carry/result.json", rows, width=560))

    def licensed(self):
        from hoikit import checkpoints

        entries = [(0, "checkpoints/", "Preferences › Checkpoints folder, or --checkpoints")]
        files = [(name, what, needed) for name, what, needed, _ in checkpoints.NETWORKS + checkpoints.CONSTANTS]
        for name, what, needed in sorted(files, key=lambda f: (f[2], f[0])):
            entries.append((1, name, needed.replace("+", " + ")))
        entries += [(0, "models/", "Preferences › SMPL-X / MANO folders, or --body / --mano"),
                    (1, "SMPLX_NEUTRAL.npz", "SMPL-X body (smpl-x.is.tue.mpg.de)"),
                    (1, "MANO_RIGHT.pkl", "MANO hand (mano.is.tue.mpg.de)")]
        self.picture("licensed-files", guide_panels.tree_parts("what hoikit looks for", entries, width=720))
        self.new_scene()
        prefs = bpy.context.preferences.addons["hoikit_guide"].preferences
        rec = guide_panels.Recorder()
        proxy = type("Preferences", (), {"layout": rec, "__getattr__": lambda _, name: getattr(prefs, name)})()
        type(prefs).draw(proxy, bpy.context)  # the preferences' own draw, reading the real properties
        self.picture("preferences", guide_panels.panel_parts("Preferences › Add-ons › hoikit", rec, width=620))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "guide" / "images")
    parser.add_argument("--work", type=Path, default=REPO / "out" / "guide")
    parser.add_argument("--demo", type=Path, default=None,
                        help="a finished demo (scripts/demo.py --out DIR) to take the farm pictures from")
    parser.add_argument("--only", nargs="*", choices=("animator", "fx", "farm", "licensed"), default=None)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    args.work.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    guide = Guide(args.out.resolve(), args.work.resolve(), args.demo.resolve() if args.demo else None)
    for part in args.only or ("animator", "fx", "farm", "licensed"):
        getattr(guide, part)()
    print(f"guide_images: {len(guide.written)} images in {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
