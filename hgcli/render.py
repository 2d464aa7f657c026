"""A small headless renderer: triangle meshes, points and polylines to a PIL image.

No GPU, no window: a z-buffer rasterizer in numpy. Triangles are rasterized exactly (every
pixel centre inside a triangle's projection is covered), grouped by screen size so the
work is vectorised; points are drawn as round splats and polylines as chains of splats,
all depth-tested together. Shading is flat Lambert from a light near the camera
(two-sided, so open scans look right from either side). Pictures are rendered at
``supersample`` times the size and filtered down.

Usage::

    from hgcli.render import Camera, Mesh, Points, Lines, render_scene
    cam = Camera.look_at(eye=(3, -2, 2), target=(0, 0, 0.7))
    image = render_scene(cam, meshes=[Mesh(v, f, (0.9, 0.5, 0.1))],
                         points=[Points(p, (0, 0, 1), radius_px=2)],
                         lines=[Lines(path, (1, 0, 0), width_px=2)])
    image.save("cell.png")

Coordinates are world metres (z up); colours are RGB floats in [0, 1].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from hgcli.arrays import F64

Colour = tuple[float, float, float]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: ``world2cam`` (4, 4; camera looks along +z, y down), vertical
    field of view ``fov_deg`` and image size in pixels."""

    world2cam: F64
    fov_deg: float = 45.0
    width: int = 900
    height: int = 600

    @staticmethod
    def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0),
                fov_deg: float = 45.0, width: int = 900, height: int = 600) -> Camera:
        """A camera at ``eye`` (3,) looking at ``target`` (3,), ``up`` up in the image."""
        e = np.asarray(eye, float)
        fwd = np.asarray(target, float) - e
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, np.asarray(up, float))
        if np.linalg.norm(right) < 1e-9:
            right = np.cross(fwd, [1.0, 0.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        m = np.eye(4)
        m[:3, :3] = np.stack([right, down, fwd])
        m[:3, 3] = -m[:3, :3] @ e
        return Camera(m, fov_deg, width, height)

    def project(self, points: F64, scale: int = 1) -> tuple[F64, F64]:
        """Pixel coordinates (N, 2) and depth (N,) of world points (N, 3)."""
        return self.project_camera(points @ self.world2cam[:3, :3].T + self.world2cam[:3, 3],
                                   scale)

    def project_camera(self, cam: F64, scale: int = 1) -> tuple[F64, F64]:
        """Pixel coordinates (N, 2) and depth (N,) of camera-frame points (N, 3)."""
        f = 0.5 * self.height * scale / np.tan(np.radians(self.fov_deg) / 2.0)
        z = cam[:, 2]
        zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
        px = np.stack([f * cam[:, 0] / zs + 0.5 * self.width * scale,
                       f * cam[:, 1] / zs + 0.5 * self.height * scale], axis=1)
        return px, z


@dataclass(frozen=True)
class Mesh:
    """Triangles: ``vertices`` (V, 3), ``faces`` (F, 3); ``colour`` one RGB or (F, 3)."""

    vertices: ArrayLike
    faces: ArrayLike
    colour: Colour | ArrayLike = (0.7, 0.7, 0.7)


@dataclass(frozen=True)
class Points:
    """Round splats at ``points`` (N, 3), ``radius_px`` output pixels."""

    points: ArrayLike
    colour: Colour | ArrayLike = (0.1, 0.3, 0.9)
    radius_px: float = 2.0


@dataclass(frozen=True)
class Lines:
    """A polyline through ``points`` (K, 3) (NaN rows break it), ``width_px`` wide."""

    points: ArrayLike
    colour: Colour = (0.9, 0.1, 0.1)
    width_px: float = 2.0


@dataclass
class _Fragments:
    pix: list[NDArray[np.int64]] = field(default_factory=list)
    depth: list[F64] = field(default_factory=list)
    rgb: list[F64] = field(default_factory=list)

    def add(self, pix: NDArray[np.int64], depth: F64, rgb: F64) -> None:
        self.pix.append(pix)
        self.depth.append(depth)
        self.rgb.append(rgb)


def _face_colours(colour: Colour | ArrayLike, n: int) -> F64:
    c = np.asarray(colour, float)
    out: F64 = np.broadcast_to(c, (n, 3)).astype(float) if c.ndim == 1 else c.reshape(n, 3)
    return out


def _rasterize(frag: _Fragments, px: F64, z: F64, tris: NDArray[np.int64], rgb: F64,
               w: int, h: int) -> None:
    """Every pixel centre inside each screen triangle, with interpolated depth."""
    p = px[tris].astype(np.float32)       # (F, 3, 2); float32 halves the memory traffic
    zt = z[tris]
    lo = np.floor(p.min(axis=1) - 0.5).astype(np.int64) + 1
    hi = np.floor(p.max(axis=1) - 0.5).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [w - 1, h - 1])
    size = np.maximum(hi - lo + 1, 0)
    keep = (size[:, 0] > 0) & (size[:, 1] > 0)
    d = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) \
        - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1])
    keep &= np.abs(d) > 1e-12
    span = np.maximum(size[:, 0], size[:, 1])
    bucket = np.ceil(np.log2(np.maximum(span, 1))).astype(np.int64)
    for b in np.unique(bucket[keep]):
        idx = np.flatnonzero(keep & (bucket == b))
        s = 1 << int(b)
        # Bound the pairs per batch so huge close-up triangles do not exhaust memory.
        per = max(1, 4_000_000 // (s * s))
        oy, ox = np.mgrid[0:s, 0:s]
        ox, oy = ox.reshape(-1), oy.reshape(-1)
        for start in range(0, len(idx), per):
            t = idx[start:start + per]
            x = lo[t, 0][:, None] + ox[None]
            y = lo[t, 1][:, None] + oy[None]
            inside = (x <= hi[t, 0][:, None]) & (y <= hi[t, 1][:, None])
            cx, cy = (x + 0.5).astype(np.float32), (y + 0.5).astype(np.float32)
            a, bb, c = p[t, 0], p[t, 1], p[t, 2]
            dd = d[t][:, None].astype(np.float32)
            w1 = ((cx - a[:, 0:1]) * (c[:, 1:2] - a[:, 1:2])
                  - (c[:, 0:1] - a[:, 0:1]) * (cy - a[:, 1:2])) / dd
            w2 = ((bb[:, 0:1] - a[:, 0:1]) * (cy - a[:, 1:2])
                  - (cx - a[:, 0:1]) * (bb[:, 1:2] - a[:, 1:2])) / dd
            w0 = 1.0 - w1 - w2
            inside &= (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
            ti, k = np.nonzero(inside)
            depth = (w0[ti, k] * zt[t[ti], 0] + w1[ti, k] * zt[t[ti], 1]
                     + w2[ti, k] * zt[t[ti], 2])
            frag.add(y[ti, k] * w + x[ti, k], depth, rgb[t[ti]])


def _clip_near(tri: F64, near: float) -> tuple[F64, NDArray[np.int64]]:
    """Clip camera-frame triangles (T, 3, 3) that cross the plane z = near.

    Returns the visible pieces (P, 3, 3) and the index (P,) of the triangle each came
    from: a triangle with one corner behind becomes two, one with two corners behind one.
    """
    behind = tri[:, :, 2] <= near
    count = behind.sum(axis=1)
    out: list[F64] = []
    src: list[NDArray[np.int64]] = []
    for k in (1, 2):
        sel = np.flatnonzero(count == k)
        if len(sel) == 0:
            continue
        # Roll each triangle so its odd corner (the one alone on its side) comes first;
        # rolling keeps the winding.
        odd = np.argmax(behind[sel] if k == 1 else ~behind[sel], axis=1)
        order = (odd[:, None] + np.arange(3)[None]) % 3
        t = np.take_along_axis(tri[sel], order[:, :, None], axis=1)
        a, b, c = t[:, 0], t[:, 1], t[:, 2]

        def cross(p: F64, q: F64) -> F64:
            u = ((near - p[:, 2]) / (q[:, 2] - p[:, 2]))[:, None]
            out_pt: F64 = p + u * (q - p)
            return out_pt

        ab, ac = cross(a, b), cross(a, c)
        if k == 1:   # a behind: the quad b, c, ac, ab
            out += [np.stack([b, c, ac], 1), np.stack([b, ac, ab], 1)]
            src += [sel, sel]
        else:        # b and c behind: the triangle a, ab, ac
            out.append(np.stack([a, ab, ac], 1))
            src.append(sel)
    if not out:
        return np.zeros((0, 3, 3)), np.zeros(0, np.int64)
    return np.concatenate(out), np.concatenate(src)


def _splats(frag: _Fragments, px: F64, z: F64, rgb: F64, radius: float, w: int,
            h: int) -> None:
    r = max(radius, 0.5)
    ri = int(np.ceil(r))
    oy, ox = np.mgrid[-ri:ri + 1, -ri:ri + 1]
    disk = ox ** 2 + oy ** 2 <= r * r + 0.25
    ox, oy = ox[disk], oy[disk]
    cx = np.floor(px[:, 0]).astype(np.int64)[:, None] + ox[None]
    cy = np.floor(px[:, 1]).astype(np.int64)[:, None] + oy[None]
    ok = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
    ti, k = np.nonzero(ok)
    frag.add(cy[ti, k] * w + cx[ti, k], z[ti] - 1e-3, rgb[ti])


def render_scene(camera: Camera, meshes: Sequence[Mesh] = (), points: Sequence[Points] = (),
                 lines: Sequence[Lines] = (), *, background: Colour = (1.0, 1.0, 1.0),
                 supersample: int = 2, ambient: float = 0.35) -> Image.Image:
    """Render meshes, points and polylines seen by ``camera`` into an RGB image."""
    ss = max(1, int(supersample))
    w, h = camera.width * ss, camera.height * ss
    frag = _Fragments()
    light = -camera.world2cam[2, :3] + 0.5 * np.array([0.0, 0.0, 1.0]) \
        - 0.3 * camera.world2cam[0, :3]
    light /= np.linalg.norm(light)
    near = 0.05
    for m in meshes:
        v = np.asarray(m.vertices, float)
        f = np.asarray(m.faces, np.int64)
        if len(f) == 0:
            continue
        px, z = camera.project(v, ss)
        col = _face_colours(m.colour, len(f))
        tri = v[f]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
        shade = ambient + (1.0 - ambient) * np.abs(n @ light)
        behind = z[f] <= near
        front = ~behind.any(axis=1)
        _rasterize(frag, px, z, f[front], (col * shade[:, None])[front], w, h)
        cut = behind.any(axis=1) & ~behind.all(axis=1)
        if np.any(cut):
            # Triangles reaching behind the camera are clipped at the near plane.
            cam = v @ camera.world2cam[:3, :3].T + camera.world2cam[:3, 3]
            pieces, src = _clip_near(cam[f[cut]], near)
            flat = pieces.reshape(-1, 3)
            cpx, cz = camera.project_camera(flat, ss)
            idx = np.arange(len(flat)).reshape(-1, 3)
            _rasterize(frag, cpx, cz, idx, (col * shade[:, None])[cut][src], w, h)
    for pts in points:
        p = np.asarray(pts.points, float).reshape(-1, 3)
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p) == 0:
            continue
        px, z = camera.project(p, ss)
        ok = z > near
        col = _face_colours(pts.colour, len(p))
        _splats(frag, px[ok], z[ok], col[ok], pts.radius_px * ss, w, h)
    for ln in lines:
        p = np.asarray(ln.points, float).reshape(-1, 3)
        a, b = p[:-1], p[1:]
        ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
        if not np.any(ok):
            continue
        pa, za = camera.project(a[ok], ss)
        pb, zb = camera.project(b[ok], ss)
        vis = (za > near) & (zb > near)
        pa, pb, za, zb = pa[vis], pb[vis], za[vis], zb[vis]
        steps = np.maximum(np.ceil(np.linalg.norm(pb - pa, axis=1) * 2.0), 1).astype(np.int64)
        seg = np.repeat(np.arange(len(pa)), steps + 1)
        frac = np.concatenate([np.linspace(0.0, 1.0, s + 1) for s in steps]) if len(steps) \
            else np.zeros(0)
        sp = pa[seg] + frac[:, None] * (pb[seg] - pa[seg])
        sz = za[seg] + frac * (zb[seg] - za[seg])
        col = np.broadcast_to(np.asarray(ln.colour, float), (len(sp), 3))
        _splats(frag, sp, sz, col, ln.width_px * ss / 2.0, w, h)
    img = np.empty((h * w, 3))
    img[:] = background
    if frag.pix:
        pix = np.concatenate(frag.pix)
        depth = np.concatenate(frag.depth)
        rgb = np.concatenate(frag.rgb)
        zbuf = np.full(h * w, np.inf)
        np.minimum.at(zbuf, pix, depth)
        nearest = depth <= zbuf[pix]
        img[pix[nearest]] = rgb[nearest]
    out = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8).reshape(h, w, 3)
    image = Image.fromarray(out, "RGB")
    if ss > 1:
        image = image.resize((camera.width, camera.height), Image.Resampling.LANCZOS)
    return image
