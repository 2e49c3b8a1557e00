"""A tiny synthetic scene for the line stereo tests: 3D curves drawn into a few cameras."""

from __future__ import annotations

import cv2
import numpy as np

from dynhair.capture.camera import Camera


def make_scene(n_views=5, size=(160, 120), n_curves=14, seed=0, spread_deg=80.0):
    """Cameras on an arc 0.6 m from the origin, curves (wavy strands) in a 6 cm box.

    Returns cameras, images (uint8 RGB), masks (bool), curves (C, K, 3), and the ground-truth
    depth/direction rasterised per view (depth (V, H, W) NaN off the curves, direction
    (V, H, W, 3)).
    """
    rng = np.random.default_rng(seed)
    w, h = size
    angles = np.radians(np.linspace(-spread_deg / 2, spread_deg / 2, n_views))
    cams = [Camera.look_at([0.6 * np.sin(a), -0.6 * np.cos(a), 0.05 * np.sin(3 * a)],
                           [0, 0, 0], [0, 0, 1], w, h, 18.0) for a in angles]
    k = 60
    s = np.linspace(0, 1, k)
    curves = []
    for _ in range(n_curves):
        start = rng.uniform([-0.03, -0.02, -0.03], [0.03, 0.02, 0.03])
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        bend = rng.normal(size=3) * 0.01
        c = start + np.outer(s, d) * 0.05 + np.outer(np.sin(np.pi * s), bend)
        curves.append(c)
    curves = np.stack(curves)
    # each curve's brightness varies along it (so the photometric term has texture)
    shade = 0.55 + 0.4 * np.sin(rng.uniform(0, 6, (n_curves, 1)) + 12 * s[None])
    images, masks, depths, dirs = [], [], [], []
    for cam in cams:
        img = np.full((h, w), 0.15, np.float32)
        zb = np.full((h, w), np.inf, np.float32)
        dd = np.full((h, w, 3), np.nan, np.float32)
        for ci, c in enumerate(curves):
            uv, z = cam.project(c)
            tang = np.gradient(c, axis=0)
            tang /= np.linalg.norm(tang, axis=1, keepdims=True)
            for i in range(k - 1):
                # dense samples along each segment: z-buffered GT depth per pixel
                for f in np.linspace(0, 1, 6):
                    p = uv[i] * (1 - f) + uv[i + 1] * f
                    zz = z[i] * (1 - f) + z[i + 1] * f
                    x, y = int(round(p[0])), int(round(p[1]))
                    if 0 <= x < w and 0 <= y < h and zz < zb[y, x]:
                        zb[y, x] = zz
                        dd[y, x] = tang[i]
                col = float(shade[ci, i])
                p0 = tuple(int(v) for v in np.round(uv[i] * 16))
                p1 = tuple(int(v) for v in np.round(uv[i + 1] * 16))
                cv2.line(img, p0, p1, col, 1, cv2.LINE_AA, shift=4)
        images.append(np.repeat((np.clip(img, 0, 1) * 255).astype(np.uint8)[..., None], 3, 2))
        masks.append(cv2.dilate((np.isfinite(zb)).astype(np.uint8), np.ones((3, 3))) > 0)
        depths.append(np.where(np.isfinite(zb), zb, np.nan))
        dirs.append(dd)
    return cams, images, masks, curves, np.stack(depths), np.stack(dirs)


def write_scene_capture(root, n_views=5, size=(160, 120), seed=0):
    """The scene as a 1-frame capture folder: images, painted masks for every view, a small
    head (icosphere of 1 cm, 10 cm below the curves), identity head motion, GT strands."""
    import trimesh

    from dynhair.capture.format import write_capture_json, write_ground_truth
    from dynhair.capture.head import write_head_motion_json, write_obj, write_scalp_json

    cams, images, masks, curves, _, _ = make_scene(n_views, size, seed=seed)
    root = __import__("pathlib").Path(root)
    views, painted = [], {}
    for i, (cam, img, m) in enumerate(zip(cams, images, masks)):
        name = f"cam{i:02d}"
        (root / "views" / name).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / "views" / name / "0000.png"), img[..., ::-1])
        (root / "masks").mkdir(exist_ok=True)
        cv2.imwrite(str(root / "masks" / f"{name}_0000.png"), m.astype(np.uint8) * 255)
        views.append({"name": name, "camera": cam, "frames": f"views/{name}/%04d.png"})
        painted[name] = {"0": f"masks/{name}_0000.png"}
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.01)
    write_obj(root / "head.obj", np.asarray(sphere.vertices) + [0, 0, -0.1], sphere.faces)
    write_scalp_json(root / "scalp.json", [0])
    write_head_motion_json(root / "head_motion.json", np.eye(3)[None], np.zeros((1, 3)))
    write_ground_truth(root / "gt" / "strands.npz", curves[None].astype(np.float32))
    write_capture_json(root, fps=30.0, num_frames=1, views=views,
                       head={"mesh": "head.obj", "scalp_vertices": "scalp.json"},
                       head_motion="head_motion.json", masks=painted,
                       ground_truth="gt/strands.npz")
    return root, cams, curves


def painted_mask_stage(item, config, ctx, out):
    """Test stand-in for ``hair_masks``: the capture's painted mask of the item."""
    m = ctx.capture().load_mask(item.view, item.frame)
    cv2.imwrite(str(out / "mask.png"), m.astype(np.uint8) * 255)
