"""The one place that owns axis conventions and every axis flip.

World: Blender's, metres, right-handed, +Z up. ARKit and RoomPlan are +Y up and map with
(x, y, z)_arkit -> (x, -z, y)_blender, the rotation Blender's USD and glTF importers apply.
Cameras: camera-to-world 4x4 in the OpenCV convention (+x right, +y down, +z forward).
OpenGL/ARKit cameras (+y up, looking along -z) differ by flipping the camera's y and z axes.
Pixels: OpenCV's convention, pixel (u, v) has its centre at integer coordinates.
"""

from __future__ import annotations

import numpy as np

#: Rotation taking ARKit/RoomPlan/glTF world coordinates (+Y up) to Blender's (+Z up).
ARKIT_TO_BLENDER = np.array(
    [[1.0, 0.0, 0.0, 0.0],
     [0.0, 0.0, -1.0, 0.0],
     [0.0, 1.0, 0.0, 0.0],
     [0.0, 0.0, 0.0, 1.0]]
)
BLENDER_TO_ARKIT = ARKIT_TO_BLENDER.T.copy()

#: Flips a camera's y and z axes: OpenGL camera frame <-> OpenCV camera frame (its own inverse).
OPENGL_TO_OPENCV_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])


def arkit_points_to_blender(points: np.ndarray) -> np.ndarray:
    """Map (..., 3) points from ARKit's +Y-up world to Blender's +Z-up world."""
    points = np.asarray(points, dtype=float)
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


def blender_points_to_arkit(points: np.ndarray) -> np.ndarray:
    """Map (..., 3) points from Blender's world back to ARKit's."""
    points = np.asarray(points, dtype=float)
    return np.stack([points[..., 0], points[..., 2], -points[..., 1]], axis=-1)


def arkit_xz_to_blender_xy(xz: np.ndarray) -> np.ndarray:
    """Map (..., 2) ARKit floor-plane coordinates (x, z) to Blender floor-plane (x, y)."""
    xz = np.asarray(xz, dtype=float)
    return np.stack([xz[..., 0], -xz[..., 1]], axis=-1)


def arkit_transform_to_blender(matrix: np.ndarray) -> np.ndarray:
    """Re-express a 4x4 object-to-world transform of ARKit's world in Blender's world.

    The object's own axes are left as they are; only the world frame changes.
    """
    return ARKIT_TO_BLENDER @ np.asarray(matrix, dtype=float)


def opengl_to_opencv_camera(camera_to_world: np.ndarray) -> np.ndarray:
    """Turn an OpenGL-convention camera-to-world 4x4 into the OpenCV convention."""
    return np.asarray(camera_to_world, dtype=float) @ OPENGL_TO_OPENCV_CAMERA


def opencv_to_opengl_camera(camera_to_world: np.ndarray) -> np.ndarray:
    """Turn an OpenCV-convention camera-to-world 4x4 into the OpenGL convention."""
    return np.asarray(camera_to_world, dtype=float) @ OPENGL_TO_OPENCV_CAMERA


def arkit_camera_to_blender_opencv(camera_to_world_arkit: np.ndarray) -> np.ndarray:
    """ARKit camera_transform (OpenGL camera, +Y-up world) -> OpenCV camera in Blender's world."""
    return opengl_to_opencv_camera(arkit_transform_to_blender(camera_to_world_arkit))


def blender_opencv_to_arkit_camera(camera_to_world: np.ndarray) -> np.ndarray:
    """OpenCV camera in Blender's world -> ARKit camera_transform (the inverse of the above)."""
    return BLENDER_TO_ARKIT @ opencv_to_opengl_camera(camera_to_world)


def column_major_to_matrix(values) -> np.ndarray:
    """Read 16 floats stored column by column (simd_float4x4, RoomPlan) into a 4x4 matrix."""
    return np.asarray(values, dtype=float).reshape(4, 4).T


def matrix_to_column_major(matrix: np.ndarray) -> list[float]:
    """Write a 4x4 matrix as 16 floats column by column."""
    return [float(v) for v in np.asarray(matrix, dtype=float).T.reshape(16)]
