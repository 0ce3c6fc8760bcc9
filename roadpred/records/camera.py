"""The pinhole camera model: intrinsics, mounting on the ego vehicle, projections, calib.json.

This is the one camera model of the project. The renderer uses it to place the pyrender camera, and the
estimation pipeline uses it to map pixels to the road, so it imports nothing from ``roadpred.world`` or
``roadpred.scene``: numpy only.

Conventions
-----------
World frame
    Local ENU [m]: x east, y north, z up.
Ego frame
    Origin at the rear axle on the ground, x forward, y left, z up [m]. The ego pose in the world is
    ``EgoPose(x_m, y_m, z_m, heading_rad, pitch_rad, roll_rad)``; its rotation is
    ``Rz(heading) @ Ry(pitch) @ Rx(roll)`` (ego axes expressed in world axes), heading counter-clockwise
    from east. All angles are right-handed, so following ISO 8855 a positive pitch is nose *down* and a
    positive roll is the right side down.
Camera frame
    OpenCV: x right, y down, z forward (the optical axis) [m]. ``depth`` is the z coordinate in this
    frame, which is also what pyrender's depth buffer holds.
Camera mounting
    The optical centre sits at ``(mount_x_m, mount_y_m, mount_height_m)`` in the ego frame. The
    orientation is ``Rz(yaw) @ Ry(pitch) @ Rx(roll) @ B`` (camera axes in ego axes), ``B`` the
    zero-angle mounting (camera z = ego x, camera x = -ego y, camera y = -ego z). So
    ``pitch_deg > 0`` tilts the camera *down* (right-handed about ego y, the same sign as the vehicle
    pitch), ``yaw_deg > 0`` turns it to the left and ``roll_deg > 0`` turns it about the optical axis
    with the right side of the image going down (right-handed about ego x).
Pixels
    ``(u, v)`` [px], u to the right, v down, the *centre* of the top-left pixel at ``(0, 0)`` (OpenCV),
    so the image covers ``[-0.5, width - 0.5) x [-0.5, height - 0.5)``. pyrender (OpenGL window
    coordinates) puts that pixel centre at ``(0.5, 0.5)``; :func:`pyrender_intrinsics` adds that half
    pixel so both agree.
OpenGL camera
    pyrender's camera looks down its -z axis with y up and x right: its pose is the OpenCV camera pose
    times ``diag(1, -1, -1, 1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

_MOUNT_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# OpenCV camera axes -> OpenGL camera axes (y up, looking down -z).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def _rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a finite number, got the boolean {value!r}")
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be a finite number, got {number!r}")
    return number


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be a positive integer number of pixels, got {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be a positive integer number of pixels, got {value}")
    return int(value)


def _points(name: str, points: object, dim: int) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got shape {array.shape}")
    return array


class EgoPose(NamedTuple):
    """The ego frame in the world (ENU) frame.

    ``x_m, y_m, z_m`` [m] locate the ego origin (rear axle on the ground); ``heading_rad`` is
    counter-clockwise from east; ``pitch_rad`` (> 0 nose down) and ``roll_rad`` (> 0 right side down)
    are right-handed about the ego y and x axes. A plain tuple of 4 to 6 numbers is accepted wherever an
    ``EgoPose`` is.
    """

    x_m: float
    y_m: float
    z_m: float
    heading_rad: float
    pitch_rad: float = 0.0
    roll_rad: float = 0.0


def as_ego_pose(ego_pose: EgoPose | tuple[float, ...] | np.ndarray) -> EgoPose:
    """Validate ``ego_pose`` (an :class:`EgoPose` or 4 to 6 numbers) and return it as an EgoPose."""
    try:
        values = tuple(np.asarray(ego_pose, dtype=float).ravel())
    except (TypeError, ValueError):
        raise ValueError(f"ego_pose must be 4 to 6 finite numbers, got {ego_pose!r}") from None
    if not 4 <= len(values) <= 6:
        raise ValueError(
            "ego_pose must be (x_m, y_m, z_m, heading_rad[, pitch_rad[, roll_rad]]): 4 to 6 numbers, "
            f"got {len(values)}"
        )
    names = EgoPose._fields
    return EgoPose(*(_finite(f"ego_pose.{n}", v) for n, v in zip(names, values, strict=False)))


def ego_to_world_matrix(ego_pose: EgoPose | tuple[float, ...]) -> np.ndarray:
    """The (4, 4) homogeneous transform taking ego coordinates [m] to world (ENU) coordinates [m]."""
    pose = as_ego_pose(ego_pose)
    matrix = np.eye(4)
    matrix[:3, :3] = _rot_z(pose.heading_rad) @ _rot_y(pose.pitch_rad) @ _rot_x(pose.roll_rad)
    matrix[:3, 3] = (pose.x_m, pose.y_m, pose.z_m)
    return matrix


def world_to_ego(points_world: np.ndarray, ego_pose: EgoPose | tuple[float, ...]) -> np.ndarray:
    """Express world points in the ego frame.

    Parameters
    ----------
    points_world : (N, 3) float [m]
        Points in the world (ENU) frame.
    ego_pose : EgoPose or 4 to 6 numbers
        The ego pose in the world.

    Returns
    -------
    points_ego : (N, 3) float [m]
    """
    points = _points("points_world", points_world, 3)
    matrix = ego_to_world_matrix(ego_pose)
    return (points - matrix[:3, 3]) @ matrix[:3, :3]


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera (no distortion) rigidly mounted on the ego vehicle.

    Build it from a field of view with :meth:`from_hfov` (the default is 640x480 px, 48 deg horizontal
    FOV, square pixels, principal point at the image centre). The conventions are in the module
    docstring; the projections are the module functions, which the methods call.

    Parameters
    ----------
    width_px, height_px : int [px]
        Image size, > 0.
    fx, fy : float [px]
        Focal lengths, > 0.
    cx, cy : float [px]
        Principal point (pixel-centre convention: the image centre is ``((w - 1) / 2, (h - 1) / 2)``).
    mount_x_m, mount_y_m, mount_height_m : float [m]
        Optical centre in the ego frame; the height must be > 0 (above the ground).
    pitch_deg : float [deg]
        Downward tilt, > 0 looks down; within (-90, 90).
    yaw_deg : float [deg]
        Left turn, > 0 looks left; within [-180, 180].
    roll_deg : float [deg]
        Rotation about the optical axis, > 0 right side down; within (-90, 90).
    """

    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    mount_x_m: float = 1.6
    mount_y_m: float = 0.0
    mount_height_m: float = 1.3
    pitch_deg: float = 1.5
    yaw_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "width_px", _positive_int("width_px", self.width_px))
        set_(self, "height_px", _positive_int("height_px", self.height_px))
        for name in ("fx", "fy", "cx", "cy", "mount_x_m", "mount_y_m", "mount_height_m",
                     "pitch_deg", "yaw_deg", "roll_deg"):
            set_(self, name, _finite(name, getattr(self, name)))
        for name in ("fx", "fy"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be a focal length > 0 px, got {getattr(self, name)}")
        if self.mount_height_m <= 0.0:
            raise ValueError(
                f"mount_height_m must be > 0 m (the camera above the ground), got {self.mount_height_m}"
            )
        if not -90.0 < self.pitch_deg < 90.0:
            raise ValueError(f"pitch_deg must be within (-90, 90) degrees, got {self.pitch_deg}")
        if not -180.0 <= self.yaw_deg <= 180.0:
            raise ValueError(f"yaw_deg must be within [-180, 180] degrees, got {self.yaw_deg}")
        if not -90.0 < self.roll_deg < 90.0:
            raise ValueError(f"roll_deg must be within (-90, 90) degrees, got {self.roll_deg}")

    @classmethod
    def from_hfov(
        cls,
        hfov_deg: float = 48.0,
        width_px: int = 640,
        height_px: int = 480,
        *,
        mount_x_m: float = 1.6,
        mount_y_m: float = 0.0,
        mount_height_m: float = 1.3,
        pitch_deg: float = 1.5,
        yaw_deg: float = 0.0,
        roll_deg: float = 0.0,
    ) -> CameraModel:
        """A camera with square pixels and the principal point at the image centre.

        ``hfov_deg`` [deg], within (0, 180), spans the full image width (pixel edges ``-0.5`` to
        ``width_px - 0.5``), so ``fx = fy = width_px / 2 / tan(hfov / 2)``.
        """
        hfov = _finite("hfov_deg", hfov_deg)
        if not 0.0 < hfov < 180.0:
            raise ValueError(f"hfov_deg must be within (0, 180) degrees exclusive, got {hfov}")
        width = _positive_int("width_px", width_px)
        height = _positive_int("height_px", height_px)
        focal = width / 2.0 / math.tan(math.radians(hfov) / 2.0)
        return cls(
            width_px=width, height_px=height, fx=focal, fy=focal,
            cx=(width - 1) / 2.0, cy=(height - 1) / 2.0,
            mount_x_m=mount_x_m, mount_y_m=mount_y_m, mount_height_m=mount_height_m,
            pitch_deg=pitch_deg, yaw_deg=yaw_deg, roll_deg=roll_deg,
        )

    # Derived values (properties, never stored).
    @property
    def image_size(self) -> tuple[int, int]:
        """``(width_px, height_px)``."""
        return self.width_px, self.height_px

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view [deg] (from the principal point to both image edges)."""
        left = math.atan((self.cx + 0.5) / self.fx)
        right = math.atan((self.width_px - 0.5 - self.cx) / self.fx)
        return math.degrees(left + right)

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view [deg]."""
        top = math.atan((self.cy + 0.5) / self.fy)
        bottom = math.atan((self.height_px - 0.5 - self.cy) / self.fy)
        return math.degrees(top + bottom)

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the textbook name of the intrinsic matrix
        """The (3, 3) intrinsic matrix [px]; see :func:`intrinsic_matrix`."""
        return intrinsic_matrix(self)

    # Thin wrappers over the module functions.
    def ego_to_pixel(self, points_ego: np.ndarray) -> Projection:
        """See :func:`ego_to_pixel`."""
        return ego_to_pixel(self, points_ego)

    def world_to_pixel(self, points_world: np.ndarray, ego_pose: EgoPose | tuple[float, ...]) -> Projection:
        """See :func:`world_to_pixel`."""
        return world_to_pixel(self, points_world, ego_pose)

    def pixel_to_ground(self, pixels: np.ndarray, ground_z_m: float = 0.0) -> GroundHits:
        """See :func:`pixel_to_ground`."""
        return pixel_to_ground(self, pixels, ground_z_m)

    def horizon_row(self, u_px: float | np.ndarray | None = None) -> float | np.ndarray:
        """See :func:`horizon_row`."""
        return horizon_row(self, u_px)

    def opengl_pose(self, ego_pose: EgoPose | tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
        """See :func:`opengl_camera_pose`."""
        return opengl_camera_pose(self, ego_pose)

    def pyrender_intrinsics(self, znear_m: float = 0.1, zfar_m: float = 1000.0) -> dict[str, float]:
        """See :func:`pyrender_intrinsics`."""
        return pyrender_intrinsics(self, znear_m, zfar_m)


class Projection(NamedTuple):
    """Result of projecting N points.

    pixels : (N, 2) float [px]
        ``(u, v)``; NaN where the point is not in front of the camera (depth <= 0).
    depth_m : (N,) float [m]
        z in the camera frame (negative behind the camera).
    valid : (N,) bool
        In front of the camera and inside the image.
    """

    pixels: np.ndarray
    depth_m: np.ndarray
    valid: np.ndarray


class GroundHits(NamedTuple):
    """Result of intersecting N pixel rays with the ground plane.

    points_ego : (N, 3) float [m]
        The intersection in the ego frame; NaN where ``valid`` is False.
    valid : (N,) bool
        The ray meets the plane in front of the camera.
    """

    points_ego: np.ndarray
    valid: np.ndarray


def intrinsic_matrix(camera: CameraModel) -> np.ndarray:
    """The (3, 3) intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px]."""
    return np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]])


