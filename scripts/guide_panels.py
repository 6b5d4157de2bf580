"""Panel pictures for the user guide, which Blender cannot draw headless from its UI: its sidebar
panels (the add-on's own ``draw`` code into a recording layout), an operator's options (from its
properties) and a folder tree. They are laid out here as rectangles and text in Blender's default
dark theme, then rendered by Blender itself (text objects, an orthographic camera, Workbench) in a
scene of their own, so the picture is the panel's real content in the look a user knows."""
from __future__ import annotations

ROW_H, PAD, FONT = 24, 10, 12
COLOURS = {"back": "#303030", "header": "#3d3d3d", "field": "#545454", "button": "#585858", "text": "#e6e6e6",
           "dim": "#9a9a9a", "box": "#2a2a2a", "alert": "#b43c3c", "check": "#4772b3"}


class Recorder:
    """Stands in for ``bpy.types.UILayout``: records what a panel draws as nested rows."""

    def __init__(self, kind="column"):
        self.kind, self.items = kind, []
        self.alert, self.enabled = False, True

    def _nest(self, kind):
        child = Recorder(kind)
        child.alert, child.enabled = self.alert, self.enabled
        self.items.append(child)
        return child

    def column(self, **_):
        return self._nest("column")

    def row(self, **_):
        return self._nest("row")

    def box(self, **_):
        return self._nest("box")

    def separator(self, **_):
        self.items.append(("label", "", False))

    def label(self, text="", **_):
        self.items.append(("label", text, self.alert))

    def prop(self, data, name, text=None, **_):
        self.items.append(("prop", _prop_row(data, name, text), self.enabled))

    def prop_search(self, data, name, *_, text=None, **__):
        self.prop(data, name, text)

    def operator(self, idname, text=None, **_):
        self.items.append(("operator", text if text is not None else _operator_label(idname), self.enabled))
        return _Sink()


class _Sink:
    """What ``layout.operator`` returns: its properties may be set (and are ignored here)."""

    def __setattr__(self, name, value):
        pass


def _operator_rna(idname):
    import bpy

    module, name = idname.split(".")
    return getattr(getattr(bpy.ops, module), name).get_rna_type()


def _operator_label(idname):
    return _operator_rna(idname).name


def _row(prop, value, label=None) -> dict:
    """(kind, label, value) of one property holding ``value``, as Blender shows it."""
    label = prop.name if label is None else label
    if prop.type == 'STRING' and prop.subtype in ('DIR_PATH', 'FILE_PATH'):
        return {"kind": "value", "label": label, "value": value or "…"}
    if prop.type == 'BOOLEAN':
        return {"kind": "bool", "label": label, "value": bool(value)}
    if prop.type == 'ENUM':
        names = {item.identifier: item.name for item in prop.enum_items}
        return {"kind": "enum", "label": label, "value": names.get(value, str(value))}
    if prop.type == 'POINTER':
        return {"kind": "value", "label": label, "value": value.name if value is not None else ""}
    if prop.type in ('FLOAT', 'INT') and getattr(prop, "array_length", 0):
        return {"kind": "vector", "label": label, "value": [f"{v:g}" for v in value]}
    if prop.type == 'FLOAT':
        return {"kind": "value", "label": label, "value": f"{value:.3g}"}
    return {"kind": "value", "label": label, "value": str(value)}


def _prop_row(data, name, text=None) -> dict:
    return _row(data.bl_rna.properties[name], getattr(data, name), text)


def draw_panel(panel_cls, context, max_rows=24) -> Recorder:
    """The panel's own ``draw`` into a recorder; past ``max_rows`` rows the rest is cut, as a
    sidebar shows the top of a long panel (the cut says how many rows it hides)."""
    root = Recorder()
    panel_cls.draw(type("Panel", (), {"layout": root, "bl_label": panel_cls.bl_label})(), context)
    hidden = _cut(root, [max_rows])
    if hidden:
        root.label(f"… {hidden} more rows")
    return root


def _rows(item) -> int:
    if not isinstance(item, Recorder):
        return 1
    counts = [_rows(i) for i in item.items] or [0]
    return max(counts) if item.kind == "row" else sum(counts)


def _cut(rec: Recorder, budget: list) -> int:
    """Keep items while ``budget[0]`` rows remain; returns how many rows were dropped."""
    kept, dropped = [], 0
    for item in rec.items:
        n = _rows(item)
        if budget[0] <= 0:
            dropped += n
        elif isinstance(item, Recorder) and item.kind != "row" and n > budget[0]:
            dropped += _cut(item, budget)
            kept.append(item)
        else:
            budget[0] -= n
            kept.append(item)
    rec.items = kept
    return dropped


