"""The RGB-D sensor model: a pinhole camera on a robot pose casting one ray per pixel into a
scene (:class:`Renderer`, Open3D's ``RaycastingScene``), and what a first-generation Kinect
reports of the exact depth (:class:`NoiseModel`: axial noise, disparity quantization,
missing returns). The model's sources are given in :mod:`rbcdd.synth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh

from rbcdd.errors import ParamError
from rbcdd.synth.scene import Surface, check_range, rot_z

# --------------------------------------------------------------------------------------------
# Sensor


@dataclass(frozen=True)
class Camera:
    """A pinhole depth camera (Kinect-like defaults).

    Attributes
    ----------
    width, height : image size, pixels.
    fx, fy, cx, cy : intrinsics, pixels (pixel centres at integer coordinates).
    min_range_m, max_range_m : depths (along the optical axis) with a return, metres.
    max_incidence_deg : no return where the ray meets the surface further from its normal.
    projector_y_m : body-frame y of the IR projector relative to the camera, metres (the
        Kinect's emitter sits 7.5 cm to the camera's right); points it cannot light return
        nothing. 0 disables these shadows.
    """

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    min_range_m: float = 0.5
    max_range_m: float = 6.0
    max_incidence_deg: float = 80.0
    projector_y_m: float = -0.075

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 10000:
                raise ParamError(f"camera.{name} must be a whole number in [1, 10000]; got {v!r}")
        check_range("camera.fx", self.fx, 1.0, 1e5, "px")
        check_range("camera.fy", self.fy, 1.0, 1e5, "px")
        check_range("camera.cx", self.cx, -1e4, 1e4, "px")
        check_range("camera.cy", self.cy, -1e4, 1e4, "px")
        check_range("camera.min_range_m", self.min_range_m, 0.0, 100.0)
        check_range("camera.max_range_m", self.max_range_m, self.min_range_m, 100.0)
        check_range("camera.max_incidence_deg", self.max_incidence_deg, 0.0, 90.0, "deg")
        check_range("camera.projector_y_m", self.projector_y_m, -1.0, 1.0)

    def half_fov_deg(self) -> tuple[float, float]:
        """(left, right) horizontal half field of view, degrees, to the image's outer edges."""
        left = math.degrees(math.atan((self.cx + 0.5) / self.fx))
        right = math.degrees(math.atan((self.width - 0.5 - self.cx) / self.fx))
        return left, right

    def project(self, points_body: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` as (row, col) floats of body-frame points ``(..., 3)``."""
        p = np.asarray(points_body, dtype=np.float64)
        col = self.cx - self.fx * p[..., 1] / p[..., 0]
        row = self.cy - self.fy * p[..., 2] / p[..., 0]
        return np.stack([row, col], axis=-1)


NOISE_KINDS = ("kinect", "gaussian", "none")


@dataclass(frozen=True)
class NoiseModel:
    """What the sensor does to the exact depth.

    Attributes
    ----------
    kind : "kinect" (axial noise of Nguyen et al. 2012, then disparity quantization of
        Khoshelham and Oude Elberink 2012), "gaussian" (constant ``sigma_m``) or "none" (exact
        depth, no dropouts). The camera's range and incidence limits and its projector shadows
        apply to every kind.
    sigma_m : standard deviation of the "gaussian" kind, metres.
    incidence_term : "kinect" only: add Nguyen et al.'s growth of the axial noise for incidence
        angles beyond 60°.
    baseline_m, focal_px, subpixel_px : the disparity geometry of the quantization: projector to
        camera baseline (m), IR focal length (px), disparity step (px).
    dropout_fraction : share of pixels that return nothing at random ("kinect", "gaussian").
    holes_mean : mean number (Poisson) of small clustered holes per frame.
    hole_radius_px : (min, max) radius of a hole, pixels.
    """

    kind: str = "kinect"
    sigma_m: float = 0.005
    incidence_term: bool = True
    baseline_m: float = 0.075
    focal_px: float = 580.0
    subpixel_px: float = 0.125
    dropout_fraction: float = 0.005
    holes_mean: float = 3.0
    hole_radius_px: tuple[float, float] = (2.0, 6.0)

    def __post_init__(self) -> None:
        if self.kind not in NOISE_KINDS:
            raise ParamError(
                f"noise.kind must be one of {', '.join(NOISE_KINDS)}; got {self.kind!r}"
            )
        check_range("noise.sigma_m", self.sigma_m, 0.0, 1.0)
        check_range("noise.baseline_m", self.baseline_m, 0.001, 1.0)
        check_range("noise.focal_px", self.focal_px, 1.0, 1e5, "px")
        check_range("noise.subpixel_px", self.subpixel_px, 1e-4, 10.0, "px")
        check_range("noise.dropout_fraction", self.dropout_fraction, 0.0, 1.0, "")
        check_range("noise.holes_mean", self.holes_mean, 0.0, 1000.0, "")
        lo, hi = self.hole_radius_px
        check_range("noise.hole_radius_px[0]", lo, 0.0, 1000.0, "px")
        check_range("noise.hole_radius_px[1]", hi, lo, 1000.0, "px")

    def depth_step_m(self, z: np.ndarray | float) -> np.ndarray:
        """Spacing of the quantized depth levels at depth ``z`` (metres): z² q / (f b)."""
        z_a = np.asarray(z, dtype=np.float64)
        return z_a**2 * self.subpixel_px / (self.focal_px * self.baseline_m)


def kinect_axial_sigma(
    z: np.ndarray | float, incidence_rad: np.ndarray | float = 0.0
) -> np.ndarray:
    """Axial (depth) noise standard deviation of a Kinect, metres.

    Nguyen, Izadi and Lovell (2012), "Modeling Kinect sensor noise for improved 3D
    reconstruction and tracking", 3DIMPVT: ``sigma_z = 0.0012 + 0.0019 (z - 0.4)^2`` for
    incidence angles up to 60°, plus ``0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2`` beyond.

    Parameters
    ----------
    z : depth along the optical axis, metres (any shape).
    incidence_rad : angle between the ray and the surface normal, radians (broadcasts with z).

    Returns
    -------
    np.ndarray : sigma, metres, shape of the broadcast inputs.
    """
    z_a = np.asarray(z, dtype=np.float64)
    theta = np.clip(np.asarray(incidence_rad, dtype=np.float64), 0.0, math.pi / 2 - 1e-3)
    base = 0.0012 + 0.0019 * (z_a - 0.4) ** 2
    grazing = 0.0001 / np.sqrt(np.maximum(z_a, 1e-6)) * theta**2 / (math.pi / 2 - theta) ** 2
    return np.where(theta > math.radians(60.0), base + grazing, base)


def quantize_depth(z: np.ndarray, noise: NoiseModel) -> np.ndarray:
    """Snap depths to the nearest level of the disparity grid, metres.

    Khoshelham and Oude Elberink (2012), "Accuracy and resolution of Kinect depth data for
    indoor mapping applications", Sensors 12(2): the sensor measures disparity in steps of
    ``q`` pixels, so depth takes the values ``f b / (k q)`` for whole ``k``; neighbouring
    levels are about ``z² q / (f b)`` apart.

    Parameters
    ----------
    z : depths, metres (any shape; NaN passes through).
    noise : supplies ``focal_px`` (f), ``baseline_m`` (b) and ``subpixel_px`` (q).

    Returns
    -------
    np.ndarray : quantized depths, metres, same shape, float64.
    """
    fbq = noise.focal_px * noise.baseline_m / noise.subpixel_px
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.maximum(np.rint(fbq / np.asarray(z, dtype=np.float64)), 1.0)
        return fbq / k


@dataclass(frozen=True)
class SensorPose:
    """Where the sensor is and how it is turned, in the wall frame.

    Attributes
    ----------
    x, y, z : position, metres (z is the sensor height above the floor).
    heading_deg : yaw, degrees counter-clockwise about +z; body x is (cos, sin, 0) of it when
        level.
    pitch_deg : rotation about body y, degrees; positive looks down (REP-103).
    roll_deg : rotation about body x, degrees; positive lifts the left side.
    """

    x: float
    y: float
    z: float
    heading_deg: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            check_range(f"pose.{name}", getattr(self, name), -1e3, 1e3)
        check_range("pose.heading_deg", self.heading_deg, -360.0, 360.0, "deg")
        check_range("pose.pitch_deg", self.pitch_deg, -90.0, 90.0, "deg")
        check_range("pose.roll_deg", self.roll_deg, -90.0, 90.0, "deg")

    @property
    def position(self) -> np.ndarray:
        """(3,) float, metres, wall frame."""
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    def rotation(self) -> np.ndarray:
        """(3, 3) float: ``R_z(heading) R_y(pitch) R_x(roll)``, body to wall frame."""
        p, r = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        cp, sp, cr, sr = math.cos(p), math.sin(p), math.cos(r), math.sin(r)
        r_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        r_x = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        return rot_z(math.radians(self.heading_deg)) @ r_y @ r_x

    def body_to_world(self, points_body: np.ndarray) -> np.ndarray:
        """Body-frame points ``(..., 3)`` to the wall frame, metres."""
        return np.asarray(points_body, dtype=np.float64) @ self.rotation().T + self.position

    def world_to_body(self, points_world: np.ndarray) -> np.ndarray:
        """Wall-frame points ``(..., 3)`` to the body frame, metres."""
        return (np.asarray(points_world, dtype=np.float64) - self.position) @ self.rotation()


@lru_cache(maxsize=8)
def ray_directions_body(camera: Camera) -> np.ndarray:
    """Per-pixel ray directions in the body frame, scaled to unit optical depth.

    Returns
    -------
    np.ndarray : (H, W, 3) float32, read-only: ``(1, -(col - cx) / fx, -(row - cy) / fy)``, so
        a hit at optical depth z is the point ``z * d``.
    """
    cols = np.arange(camera.width, dtype=np.float64)
    rows = np.arange(camera.height, dtype=np.float64)
    d = np.empty((camera.height, camera.width, 3), dtype=np.float32)
    d[..., 0] = 1.0
    d[..., 1] = (-(cols - camera.cx) / camera.fx)[None, :]
    d[..., 2] = (-(rows - camera.cy) / camera.fy)[:, None]
    d.setflags(write=False)
    return d


@dataclass(frozen=True)
class RayHits:
    """The exact geometry seen by each pixel (before any sensor effect).

    Attributes
    ----------
    depth_m : (H, W) float32, optical depth (body x) of the first hit, metres; NaN for none.
    labels : (H, W) int16, :class:`Surface` id of the surface hit, ``Surface.NONE`` for none.
    cos_incidence : (H, W) float32, cosine of the angle between ray and surface normal.
    normals_world : (H, W, 3) float32, unit normal of the surface hit in the wall frame, turned
        to face the sensor; zero for none.
    """

    depth_m: np.ndarray
    labels: np.ndarray
    cos_incidence: np.ndarray
    normals_world: np.ndarray

    def points_body(self, camera: Camera) -> np.ndarray:
        """(H, W, 3) float32 body-frame points of the exact hits, NaN for none."""
        return (ray_directions_body(camera) * self.depth_m[..., None]).astype(np.float32)


class Renderer:
    """A scene ready for ray casting (build once, render many poses).

    Parameters
    ----------
    mesh : the scene, wall frame, metres (as from :func:`build_scene`); its
        ``face_attributes["semantic"]`` labels the hits when present.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        import open3d as o3d

        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        # kept on self: the tensors share these arrays' memory
        self._vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
        self._faces = np.ascontiguousarray(mesh.faces, dtype=np.uint32)
        self._scene.add_triangles(
            o3d.core.Tensor.from_numpy(self._vertices), o3d.core.Tensor.from_numpy(self._faces)
        )
        semantic = mesh.face_attributes.get("semantic") if mesh.face_attributes else None
        labels = np.zeros(len(mesh.faces), dtype=np.int16) if semantic is None else semantic
        # one extra entry for "no hit", indexed by the invalid primitive id mapped to -1
        self._labels = np.append(np.asarray(labels, dtype=np.int16), np.int16(Surface.NONE))

    def _cast_flat(
        self, camera: Camera, pose: SensorPose
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Flat (N = H W) hits: optical depth (inf for none), primitive id (-1 for none), cosine
        of incidence, the world-frame ray directions (N, 3) and surface normals (N, 3)."""
        d_body = ray_directions_body(camera).reshape(-1, 3)
        d_world = d_body @ pose.rotation().T.astype(np.float32)
        rays = np.empty((len(d_world), 6), dtype=np.float32)
        rays[:, :3] = pose.position
        rays[:, 3:] = d_world
        ans = self._scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays))
        t_hit = ans["t_hit"].numpy()
        hit = np.isfinite(t_hit)
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        prim[~hit] = -1
        normals = ans["primitive_normals"].numpy()
        cos_inc = np.einsum("ij,ij->i", normals, d_world) * _inverse_ray_norms(camera)
        cos_inc[~hit] = 0.0
        return t_hit, prim, np.abs(cos_inc), d_world, normals * -np.sign(cos_inc)[:, None]

    def cast(self, camera: Camera, pose: SensorPose) -> RayHits:
        """Cast one ray per pixel and return the exact hits (no sensor effects).

        Parameters
        ----------
        camera : intrinsics (ranges, incidence limit and projector are not applied here).
        pose : the sensor's pose in the wall frame.

        Returns
        -------
        RayHits : per-pixel depth, surface label and incidence, (H, W) each.
        """
        t_hit, prim, cos_inc, _, normals = self._cast_flat(camera, pose)
        shape = (camera.height, camera.width)
        return RayHits(
            depth_m=np.where(np.isfinite(t_hit), t_hit, np.nan).astype(np.float32).reshape(shape),
            labels=self._labels[prim].reshape(shape),
            cos_incidence=cos_inc.astype(np.float32).reshape(shape),
            normals_world=normals.astype(np.float32).reshape((*shape, 3)),
        )

    def _lit(
        self,
        camera: Camera,
        pose: SensorPose,
        idx: np.ndarray,
        t_hit: np.ndarray,
        d_world: np.ndarray,
    ) -> np.ndarray:
        """The pixels of ``idx`` whose surface point the IR projector lights (no pattern, no
        depth: the shadows beside every depth edge of a structured-light sensor)."""
        if camera.projector_y_m == 0.0 or idx.size == 0:
            return idx
        hits = pose.position.astype(np.float32) + d_world[idx] * t_hit[idx, None]
        projector = pose.body_to_world(np.array([0.0, camera.projector_y_m, 0.0]))
        rays = np.empty((len(idx), 6), dtype=np.float32)
        rays[:, :3] = projector
        rays[:, 3:] = hits - projector.astype(np.float32)
        # t = 1 is the hit itself; stop 2 mm per metre short of it
        occluded = self._scene.test_occlusions(
            self._o3d.core.Tensor.from_numpy(rays), tnear=1e-4, tfar=1.0 - 2e-3
        ).numpy()
        return idx[~occluded.astype(bool)]

    def render(
        self,
        camera: Camera,
        pose: SensorPose,
        noise: NoiseModel,
        rng: np.random.Generator | int | None = None,
    ) -> np.ndarray:
        """Render what the sensor reports: an organized cloud in the body frame.

        The same as :meth:`render_labelled`'s points; see there.
        """
        return self.render_labelled(camera, pose, noise, rng)[0]

    def render_labelled(
        self,
        camera: Camera,
        pose: SensorPose,
        noise: NoiseModel,
        rng: np.random.Generator | int | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render what the sensor reports, with what each return truly is.

        Pixels return nothing where the ray misses, meets the surface beyond
        ``camera.max_incidence_deg``, or hits a point the projector cannot light; the noise
        then perturbs (and for "kinect" quantizes) the optical depth, depths outside the
        camera's range are dropped, and (unless ``noise.kind`` is "none") the random dropouts
        and holes are punched.

        Parameters
        ----------
        camera : intrinsics, range and incidence limits, projector position.
        pose : the sensor's pose in the wall frame.
        noise : the depth noise, quantization and dropout model.
        rng : seed or generator for the noise.

        Returns
        -------
        points : (H, W, 3) float32, metres, body frame; NaN where there is no return.
        labels : (H, W) int16, the :class:`Surface` each return came from; ``Surface.NONE``
            where there is no return.
        hits : (H, W, 3) float32, the exact (noise-free) surface point of each return, metres,
            wall frame; NaN where there is no return.
        """
        gen = np.random.default_rng(rng)
        t_hit, prim, cos_inc, d_world, _ = self._cast_flat(camera, pose)
        cos_limit = math.cos(math.radians(camera.max_incidence_deg))
        idx = np.flatnonzero(np.isfinite(t_hit) & (cos_inc >= cos_limit))
        idx = self._lit(camera, pose, idx, t_hit, d_world)
        z = t_hit[idx].astype(np.float64)
        if noise.kind == "kinect":
            theta = np.arccos(np.clip(cos_inc[idx], 0.0, 1.0)) if noise.incidence_term else 0.0
            sigma = kinect_axial_sigma(z, theta)
            z = quantize_depth(z + sigma * gen.standard_normal(z.shape), noise)
        elif noise.kind == "gaussian":
            z = z + noise.sigma_m * gen.standard_normal(z.shape)
        keep = (z >= camera.min_range_m) & (z <= camera.max_range_m)
        flat = np.full(camera.height * camera.width, np.nan, dtype=np.float32)
        flat[idx[keep]] = z[keep]
        depth = flat.reshape(camera.height, camera.width)
        if noise.kind != "none":
            depth[_dropout_mask(depth.shape, noise, gen)] = np.nan
        returned = np.isfinite(depth.ravel())
        labels = np.where(returned, self._labels[prim], np.int16(Surface.NONE))
        hits = pose.position.astype(np.float32) + d_world * t_hit[:, None]
        hits[~returned] = np.nan
        shape = (camera.height, camera.width)
        return (
            ray_directions_body(camera) * depth[..., None],
            labels.astype(np.int16).reshape(shape),
            hits.astype(np.float32).reshape((*shape, 3)),
        )


@lru_cache(maxsize=8)
def _inverse_ray_norms(camera: Camera) -> np.ndarray:
    d = ray_directions_body(camera).reshape(-1, 3)
    out = (1.0 / np.linalg.norm(d, axis=1)).astype(np.float32)
    out.setflags(write=False)
    return out


def _dropout_mask(
    shape: tuple[int, ...], noise: NoiseModel, rng: np.random.Generator
) -> np.ndarray:
    """(H, W) bool: sparse random dropouts plus a few round holes."""
    mask = rng.random(shape) < noise.dropout_fraction
    n_holes = int(rng.poisson(noise.holes_mean)) if noise.holes_mean > 0 else 0
    if n_holes:
        h, w = shape
        centres = rng.random((n_holes, 2)) * (h, w)
        radii = rng.uniform(noise.hole_radius_px[0], noise.hole_radius_px[1], n_holes)
        for (r0, c0), rad in zip(centres, radii, strict=True):
            lo_r, hi_r = max(0, int(r0 - rad)), min(h, int(r0 + rad) + 1)
            lo_c, hi_c = max(0, int(c0 - rad)), min(w, int(c0 + rad) + 1)
            rr, cc = np.ogrid[lo_r:hi_r, lo_c:hi_c]
            mask[lo_r:hi_r, lo_c:hi_c] |= (rr - r0) ** 2 + (cc - c0) ** 2 <= rad**2
    return mask


def render(
    scene: trimesh.Trimesh | Renderer,
    camera: Camera,
    pose: SensorPose,
    noise: NoiseModel,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """Render one scan of ``scene`` (a mesh, or a prebuilt :class:`Renderer` to reuse).

    Parameters
    ----------
    scene : the scene mesh in the wall frame, or a :class:`Renderer` holding it.
    camera, pose, noise : the sensor, where it is, and what it does to depth.
    rng : seed or generator for the noise.

    Returns
    -------
    np.ndarray : (H, W, 3) float32 organized points, metres, body frame; NaN for no return.
    """
    renderer = scene if isinstance(scene, Renderer) else Renderer(scene)
    return renderer.render(camera, pose, noise, rng)