def camera_to_ego_rotation(camera: CameraModel) -> np.ndarray:
    """The (3, 3) rotation whose columns are the camera x, y, z axes in ego coordinates."""
    mount = (
        _rot_z(math.radians(camera.yaw_deg))
        @ _rot_y(math.radians(camera.pitch_deg))
        @ _rot_x(math.radians(camera.roll_deg))
    )
    return mount @ _MOUNT_BASE


def ego_to_camera_rotation(camera: CameraModel) -> np.ndarray:
    """The (3, 3) rotation R with ``p_cam = R @ p_ego + t`` (see :func:`ego_to_camera_translation`)."""
    return camera_to_ego_rotation(camera).T


def camera_position_ego(camera: CameraModel) -> np.ndarray:
    """The (3,) optical centre in the ego frame [m]."""
    return np.array([camera.mount_x_m, camera.mount_y_m, camera.mount_height_m])


def ego_to_camera_translation(camera: CameraModel) -> np.ndarray:
    """The (3,) translation t [m] with ``p_cam = R @ p_ego + t``; ``t = -R @ camera_position_ego``."""
    return -ego_to_camera_rotation(camera) @ camera_position_ego(camera)


def ego_to_camera_matrix(camera: CameraModel) -> np.ndarray:
    """The (4, 4) homogeneous transform taking ego coordinates to OpenCV camera coordinates [m]."""
    matrix = np.eye(4)
    matrix[:3, :3] = ego_to_camera_rotation(camera)
    matrix[:3, 3] = ego_to_camera_translation(camera)
    return matrix