def operator_rows(idname, skip=("filepath", "filter_glob", "check_existing", "directory", "files")) -> Recorder:
    """An operator's options with their defaults, as its dialog lists them; each choice of an enum
    with what it does (its tooltip)."""
    root = Recorder()
    for prop in _operator_rna(idname).properties:
        if prop.identifier in skip or prop.identifier == "rna_type" or prop.is_hidden:
            continue
        default = prop.default_array if getattr(prop, "array_length", 0) else getattr(prop, "default", "")
        root.items.append(("prop", _row(prop, default), True))
        for item in prop.enum_items if prop.type == 'ENUM' else ():
            root.label(f"{item.name}: {item.description}")
    return root


# ------------------------------------------------------------------------------- drawing

def _text(x, y, s, colour="text", anchor="start"):
    """Text whose vertical middle is at y (pixels, y down)."""
    return ("text", x, y, str(s), colour, anchor)


def _rect(x, y, w, h, colour):
    return ("rect", x, y, w, h, colour)


def _check(x, y):
    return ("check", x, y)


def _clip(s, width):
    chars = max(4, int(width / (0.58 * FONT)))
    return s if len(s) <= chars else s[:chars - 1] + "…"


def _item(item, x, y, w) -> tuple[list, int]:
    """The picture's parts (rectangles, text) of one recorded item at (x, y) in width w, and its height."""
    if isinstance(item, Recorder):
        return _block(item, x, y, w)
    kind, data, flag = item
    mid = y + ROW_H / 2
    if kind == "label":
        return [_text(x + 4, mid, _clip(data, w - 8), "alert" if flag else "text")], ROW_H
    if kind == "operator":
        return [_rect(x, y + 2, w, ROW_H - 4, "button"),
                _text(x + w / 2, mid, _clip(data, w - 8), "text" if flag else "dim", "middle")], ROW_H
    label, value = data["label"], data["value"]
    if data["kind"] == "bool":
        parts = [_rect(x + 2, y + 5, 14, 14, "check" if value else "field")]
        if value:
            parts.append(_check(x + 9, y + 12))
        return parts + [_text(x + 22, mid, _clip(label, w - 24), "text" if flag else "dim")], ROW_H
    split = x + 0.42 * w
    parts = [_text(split - 6, mid, _clip(label, 0.42 * w - 8), "text" if flag else "dim", "end")]
    fw = x + w - split
    if data["kind"] == "vector":
        n = len(value)
        for k, v in enumerate(value):
            parts += [_rect(split + k * fw / n, y + 2, fw / n - 2, ROW_H - 4, "field"),
                      _text(split + (k + 0.5) * fw / n, mid, v, anchor="middle")]
        return parts, ROW_H
    parts.append(_rect(split, y + 2, fw, ROW_H - 4, "field"))
    shown = _clip(value, fw - 22) if value != "" else ""
    parts.append(_text(split + 6, mid, shown))
    if data["kind"] == "enum":
        parts.append(_text(x + w - 8, mid, "▾", "dim", "end"))
    return parts, ROW_H


def _block(rec: Recorder, x, y, w) -> tuple[list, int]:
    parts, h = [], 0
    if rec.kind == "row" and rec.items:
        cell = w / len(rec.items)
        heights = []
        for k, item in enumerate(rec.items):
            p, ih = _item(item, x + k * cell + (2 if k else 0), y, cell - (2 if k else 0))
            parts += p
            heights.append(ih)
        return parts, max(heights)
    inset = 6 if rec.kind == "box" else 0
    for item in rec.items:
        p, ih = _item(item, x + inset, y + h + inset, w - 2 * inset)
        parts += p
        h += ih
    if rec.kind == "box":
        h += 2 * inset
        parts.insert(0, _rect(x, y, w, h, "box"))
    return parts, h


def panel_parts(title, rec: Recorder, width=320) -> tuple[list, int, int]:
    """A panel-like picture's parts: the title bar, then the recorded rows; and its size."""
    body, h = _block(rec, PAD, ROW_H + 2 * PAD, width - 2 * PAD)
    height = int(h + ROW_H + 3 * PAD)
    return _title_bar(title, width, height, chevron=True) + body, width, height


