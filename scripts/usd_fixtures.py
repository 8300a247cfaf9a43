#!/usr/bin/env python3
"""Writes the USD test fixtures of crates/dms-cli/tests/data/usd/ with Pixar's usd-core.

    python3 -m venv /tmp/usd && /tmp/usd/bin/pip install usd-core
    /tmp/usd/bin/python scripts/usd_fixtures.py

wave.usda / wave.usdc / wave.usdz: one UsdGeomMesh /World/Wave, a 5 x 4 grid of quads whose
`points` are time-sampled at time codes 1..12 (timeCodesPerSecond 24), with face-varying
`primvars:st` (the right half of the grid has its own UVs: a seam), two GeomSubsets of family
materialBind (`Skin`: the first row of quads, `Cloth`: the last; the middle row has none), and a
second, static mesh /World/Ground (so that a reader must choose). The points are a travelling wave, rounded to
f32 by USD itself.
"""
import math
import os
import sys

from pxr import Gf, Sdf, Usd, UsdGeom, Vt

out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "crates", "dms-cli", "tests", "data", "usd")
W, H, FRAMES = 5, 4, 12


def build(path):
    stage = Usd.Stage.CreateNew(path)
    stage.SetTimeCodesPerSecond(24)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(FRAMES)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/World/Wave")
    counts, indices, st = [], [], []
    for y in range(H - 1):
        for x in range(W - 1):
            quad = [y * W + x, y * W + x + 1, (y + 1) * W + x + 1, (y + 1) * W + x]
            counts.append(4)
            indices.extend(quad)
            for v in quad:
                u = (v % W) / (W - 1)
                # The right half: its own UVs, shifted (a seam down the middle column).
                st.append(Gf.Vec2f(u * 0.5 + (0.5 if x >= 2 else 0.0), (v // W) / (H - 1)))
    mesh.CreateFaceVertexCountsAttr(counts)
    mesh.CreateFaceVertexIndicesAttr(indices)
    points = mesh.CreatePointsAttr()
    for f in range(1, FRAMES + 1):
        pts = [Gf.Vec3f(v % W, math.sin(0.7 * (v % W) + 0.4 * f) * 0.3, v // W) for v in range(W * H)]
        points.Set(Vt.Vec3fArray(pts), Usd.TimeCode(f))
    primvar = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    primvar.Set(Vt.Vec2fArray(st))
    quads = (W - 1) * (H - 1)
    UsdGeom.Subset.CreateGeomSubset(mesh, "Skin", UsdGeom.Tokens.face, list(range(W - 1)), "materialBind")
    UsdGeom.Subset.CreateGeomSubset(mesh, "Cloth", UsdGeom.Tokens.face, list(range(quads - (W - 1), quads)), "materialBind")
    ground = UsdGeom.Mesh.Define(stage, "/World/Ground")
    ground.CreateFaceVertexCountsAttr([3])
    ground.CreateFaceVertexIndicesAttr([0, 1, 2])
    ground.CreatePointsAttr([Gf.Vec3f(0, -1, 0), Gf.Vec3f(4, -1, 0), Gf.Vec3f(0, -1, 3)])
    stage.GetRootLayer().Save()
    return stage


def main():
    os.makedirs(out, exist_ok=True)
    build(os.path.join(out, "wave.usda"))
    build(os.path.join(out, "wave.usdc"))
    # .usdz: the crate file in a zip archive.
    from pxr import UsdUtils
    UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(os.path.join(out, "wave.usdc")), os.path.join(out, "wave.usdz"))
    print("wrote", ", ".join(sorted(os.listdir(out))), file=sys.stderr)


if __name__ == "__main__":
    main()