def ego_to_camera(camera: CameraModel, points_ego: np.ndarray) -> np.ndarray:
    """Express ego points in the OpenCV camera frame.

    Parameters
    ----------
    points_ego : (N, 3) float [m]

    Returns
    -------
    points_cam : (N, 3) float [m]
    """
    points = _points("points_ego", points_ego, 3)
    return points @ ego_to_camera_rotation(camera).T + ego_to_camera_translation(camera)


def camera_to_pixel(camera: CameraModel, points_cam: np.ndarray) -> Projection:
    """Project points given in the OpenCV camera frame.

    Parameters
    ----------
    points_cam : (N, 3) float [m]

    Returns
    -------
    Projection
        ``pixels`` (N, 2) [px], ``depth_m`` (N,) [m] = camera z, ``valid`` (N,) bool: depth > 0 and the
        point falls in ``[-0.5, width - 0.5) x [-0.5, height - 0.5)``.
    """
    points = _points("points_cam", points_cam, 3)
    depth = points[:, 2].copy()
    in_front = depth > 0.0
    pixels = np.full((points.shape[0], 2), np.nan)
    z = depth[in_front]
    pixels[in_front, 0] = camera.fx * points[in_front, 0] / z + camera.cx
    pixels[in_front, 1] = camera.fy * points[in_front, 1] / z + camera.cy
    with np.errstate(invalid="ignore"):
        inside = (
            (pixels[:, 0] >= -0.5)
            & (pixels[:, 0] < camera.width_px - 0.5)
            & (pixels[:, 1] >= -0.5)
            & (pixels[:, 1] < camera.height_px - 0.5)
        )
    return Projection(pixels, depth, in_front & inside)