def _title_bar(title, width, height, chevron=False) -> list:
    """The background and the header with its title (and a panel's fold chevron)."""
    mid = (ROW_H + PAD) / 2
    parts = [_rect(0, 0, width, height, "back"), _rect(0, 0, width, ROW_H + PAD, "header")]
    return parts + ([_text(PAD, mid, "▾", "dim"), _text(PAD + 16, mid, title)] if chevron else [_text(PAD, mid, title)])


def tree_parts(title, entries, width=560) -> tuple[list, int, int]:
    """A folder tree: ``entries`` are (depth, name, note) rows."""
    rows = []
    for k, (depth, name, note) in enumerate(entries):
        y = ROW_H + PAD + (k + 0.5) * ROW_H
        rows.append(_text(PAD + 20 * depth, y, ("▸ " if name.endswith("/") else "  ") + name))
        if note:
            rows.append(_text(width - PAD, y, _clip(note, width * 0.6), "dim", "end"))
    height = int(ROW_H * (len(entries) + 1) + 2 * PAD)
    return _title_bar(title, width, height) + rows, width, height


# ------------------------------------------------------------------------------- rendering

PX = 0.001  # metres per pixel in the picture's scene


def _rgb(colour):
    h = COLOURS[colour].lstrip("#")
    return tuple((int(h[k:k + 2], 16) / 255.0) ** 2.2 for k in (0, 2, 4)) + (1.0,)  # sRGB → linear


def png_output(scene) -> None:
    """Small, reproducible PNGs: 8-bit RGB, fully compressed, and none of the date, time and other
    metadata Blender writes by default (a rerun then rewrites the same bytes)."""
    settings = scene.render.image_settings
    settings.file_format, settings.color_mode, settings.color_depth, settings.compression = 'PNG', 'RGB', '8', 100
    for name in dir(scene.render):
        if name.startswith("use_stamp_"):
            setattr(scene.render, name, False)


def render_png(parts, width, height, path, scale=1.25):
    """The parts rendered by Blender (a scene of their own; the current one is left as it is)."""
    import bpy

    scene = bpy.data.scenes.new("hoikit panel picture")
    materials = {}

    def material(colour):
        if colour not in materials:
            m = materials[colour] = bpy.data.materials.new(f"panel {colour}")
            m.diffuse_color = _rgb(colour)
        return materials[colour]

    def link(obj, colour, z):
        obj.data.materials.append(material(colour))
        obj.location.z = z
        scene.collection.objects.link(obj)

    for k, part in enumerate(parts):
        z = 0.0001 * k  # later parts in front
        if part[0] == "rect":
            _, x, y, w, h, colour = part
            mesh = bpy.data.meshes.new("rect")
            x0, x1, y0, y1 = x * PX, (x + w) * PX, -y * PX, -(y + h) * PX
            mesh.from_pydata([(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)], [], [(0, 3, 2, 1)])
            link(bpy.data.objects.new("rect", mesh), colour, z)
        elif part[0] == "check":
            _, x, y = part
            link(_text_object("✓", x, y, "middle"), "text", z)
        else:
            _, x, y, text, colour, anchor = part
            link(_text_object(text, x, y, anchor), colour, z)
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    camera.data.type, camera.data.ortho_scale, camera.data.sensor_fit = 'ORTHO', width * PX, 'HORIZONTAL'
    camera.location = (width * PX / 2, -height * PX / 2, 1.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = int(width * scale), int(height * scale)
    scene.render.resolution_percentage = 100
    png_output(scene)
    scene.view_settings.view_transform = 'Standard'
    scene.display.shading.light, scene.display.shading.color_type = 'FLAT', 'MATERIAL'
    scene.display.render_aa = '8'
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True, scene=scene.name)
    for obj in list(scene.collection.objects):
        data = obj.data
        bpy.data.objects.remove(obj)
        if data is not None and data.users == 0:
            (bpy.data.cameras if isinstance(data, bpy.types.Camera) else
             bpy.data.curves if isinstance(data, bpy.types.Curve) else bpy.data.meshes).remove(data)
    for m in materials.values():
        bpy.data.materials.remove(m)
    bpy.data.scenes.remove(scene)


def _text_object(text, x, y, anchor):
    import bpy

    curve = bpy.data.curves.new("text", 'FONT')
    curve.body, curve.size = text, FONT * PX * 1.05
    curve.align_x = {"start": 'LEFT', "middle": 'CENTER', "end": 'RIGHT'}[anchor]
    curve.align_y = 'CENTER'
    obj = bpy.data.objects.new("text", curve)
    obj.location = (x * PX, -y * PX, 0.0)
    return obj
