"""Back-projection of a depth frame to a world point cloud inside a region of interest.

The camera frame is right-handed pinhole: x right, y down, z forward (the depth). A pixel
``(u, v)`` with depth ``d`` [m] back-projects to ``X = (u - cx) d / fx``, ``Y = (v - cy) d / fy``,
``Z = d`` and then to the world by ``T_world_camera @ [X, Y, Z, 1]``.

The region of interest (ROI) is an image box ``(u0, u1, v0, v1)`` (half-open, pixels). With the
container's pose known it is the bounding box of the projected cylinder (radius + margin, from
just below the bottom to just above the rim): the fast path, a few thousand pixels instead of
the whole frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import DataError

__all__ = ["Intrinsics", "Cloud", "project_points", "cylinder_box", "back_project", "full_box"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics.

    Attributes
    ----------
    fx, fy : float
        Focal lengths [px].
    cx, cy : float
        Principal point [px].
    width, height : int
        Image size [px]; 0 when unknown (then taken from the depth frame).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or (name in ("fx", "fy") and v <= 0):
                raise DataError(f"intrinsic {name} must be a {'positive ' if name in ('fx', 'fy') else ''}"
                                f"finite number, got {v!r}")


@dataclass(frozen=True)
class Cloud:
    """A world point cloud with the pixels it came from.

    Attributes
    ----------
    points : (M, 3) ndarray
        World coordinates [m].
    u, v : (M,) ndarray of int
        Pixel column and row of every point.
    box : tuple of int
        The ROI ``(u0, u1, v0, v1)`` the points were taken from.
    """

    points: np.ndarray
    u: np.ndarray
    v: np.ndarray
    box: tuple[int, int, int, int]

    def __len__(self) -> int:
        return len(self.points)


def _check_pose(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise DataError(f"{name} must be a (4, 4) matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise DataError(f"{name} holds non-finite values")
    return T


def project_points(points: np.ndarray, T_world_camera: np.ndarray, intr: Intrinsics
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points into the image.

    Parameters
    ----------
    points : (M, 3) array_like
        World points [m].
    T_world_camera : (4, 4) array_like
        Camera pose in the world.
    intr : Intrinsics

    Returns
    -------
    u, v : (M,) ndarray
        Pixel coordinates [px] (sub-pixel; NaN behind the camera).
    z : (M,) ndarray
        Depth along the optical axis [m].
    """
    T = _check_pose(T_world_camera, "T_world_camera")
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    R, t = T[:3, :3], T[:3, 3]
    pc = (p - t) @ R  # R^T (p - t), row-wise
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        zz = np.where(z > 1e-9, z, np.nan)
        u = intr.fx * pc[:, 0] / zz + intr.cx
        v = intr.fy * pc[:, 1] / zz + intr.cy
    return u, v, z