def ego_to_pixel(camera: CameraModel, points_ego: np.ndarray) -> Projection:
    """Project points given in the ego frame into the image.

    Parameters
    ----------
    points_ego : (N, 3) float [m]

    Returns
    -------
    Projection
        ``pixels`` (N, 2) [px] (NaN behind the camera), ``depth_m`` (N,) [m] along the optical axis,
        ``valid`` (N,) bool: in front of the camera and inside the image.
    """
    return camera_to_pixel(camera, ego_to_camera(camera, points_ego))


def world_to_pixel(
    camera: CameraModel, points_world: np.ndarray, ego_pose: EgoPose | tuple[float, ...]
) -> Projection:
    """Project world (ENU) points into the image of the camera on an ego vehicle at ``ego_pose``.

    Parameters
    ----------
    points_world : (N, 3) float [m]
    ego_pose : EgoPose or (x_m, y_m, z_m, heading_rad[, pitch_rad[, roll_rad]])

    Returns
    -------
    Projection
        As :func:`ego_to_pixel`.
    """
    return ego_to_pixel(camera, world_to_ego(points_world, ego_pose))


def pixel_rays_ego(camera: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """Directions (not normalised) in the ego frame of the rays through ``pixels``.

    Parameters
    ----------
    pixels : (N, 2) float [px]

    Returns
    -------
    rays_ego : (N, 3) float
        ``camera_to_ego_rotation @ [(u - cx) / fx, (v - cy) / fy, 1]``: unit camera depth.
    """
    pix = _points("pixels", pixels, 2)
    rays_cam = np.column_stack(
        [(pix[:, 0] - camera.cx) / camera.fx, (pix[:, 1] - camera.cy) / camera.fy, np.ones(len(pix))]
    )
    return rays_cam @ camera_to_ego_rotation(camera).T


def pixel_to_ground(camera: CameraModel, pixels: np.ndarray, ground_z_m: float = 0.0) -> GroundHits:
    """Intersect the rays through ``pixels`` with the horizontal plane ``z = ground_z_m`` (ego frame).

    Parameters
    ----------
    pixels : (N, 2) float [px]
    ground_z_m : float [m]
        Height of the plane in the ego frame (0 = the ground the wheels stand on).

    Returns
    -------
    GroundHits
        ``points_ego`` (N, 3) [m] (NaN where invalid) and ``valid`` (N,) bool: the ray meets the plane in
        front of the camera (for the ground below the camera: the pixel is below the horizon).
    """
    ground_z = _finite("ground_z_m", ground_z_m)
    rays = pixel_rays_ego(camera, pixels)
    origin = camera_position_ego(camera)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        scale = (ground_z - origin[2]) / rays[:, 2]
        points = origin + scale[:, None] * rays
    # Rays (almost) parallel to the plane meet it beyond float range: not a hit.
    valid = (scale > 0.0) & np.isfinite(points).all(axis=1)
    points[~valid] = np.nan
    points[valid, 2] = ground_z  # exact, not origin + s * ray up to rounding
    return GroundHits(points, valid)


def horizon_row(camera: CameraModel, u_px: float | np.ndarray | None = None) -> float | np.ndarray:
    """Image row [px] of the horizon (vanishing line of a flat, level road) at column ``u_px``.

    Rows below it (larger v) see the ground ahead. Without roll the horizon is the horizontal line
    ``v = cy - fy * tan(pitch)`` whatever the yaw; with roll it is tilted, hence the column.

    Parameters
    ----------
    u_px : float or (N,) float [px], optional
        Column(s); default the principal point column ``cx``.

    Returns
    -------
    float or (N,) float [px]
    """
    r_z = camera_to_ego_rotation(camera)[2]  # ego z of the camera x, y, z axes
    u = camera.cx if u_px is None else np.asarray(u_px, dtype=float)
    # The ray through (u, v) is horizontal when r_z . [(u - cx)/fx, (v - cy)/fy, 1] = 0.
    v = camera.cy - camera.fy * (r_z[0] * (u - camera.cx) / camera.fx + r_z[2]) / r_z[1]
    return float(v) if np.ndim(v) == 0 else v


def opengl_camera_pose(
    camera: CameraModel, ego_pose: EgoPose | tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
) -> np.ndarray:
    """The (4, 4) pose of the pyrender (OpenGL) camera node in the world frame.

    OpenGL camera axes: x right, y up, looking down -z. The matrix maps camera coordinates to world
    coordinates: ``ego_to_world(ego_pose) @ camera_to_ego @ diag(1, -1, -1, 1)``. Pass the default
    identity ego pose to render a scene built in the ego frame.
    """
    camera_to_ego = np.eye(4)
    camera_to_ego[:3, :3] = camera_to_ego_rotation(camera)
    camera_to_ego[:3, 3] = camera_position_ego(camera)
    return ego_to_world_matrix(ego_pose) @ camera_to_ego @ _CV_TO_GL


def pyrender_intrinsics(camera: CameraModel, znear_m: float = 0.1, zfar_m: float = 1000.0) -> dict[str, float]:
    """Keyword arguments for ``pyrender.IntrinsicsCamera`` reproducing this camera.

    ``cx`` and ``cy`` are shifted by +0.5 px because OpenGL puts the centre of the top-left pixel at
    (0.5, 0.5) where OpenCV puts it at (0, 0). Render with a viewport of ``width_px x height_px``.

    Parameters
    ----------
    znear_m, zfar_m : float [m]
        Clipping distances, ``0 < znear_m < zfar_m``.

    Returns
    -------
    dict with ``fx, fy, cx, cy`` [px] and ``znear, zfar`` [m]
    """
    znear = _finite("znear_m", znear_m)
    zfar = _finite("zfar_m", zfar_m)
    if not 0.0 < znear < zfar:
        raise ValueError(f"need 0 < znear_m < zfar_m, got znear_m={znear}, zfar_m={zfar}")
    return {
        "fx": camera.fx, "fy": camera.fy, "cx": camera.cx + 0.5, "cy": camera.cy + 0.5,
        "znear": znear, "zfar": zfar,
    }
