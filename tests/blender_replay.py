"""Run inside Blender: import a GLB and write what its animation shows at given times.

    blender --background --factory-startup --python tests/blender_replay.py -- IN.glb OUT.json T...

For every time (seconds from the animation's start) it writes the visible mesh objects'
vertices in world space, after shape keys and node animation, back in glTF's Y-up axes, so
that a test outside Blender can compare them with ``frame_at``.
"""

import json
import sys

import numpy

# Debian's Blender 3.4 importer still uses numpy.bool, which numpy 1.24 removed.
if "bool" not in vars(numpy):
    numpy.bool = bool

import bpy  # noqa: E402

glb, out, *times = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
scene = bpy.context.scene
fps = scene.render.fps / scene.render.fps_base
meshes = [o for o in scene.objects if o.type == "MESH"]
shown = []
for t in map(float, times):
    frame = t * fps
    scene.frame_set(int(frame), subframe=frame - int(frame))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    visible = {}
    for obj in meshes:
        evaluated = obj.evaluated_get(depsgraph)
        if min(evaluated.matrix_world.to_scale()) < 0.5:   # a frame hidden by a zero scale
            continue
        mesh = evaluated.to_mesh()
        world = evaluated.matrix_world
        # Blender is Z up; the importer maps glTF (x, y, z) to (x, -z, y).
        visible[obj.name] = [[v[0], v[2], -v[1]] for v in (world @ p.co for p in mesh.vertices)]
        evaluated.to_mesh_clear()
    shown.append(visible)
keys = {o.name: len(o.data.shape_keys.key_blocks) for o in meshes if o.data.shape_keys}
actions = {a.name: list(a.frame_range) for a in bpy.data.actions}
with open(out, "w") as f:
    json.dump({"fps": fps, "shape_keys": keys, "actions": actions, "shown": shown}, f)
