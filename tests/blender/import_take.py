"""Run under Blender's Python (``bpy``): import a BVH or glTF file and write every named
bone's head position, per frame, in Blender's world axes (metres, +Z up) to a JSON file.

Usage: python import_take.py FILE NAMES_JSON N_FRAMES FPS OUT_JSON
(NAMES_JSON: a JSON list of bone names; run with bpy on the path.)
"""

import json
import sys

import bpy

path, names, n_frames = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
fps, out = int(sys.argv[4]), sys.argv[5]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps = fps  # the glTF importer turns key times into frames with it
if path.endswith(".bvh"):
    bpy.ops.import_anim.bvh(
        filepath=path, global_scale=1.0, axis_forward="-Z", axis_up="Y", rotate_mode="NATIVE"
    )
    first = 1
else:
    bpy.ops.import_scene.gltf(filepath=path)
    first = 0
armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
scene = bpy.context.scene
frames = []
for frame in range(n_frames):
    scene.frame_set(first + frame)
    bones = armature.pose.bones
    frames.append([list(armature.matrix_world @ bones[name].head) for name in names])
with open(out, "w") as fh:
    json.dump({"frames": frames, "bones": [b.name for b in armature.data.bones]}, fh)
