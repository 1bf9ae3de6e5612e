"""Simulated views of a ChArUco calibration board (opencv-contrib ``cv2.aruco``).

The board is OpenCV's own (``CharucoBoard.generateImage``), so what calibration detects in
the rendered view is exactly the board it expects. A view is the board's texture mapped
through the plane-to-image homography ``K [r1 r2 t]`` of a pinhole camera
(:class:`core.acquisition.bench.PinholeCamera`), supersampled to avoid aliasing, as reflectance in
[0, 1]; :meth:`devices.cameras.sim_camera.SimCamera.capture_charuco` turns it into a DNG.

Board frame: origin at the board's outer top-left corner, x along the squares' rows,
y down the columns, z into the board (OpenCV's object points ``getChessboardCorners``),
millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from core.acquisition.bench import PinholeCamera


@dataclass(frozen=True)
class CharucoSpec:
    """A ChArUco board.

    Attributes
    ----------
    squares_x, squares_y : int
        Squares along x and y.
    square_mm, marker_mm : float
        Side of a chessboard square and of an ArUco marker inside it.
    dictionary : str
        Name of an OpenCV predefined dictionary (``"DICT_5X5_100"``, ...).
    """

    squares_x: int = 7
    squares_y: int = 5
    square_mm: float = 4.0
    marker_mm: float = 3.0
    dictionary: str = "DICT_5X5_100"

    def board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board object (for generation and detection)."""
        try:
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        except AttributeError:
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}") from None
        size = (self.squares_x, self.squares_y)
        return cv2.aruco.CharucoBoard(size, self.square_mm, self.marker_mm, dictionary)

    @property
    def size_mm(self) -> tuple[float, float]:
        """Width and height of the board (its squares) in mm."""
        return self.squares_x * self.square_mm, self.squares_y * self.square_mm

    def corners_mm(self) -> np.ndarray:
        """Inner chessboard corners in the board frame, shape (N, 3), mm, in id order."""
        return np.asarray(self.board().getChessboardCorners(), dtype=np.float64)


def board_to_camera(
    camera: PinholeCamera, rotation: np.ndarray, translation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Board-to-camera rotation and translation for a board posed in the world.

    ``rotation``, ``translation`` map board coordinates to world coordinates (mm).
    """
    rot = camera.rotation @ np.asarray(rotation, dtype=float)
    trans = camera.rotation @ np.asarray(translation, dtype=float) + camera.translation
    return rot, trans


def render_charuco(
    camera: PinholeCamera,
    spec: CharucoSpec,
    *,
    rotation: np.ndarray,
    translation: np.ndarray,
    white: float = 0.85,
    black: float = 0.04,
    background: float = 0.1,
    px_per_mm: float | None = None,
    supersample: int = 3,
) -> np.ndarray:
    """Reflectance image of the board as ``camera`` sees it.

    Parameters
    ----------
    camera : PinholeCamera
    spec : CharucoSpec
    rotation : ndarray, shape (3, 3), keyword-only
        Board-to-world rotation.
    translation : ndarray, shape (3,), keyword-only
        World position of the board's origin, mm.
    white, black, background : float, keyword-only
        Reflectance of the board's white and black parts and of what lies behind it.
    px_per_mm : float, keyword-only
        Texture resolution; default: fine enough for the view (3 texels per image pixel).
    supersample : int, keyword-only
        Samples per pixel side before averaging down.

    Returns
    -------
    ndarray, shape (height, width), float64
        Reflectance in [0, 1]; the board seen from behind renders as background.
    """
    rot, trans = board_to_camera(camera, rotation, translation)
    # The camera is in front when it lies on the board's −z side (z points into the board).
    if rot[:, 2] @ trans <= 0:
        return np.full((camera.height, camera.width), float(background))
    w_mm, h_mm = spec.size_mm
    if px_per_mm is None:
        # Pixels per mm of the board at its nearest corner, times three.
        depth = min((rot @ np.array([x, y, 0.0]) + trans)[2] for x in (0, w_mm) for y in (0, h_mm))
        px_per_mm = 3.0 * max(camera.fx, camera.fy) / max(depth, 1e-6)
    size = (max(8, round(w_mm * px_per_mm)), max(8, round(h_mm * px_per_mm)))
    texture = spec.board().generateImage(size, marginSize=0, borderBits=1).astype(np.float32)
    texture = black + (white - black) * texture / 255.0
    # texture pixel (u, v) -> board mm (centre convention) -> camera image -> supersampled
    to_board = np.array([[w_mm / size[0], 0, 0.5 * w_mm / size[0]],
                         [0, h_mm / size[1], 0.5 * h_mm / size[1]],
                         [0, 0, 1.0]])  # fmt: skip
    plane = np.column_stack([rot[:, 0], rot[:, 1], trans])
    s = int(supersample)
    to_fine = np.array([[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1.0]])
    homography = to_fine @ camera.matrix @ plane @ to_board
    fine = cv2.warpPerspective(
        texture,
        homography,
        (camera.width * s, camera.height * s),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float(background),
    )
    image = cv2.resize(fine, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    return image.astype(np.float64)


def facing_pose(
    camera: PinholeCamera,
    spec: CharucoSpec,
    *,
    distance_mm: float,
    tilt_deg: tuple[float, float] = (0.0, 0.0),
    offset_mm: tuple[float, float] = (0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """A board pose (board-to-world rotation, translation) facing the camera.

    The board's centre sits on the optical axis at ``distance_mm`` (shifted by
    ``offset_mm`` in the camera's x and y), tilted about the camera's x then y axes.
    """
    ax, ay = np.deg2rad(tilt_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rot_cam = ry @ rx  # board axes in the camera frame: x right, y down, z away
    centre_cam = np.array([offset_mm[0], offset_mm[1], distance_mm])
    w_mm, h_mm = spec.size_mm
    origin_cam = centre_cam - rot_cam @ np.array([w_mm / 2, h_mm / 2, 0.0])
    # camera -> world: x_w = Rᵀ (x_c − t)
    rot_world = camera.rotation.T @ rot_cam
    origin_world = camera.rotation.T @ (origin_cam - camera.translation)
    return rot_world, origin_world
