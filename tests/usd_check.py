"""Run in its own process (bpy carries its own USD): export a take to USD with hoikit and read the
joints back through UsdSkel's own evaluation. Prints JSON: the largest joint error per frame (m),
the stage's time codes per second, up axis, and the object's largest translation error."""
import json
import sys

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

import hoikit
from hoikit import contact, export


def main(take_path, out, correctives):
    t = contact.read_take(take_path)
    export.export(take_path, out, correctives=correctives == "1")
    stage = Usd.Stage.Open(str(out))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/Scene"))
    cache.Populate(root, Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Scene/Skeleton")))
    model = t.resolve_model()
    _, joints = model.forward(t.poses, transl=t.trans)
    errors, obj_err = [], 0.0
    xform = UsdGeom.Xformable(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Xform)))
    for f in range(t.num_frames):
        world = query.ComputeJointWorldTransforms(UsdGeom.XformCache(f))
        got = np.array([np.array(m)[3, :3] for m in world])
        errors.append(float(np.abs(got - joints[f]).max()))
        m = np.array(xform.ComputeLocalToWorldTransform(f))
        obj_err = max(obj_err, float(np.abs(m[3, :3] - t.object_translations[f]).max()),
                      float(np.abs(m[:3, :3].T - t.object_rotations[f]).max()))
    skinned = UsdSkel.BindingAPI(stage.GetPrimAtPath("/Scene/Body"))
    print(json.dumps({"errors": errors, "fps": stage.GetTimeCodesPerSecond(), "up": str(UsdGeom.GetStageUpAxis(stage)),
                      "object_error": obj_err, "joints": len(query.GetJointOrder()),
                      "blend_shapes": len(skinned.GetBlendShapesAttr().Get() or []),
                      "valid": bool(query)}))


if __name__ == "__main__":
    main(*sys.argv[1:])
