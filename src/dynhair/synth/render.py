"""CPU hair renderer for synthetic captures (numba): images, hair masks, depth, visibility.

:func:`render_frame` draws one view of one frame from world-space arrays:

1. the head mesh into a z-buffer (opaque, one sample per pixel), shaded Lambert + ambient
   with its per-face albedo (:mod:`.shading`), over a studio backdrop;
2. every hair segment as an anti-aliased line whose coverage is the true fibre width
   (thinner than a pixel → one pixel wide and faint, :mod:`.raster`), sorted near to far
   by one O(n) depth sort and composited front to back, hidden where the head is nearer;
3. hair colour from a Marschner-style fibre model (diffuse, a white highlight shifted
   toward the root, a tinted broader secondary highlight, back-lit transmission) with
   self-shadowing from a deep-opacity grid (:mod:`.shadows`);
4. motion blur as the mean of the ``S`` sub-frame renders the caller samples over the
   shutter interval (each also jittered by a sub-pixel offset, which anti-aliases the
   head's edges and the chessboard for free), then sensor noise (read + shot) and sRGB.

It also returns the ground truth a synthetic capture needs: the hair coverage (soft hair
mask), the nearest visible depth, and the head depth; :func:`project_visible` turns them
into per-point visibility for ground-truth 2D motion.

Parallelism: the kernels use numba threads over image tiles, rows or points, and every
result is independent of the thread count (no atomics, no shared accumulators). A frame
is cheap enough (≈ 0.2 s per view at 640×480 with 10k strands and S = 1, one core) that
for a capture the caller should run views (or frames) in parallel processes with
``NUMBA_NUM_THREADS=1`` each: the depth sort and tile binning are serial, and on a busy
machine numba's thread barriers cost more than they gain.

Examples
--------
>>> import numpy as np
>>> from dynhair.capture.camera import Camera
>>> cam = Camera.look_at([0, -0.8, 0], [0, 0, 0], [0, 0, 1], 64, 48, fov_deg=40)
>>> z = np.linspace(0.05, -0.05, 8, dtype=np.float32)
>>> strand = np.stack([np.zeros(8), np.zeros(8), z], axis=1).astype(np.float32)
>>> res = render_frame(cam, strand[None, None], np.zeros((1, 0, 3), np.float32),
...                    np.zeros((0, 3), np.int32), np.zeros((0, 3), np.float32),
...                    np.full((1, 3), 0.3, np.float32), RenderParams(width_scale=100))
>>> res.image.shape, res.image.dtype, round(float(res.hair_coverage[24, 31:33].sum()), 1)
((48, 64, 3), dtype('uint8'), 0.7)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynhair.capture.camera import Camera
from dynhair.geometry import raster
from dynhair.geometry.projection import project_points
from dynhair.geometry.visibility import FIBRE_OPACITY, FIBRE_WIDTH_M, FIBRE_WIDTH_SCALE
from dynhair.synth import shading
from dynhair.synth.shadows import build_shadow_grid


@dataclass(frozen=True)
class Light:
    """A directional light.

    Attributes
    ----------
    direction : (3,) world vector from the scene toward the light (normalised on use).
    color : (3,) linear RGB irradiance.
    """

    direction: tuple
    color: tuple


# Studio lighting: key from the front-left above, fill from the right, rim from behind above.
DEFAULT_LIGHTS = (
    Light((-0.45, -0.65, 0.62), (1.55, 1.5, 1.4)),
    Light((0.8, -0.35, 0.1), (0.5, 0.52, 0.58)),
    Light((0.25, 0.75, 0.6), (0.9, 0.9, 0.95)),
)


@dataclass(frozen=True)
class RenderParams:
    """Everything about the look of a render (defaults: a studio capture of brown hair).

    Attributes
    ----------
    lights : tuple of :class:`Light`.
    ambient : (3,) linear RGB ambient radiance (occluded by the shadow grid).
    hair_width_m : float, fibre width in metres (human hair ≈ 50–100 µm).
    width_scale : float, draw fibres this many times wider (and shadow them accordingly).
        A synthetic groom has fewer strands than a head has hairs (10k–50k against ~100k),
        so the default 3 gives a 10k-strand groom the coverage of ~30k real fibres; the
        drawn fibres stay far thinner than a pixel (0.2 mm ≈ 0.2 px at 0.8 m, f = 800 px)
        and look like hair, not rope. Use 1 for true width with ~100k strands.
    hair_opacity : float in [0, 1], opacity of one fibre.
    diffuse, spec_r, spec_trt, transmit_tt : float, weights of the hair lobes.
    cuticle_shift_deg : float, highlight shift α (R at −α, TRT at +1.5α, TT at +α/2).
    lobe_width_deg : float, longitudinal width βR (TT βR/2, TRT 2βR).
    tt_azimuth_width : float, azimuthal width of the transmission lobe (radians-ish).
    hair_ambient : float, ambient scale on hair.
    hair_extinction : float, share of light a fibre blocks (self-shadowing; 0 = off).
    head_shadow_tau : float, optical depth of the head in the shadow grid (0 = no head shadows).
    shadow_voxel_m : float, shadow grid spacing in metres.
    crease_deg : float, skin normals deviating more than this from the face normal use it.
    backdrop_top, backdrop_bottom : (3,) linear RGB of the backdrop above / below.
    backdrop_texture : float, relative amplitude of the backdrop's low-frequency texture.
    backdrop_seed : int, seeds the texture (the same for every view and frame).
    exposure : float, multiplies linear radiance before the sensor.
    noise_sigma : float, read-noise standard deviation in linear [0, 1] units.
    shot_noise : float, shot-noise gain: variance added = ``shot_noise · radiance``.
    subpixel_jitter : bool, offset each motion-blur sub-sample but the central one by a
        different sub-pixel shift (anti-aliasing of the head and chessboard).
    tile : int, tile size in pixels of the hair compositor.
    """

    lights: tuple = DEFAULT_LIGHTS
    ambient: tuple = (0.16, 0.17, 0.19)
    hair_width_m: float = FIBRE_WIDTH_M
    width_scale: float = FIBRE_WIDTH_SCALE
    hair_opacity: float = FIBRE_OPACITY
    diffuse: float = 0.7
    spec_r: float = 0.2
    spec_trt: float = 0.25
    transmit_tt: float = 0.5
    cuticle_shift_deg: float = 5.0
    lobe_width_deg: float = 6.0
    tt_azimuth_width: float = 0.5
    hair_ambient: float = 1.0
    hair_extinction: float = 0.8
    head_shadow_tau: float = 4.0
    shadow_voxel_m: float = 0.008
    crease_deg: float = 40.0
    backdrop_top: tuple = (0.20, 0.25, 0.23)
    backdrop_bottom: tuple = (0.06, 0.09, 0.08)
    backdrop_texture: float = 0.12
    backdrop_seed: int = 7
    exposure: float = 1.0
    noise_sigma: float = 0.004
    shot_noise: float = 0.002
    subpixel_jitter: bool = True
    tile: int = 64


@dataclass(frozen=True)
class RenderResult:
    """One rendered view of one frame.

    Attributes
    ----------
    image : (H, W, 3) uint8 sRGB.
    hair_coverage : (H, W) float32 in [0, 1], share of the pixel covered by hair, averaged
        over the motion-blur sub-samples (the ground-truth soft hair mask).
    depth : (H, W) float32 metres (camera z), nearest visible surface at the central
        sub-sample: the depth where accumulated hair opacity reaches 0.5, else the head;
        ``inf`` over the backdrop.
    head_depth : (H, W) float32 metres, the head's z-buffer at the central sub-sample
        (``inf`` where no head).
    """

    image: np.ndarray
    hair_coverage: np.ndarray
    depth: np.ndarray
    head_depth: np.ndarray


def strand_colors(n: int, base_rgb=(0.26, 0.13, 0.055), variation: float = 0.3,
                  seed: int = 0) -> np.ndarray:
    """Per-strand hair colours around a base colour.

    Each strand's brightness is scaled by a log-normal factor (σ = ``variation``) and its
    hue shifted a little (a third of that per channel), as in real hair where neighbouring
    fibres differ in melanin.

    Parameters
    ----------
    n : int, number of strands.
    base_rgb : (3,) linear RGB in [0, 1] (the default is medium brown).
    variation : float ≥ 0, relative spread.
    seed : int.

    Returns
    -------
    (n, 3) float32 linear RGB in [0, 1].

    Examples
    --------
    >>> c = strand_colors(1000, seed=1)
    >>> c.shape, bool(c.min() >= 0 and c.max() <= 1)
    ((1000, 3), True)
    """
    base = np.asarray(base_rgb, dtype=np.float64).reshape(3)
    if np.any(base < 0) or np.any(base > 1):
        raise ValueError(f"base_rgb must be linear RGB in [0, 1], got {base.tolist()}")
    if variation < 0:
        raise ValueError(f"variation must be >= 0, got {variation}")
    rng = np.random.default_rng(seed)
    brightness = np.exp(variation * rng.standard_normal((int(n), 1)))
    hue = np.exp(variation / 3 * rng.standard_normal((int(n), 3)))
    return np.clip(base * brightness * hue, 0, 1).astype(np.float32)


def _jitter_offsets(samples: int, enabled: bool) -> np.ndarray:
    """(S, 2) sub-pixel offsets: Halton(2, 3) in [−0.5, 0.5)², zero at the central sample."""
    offsets = np.zeros((samples, 2))
    if not enabled or samples < 2:
        return offsets

    def halton(i, b):
        f, r = 1.0, 0.0
        while i > 0:
            f /= b
            r += f * (i % b)
            i //= b
        return r

    j = 1
    for s in range(samples):
        if s == samples // 2:
            continue
        offsets[s] = halton(j, 2) - 0.5, halton(j, 3) - 0.5
        j += 1
    return offsets


def _check_inputs(camera, strands, head_vertices, head_faces, face_albedo, colors):
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a dynhair.capture.camera.Camera, got {type(camera).__name__}")
    strands = np.asarray(strands, dtype=np.float32)
    if strands.ndim == 3:
        strands = strands[None]
    if strands.ndim != 4 or strands.shape[-1] != 3:
        raise ValueError(f"strands_samples must be (S, N, K, 3) world metres, got shape {strands.shape}")
    samples, n, k = strands.shape[:3]
    if samples < 1:
        raise ValueError("strands_samples needs at least one motion-blur sample (S >= 1)")
    verts = np.asarray(head_vertices, dtype=np.float32)
    if verts.ndim == 2:  # a still head: the same vertices in every sample
        verts = np.repeat(verts[None], samples, axis=0)
    if verts.ndim != 3 or verts.shape[-1] != 3 or verts.shape[0] != samples:
        raise ValueError(f"head_vertices_samples must be (S, V, 3) with S = {samples} like the "
                         f"strands, got shape {verts.shape}")
    faces = np.asarray(head_faces, dtype=np.int64).reshape(-1, 3) if np.size(head_faces) else \
        np.zeros((0, 3), np.int64)
    if len(faces) and (faces.min() < 0 or faces.max() >= verts.shape[1]):
        raise ValueError(f"head_faces index vertices 0..{verts.shape[1] - 1}, "
                         f"got indices {faces.min()}..{faces.max()}")
    albedo = np.asarray(face_albedo, dtype=np.float32).reshape(-1, 3) if np.size(face_albedo) else \
        np.zeros((0, 3), np.float32)
    if len(albedo) != len(faces):
        raise ValueError(f"face_albedo must be (F, 3) with F = {len(faces)} faces, got {albedo.shape}")
    colors = np.asarray(colors, dtype=np.float32)
    if colors.shape != (n, 3):
        raise ValueError(f"strand_colors must be (N, 3) = ({n}, 3) linear RGB, got {colors.shape}")
    if not (np.all(np.isfinite(strands)) and np.all(np.isfinite(verts))):
        raise ValueError("strands_samples and head_vertices_samples must be finite "
                         "(found NaN or inf; check the simulation output)")
    return strands, verts, faces, albedo, colors


def _shade_strands(strands, colors, eye, light_dirs, light_rgb, ambient, grid, params):
    """(N, K, 3) world strands → (N*K, 3) float32 linear radiance of every point."""
    n, k = strands.shape[:2]
    if n == 0 or k < 2:
        return np.zeros((n * k, 3), np.float32)
    pts = strands.reshape(-1, 3)
    tangents = np.gradient(strands, axis=1).reshape(-1, 3)  # root → tip
    tangents /= np.maximum(np.linalg.norm(tangents, axis=1, keepdims=True), 1e-12)
    beta = np.radians(params.lobe_width_deg)
    coeffs = np.array([params.diffuse, params.spec_r, params.transmit_tt, params.spec_trt,
                       np.radians(params.cuticle_shift_deg), beta, beta / 2, beta * 2,
                       params.tt_azimuth_width, params.hair_ambient], np.float64)
    return shading.shade_hair(pts, tangents.astype(np.float32), np.repeat(colors, k, axis=0),
                              eye, light_dirs, light_rgb, grid.sample(pts), ambient, coeffs)


def _backdrop_image(camera: Camera, params: RenderParams) -> np.ndarray:
    """(H, W, 3) float32 backdrop: 5 broad and 5 finer random sinusoids over directions."""
    rng = np.random.default_rng(params.backdrop_seed)
    m = 10
    dirs = rng.standard_normal((m, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    freqs = dirs * np.concatenate([rng.uniform(2, 5, m // 2), rng.uniform(8, 16, m - m // 2)])[:, None]
    amps = (params.backdrop_texture / np.sqrt(m / 2)
            * np.concatenate([np.full(m // 2, 0.7), np.full(m - m // 2, 0.25)]))
    return shading.backdrop(np.linalg.inv(camera.K), camera.R, camera.width, camera.height,
                            np.asarray(params.backdrop_top, np.float64),
                            np.asarray(params.backdrop_bottom, np.float64),
                            freqs, rng.uniform(0, 2 * np.pi, m), amps)


def render_frame(camera: Camera, strands_samples, head_vertices_samples, head_faces, face_albedo,
                 strand_colors, params: RenderParams = RenderParams(), seed: int = 0) -> RenderResult:
    """Render one view of one frame with motion blur, self-shadowed hair and sensor noise.

    Parameters
    ----------
    camera : Camera (OpenCV convention, distortion honoured when projecting vertices).
    strands_samples : (S, N, K, 3) float32 world metres — ``S`` sub-frame samples of ``N``
        strands of ``K`` points (root first) spread over the shutter interval; (N, K, 3)
        means S = 1. ``N = 0`` renders no hair.
    head_vertices_samples : (S, V, 3) float32 world metres (or (V, 3) for a still head).
    head_faces : (F, 3) int vertex indices (F = 0: no head).
    face_albedo : (F, 3) float32 linear RGB per face.
    strand_colors : (N, 3) float32 linear RGB per strand (see :func:`strand_colors`).
    params : RenderParams.
    seed : int, seeds the sensor noise.

    Returns
    -------
    RenderResult — the image, hair coverage averaged over the samples, and the depth and
    head depth of the central sample ``S // 2`` (the frame's own time for odd S).
    """
    strands, verts, faces, albedo, colors = _check_inputs(
        camera, strands_samples, head_vertices_samples, head_faces, face_albedo, strand_colors)
    samples, n, k = strands.shape[:3]
    width, height = camera.width, camera.height
    center = samples // 2
    eye = camera.center.astype(np.float64)
    light_dirs = np.array([l.direction for l in params.lights], np.float64).reshape(-1, 3)
    light_dirs /= np.maximum(np.linalg.norm(light_dirs, axis=1, keepdims=True), 1e-12)
    light_rgb = np.array([l.color for l in params.lights], np.float64).reshape(-1, 3)
    ambient = np.asarray(params.ambient, np.float64)
    fiber_width = params.hair_width_m * params.width_scale

    # Shading is computed once, at the central sample: within one shutter interval the
    # lighting of a point changes far less than its position.
    grid = build_shadow_grid(strands[center], verts[center], faces, light_dirs,
                             hair_width_m=fiber_width, extinction=params.hair_extinction,
                             head_tau=params.head_shadow_tau, voxel_m=params.shadow_voxel_m)
    hair_rgb = _shade_strands(strands[center], colors, eye, light_dirs, light_rgb, ambient,
                              grid, params)
    background = _backdrop_image(camera, params)

    K = camera.K.astype(np.float64)
    focal = 0.5 * (K[0, 0] + K[1, 1])
    offsets = _jitter_offsets(samples, params.subpixel_jitter)
    crease_cos = float(np.cos(np.radians(params.crease_deg)))
    accum = np.zeros((height, width, 3), np.float32)
    coverage = np.zeros((height, width), np.float32)
    depth = head_depth = None
    for s in range(samples):
        du, dv = offsets[s]
        base = background.copy()
        if len(faces):
            uv_v, z_v = project_points(verts[s], camera.R, camera.t, K, camera.dist, du, dv)
            zbuf, face_id, bary = raster.rasterize_triangles(uv_v, z_v, faces, width, height)
            vn, fn = shading.vertex_normals(verts[s], faces)
            shading.shade_head(face_id, bary, verts[s], vn, fn, faces, albedo, eye, light_dirs,
                               light_rgb, ambient, grid.values, grid.origin, grid.spacing,
                               crease_cos, base)
        else:
            zbuf = np.full((height, width), np.inf, np.float32)
        uv_h, z_h = project_points(strands[s].reshape(-1, 3), camera.R, camera.t, K,
                                          camera.dist, du, dv)
        rad, trans, hair_depth = raster.composite_segments(
            uv_h, z_h, hair_rgb, n, k, zbuf, fiber_width * focal, params.hair_opacity,
            record_depth=(s == center), tile=params.tile)
        raster.accumulate_sample(accum, coverage, rad, trans, base)
        if s == center:
            head_depth = zbuf
            depth = np.minimum(hair_depth, zbuf)
    linear = accum * np.float32(params.exposure / samples)
    noise = np.random.default_rng(seed).standard_normal(linear.shape, dtype=np.float32)
    image = shading.sensor(linear, noise, np.float32(params.noise_sigma),
                           np.float32(params.shot_noise), shading.SRGB_LUT)
    return RenderResult(image=image, hair_coverage=np.clip(coverage / samples, 0.0, 1.0),
                        depth=depth, head_depth=head_depth)