def full_box(shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """The ROI of the whole frame of ``shape = (H, W)``."""
    return 0, int(shape[1]), 0, int(shape[0])


def cylinder_box(T_world_camera: np.ndarray, T_world_container: np.ndarray, intr: Intrinsics,
                 shape: tuple[int, int], radius: float, height: float | None = None,
                 margin: float = 0.015, samples: int = 24) -> tuple[int, int, int, int]:
    """Image box of the container's cylinder, enlarged by ``margin``.

    Parameters
    ----------
    T_world_camera, T_world_container : (4, 4) array_like
        Camera and container poses in the world; the container's axis is its frame's z, the
        origin at the bottom centre.
    intr : Intrinsics
    shape : (H, W)
        Image size [px].
    radius : float
        Container radius [m].
    height : float, optional
        Container height [m]; ``2.5 * radius`` when unknown.
    margin : float
        Added to the radius, below the bottom and above the rim [m].
    samples : int
        Points per circle of the sampled cylinder.

    Returns
    -------
    (u0, u1, v0, v1) : tuple of int
        Half-open pixel box, clipped to the image; the whole frame if the cylinder is partly
        behind the camera.
    """
    Tc = _check_pose(T_world_container, "T_world_container")
    h = float(height) if height is not None else 2.5 * float(radius)
    phi = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    r = float(radius) + margin
    ring = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    pts = np.concatenate([np.column_stack([ring, np.full(samples, z)]) for z in (-margin, h + margin)])
    world = pts @ Tc[:3, :3].T + Tc[:3, 3]
    u, v, z = project_points(world, T_world_camera, intr)
    H, W = int(shape[0]), int(shape[1])
    if np.any(~np.isfinite(u)) or np.any(z <= 0.05):
        return full_box(shape)
    u0 = int(np.clip(np.floor(u.min()), 0, W))
    u1 = int(np.clip(np.ceil(u.max()) + 1, 0, W))
    v0 = int(np.clip(np.floor(v.min()), 0, H))
    v1 = int(np.clip(np.ceil(v.max()) + 1, 0, H))
    return u0, u1, v0, v1


def back_project(depth: np.ndarray, intr: Intrinsics, T_world_camera: np.ndarray,
                 box: tuple[int, int, int, int] | None = None, depth_scale: float = 1e-3,
                 min_depth: float = 0.05, max_depth: float = 10.0) -> Cloud:
    """Back-project the valid pixels of a depth frame inside ``box`` to world points.

    Parameters
    ----------
    depth : (H, W) array_like
        Depth frame; ``uint16`` millimetres by default (0 = no return).
    intr : Intrinsics
    T_world_camera : (4, 4) array_like
        Camera pose in the world.
    box : (u0, u1, v0, v1), optional
        Half-open pixel box; the whole frame by default.
    depth_scale : float
        Metres per depth unit [m].
    min_depth, max_depth : float
        Depths outside this range [m] are treated as no return.

    Returns
    -------
    Cloud
    """
    T = _check_pose(T_world_camera, "T_world_camera")
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise DataError(f"a depth frame must be 2-D, got shape {depth.shape}")
    u0, u1, v0, v1 = box if box is not None else full_box(depth.shape)
    sub = depth[v0:v1, u0:u1]
    d = sub.astype(np.float64) * depth_scale
    mask = (d > min_depth) & (d < max_depth)
    vv, uu = np.nonzero(mask)
    d = d[vv, uu]
    xs = (np.arange(u0, u1, dtype=np.float64) - intr.cx) / intr.fx
    ys = (np.arange(v0, v1, dtype=np.float64) - intr.cy) / intr.fy
    cam = np.empty((d.size, 3))
    cam[:, 0] = xs[uu] * d
    cam[:, 1] = ys[vv] * d
    cam[:, 2] = d
    pts = cam @ T[:3, :3].T + T[:3, 3]
    return Cloud(pts, uu + u0, vv + v0, (u0, u1, v0, v1))


def polygon_area(u: np.ndarray, v: np.ndarray) -> float:
    """Area of a closed polygon given by its vertices (shoelace formula) [px^2]."""
    return 0.5 * abs(float(np.dot(u, np.roll(v, -1)) - np.dot(v, np.roll(u, -1))))


def expected_disc_pixels(center_xy: np.ndarray, radius: float, normal: np.ndarray, z0: float,
                         T_world_camera: np.ndarray, intr: Intrinsics, samples: int = 64) -> float:
    """Number of pixels the surface patch within ``radius`` of the axis covers in the image.

    Parameters
    ----------
    center_xy : (2,) array_like
        The container's axis in the world x-y plane [m].
    radius : float
        Radius of the patch around the axis [m].
    normal : (3,) array_like
        Unit normal of the liquid plane (z component > 0).
    z0 : float
        Height of the plane on the axis [m].
    T_world_camera : (4, 4) array_like
    intr : Intrinsics

    Returns
    -------
    float
        Projected area of the patch [px], i.e. the expected number of returns if nothing hides it.
    """
    n = np.asarray(normal, dtype=float)
    c = np.asarray(center_xy, dtype=float)
    phi = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    dx, dy = radius * np.cos(phi), radius * np.sin(phi)
    z = z0 - (n[0] * dx + n[1] * dy) / n[2]
    u, v, depth = project_points(np.column_stack([c[0] + dx, c[1] + dy, z]), T_world_camera, intr)
    if np.any(~np.isfinite(u)):
        return float("nan")
    return polygon_area(u, v)


__all__ += ["polygon_area", "expected_disc_pixels"]
