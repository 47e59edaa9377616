"""Camera calibration from checkerboard images, and the ROS camera_info YAML format.

OpenCV does the work (findChessboardCorners, cornerSubPix, calibrateCamera); this
module adds the bookkeeping a commissioning engineer needs: which images were
used, which were not and why (unreadable, board not found, outlier reprojection
error), and the calibration written in the YAML that
``camera_calibration_parsers`` reads (the ROS ``camera_info`` file).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from weld_core.files import write_text_atomic
from weld_core.yaml_io import read_yaml_mapping

from weld_localization.errors import CalibrationError, ImageReadError

IMAGE_SUFFIXES = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.pgm', '.ppm')


@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics of a pinhole camera with plumb_bob distortion.

    Attributes:
        camera_matrix: 3x3 K (px).
        distortion: (k1, k2, p1, p2, k3).
        image_size: ``(width, height)`` px.
        camera_name: Name written to the YAML.
        rms_px: Overall RMS reprojection error, px (0 if unknown).
        per_image_rms_px: Image file name -> RMS reprojection error, px.
        rejected: Image file name -> why it was not used.
    """

    camera_matrix: np.ndarray
    distortion: np.ndarray
    image_size: tuple[int, int]
    camera_name: str = 'camera'
    rms_px: float = 0.0
    per_image_rms_px: dict[str, float] = field(default_factory=dict)
    rejected: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """A JSON-friendly summary (K entries, distortion, errors, rejected images)."""
        k = self.camera_matrix
        return {'camera_name': self.camera_name,
                'image_width': self.image_size[0], 'image_height': self.image_size[1],
                'fx': float(k[0, 0]), 'fy': float(k[1, 1]), 'cx': float(k[0, 2]),
                'cy': float(k[1, 2]),
                'distortion': dict(zip(('k1', 'k2', 'p1', 'p2', 'k3'),
                                       (float(v) for v in self.distortion))),
                'rms_px': self.rms_px, 'per_image_rms_px': self.per_image_rms_px,
                'rejected': self.rejected}


def parse_board(text: str) -> tuple[int, int]:
    """``'COLSxROWS'`` inner corners (e.g. ``'9x6'``) to ``(cols, rows)``.

    Raises:
        CalibrationError: Not two integers >= 2 separated by x.
    """
    parts = text.lower().split('x')
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise CalibrationError(f'board {text!r} must be COLSxROWS inner corners, e.g. 9x6')
    cols, rows = (int(p) for p in parts)
    if cols < 2 or rows < 2:
        raise CalibrationError(f'board {text!r} needs at least 2x2 inner corners')
    return cols, rows


def list_images(directory: str | os.PathLike) -> list[Path]:
    """Image files in a directory, sorted by name.

    Raises:
        ImageReadError: The directory does not exist or holds no image files.
    """
    folder = Path(directory)
    if not folder.is_dir():
        raise ImageReadError(f'image directory {str(folder)!r} does not exist')
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ImageReadError(f'no image files ({", ".join(IMAGE_SUFFIXES)}) in {str(folder)!r}')
    return files


def board_object_points(board: tuple[int, int], square_mm: float) -> np.ndarray:
    """Checkerboard inner corners in the board frame, (cols*rows, 3) mm, OpenCV's order."""
    cols, rows = board
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_mm
    return grid


def find_board_corners(gray: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel checkerboard inner corners (N, 1, 2), or None when the board is not found."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board, flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)


def calibrate_camera(images: dict[str, np.ndarray | None], board: tuple[int, int],
                     square_mm: float, camera_name: str = 'camera',
                     outlier_factor: float = 3.0, min_images: int = 3) -> CameraCalibration:
    """Calibrate intrinsics and distortion from checkerboard views.

    Images whose per-image RMS exceeds ``outlier_factor`` times the median (and
    0.5 px) are named as outliers, dropped, and the calibration is redone.

    Args:
        images: Name -> 8-bit grey image (None for an image that could not be read).
        board: Inner corners ``(cols, rows)``.
        square_mm: Square edge, mm.
        camera_name: Name for the YAML.
        outlier_factor: Outlier threshold relative to the median per-image RMS.
        min_images: Fewest usable images.

    Returns:
        The calibration with errors and rejected images.

    Raises:
        CalibrationError: Too few usable images, differing sizes, bad square size.
    """
    if not square_mm > 0:
        raise CalibrationError(f'square size {square_mm!r} mm must be > 0')
    rejected: dict[str, str] = {}
    views: dict[str, np.ndarray] = {}
    size: tuple[int, int] | None = None
    for name, image in images.items():
        if image is None:
            rejected[name] = 'unreadable image'
            continue
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        this_size = (gray.shape[1], gray.shape[0])
        if size is None:
            size = this_size
        elif this_size != size:
            rejected[name] = f'image size {this_size} differs from {size}'
            continue
        corners = find_board_corners(gray, board)
        if corners is None:
            rejected[name] = f'{board[0]}x{board[1]} board not found'
            continue
        views[name] = corners
    objects = board_object_points(board, square_mm)
    while True:
        if len(views) < min_images:
            raise CalibrationError(
                f'only {len(views)} usable image(s), need at least {min_images}; rejected: '
                + '; '.join(f'{k}: {v}' for k, v in rejected.items()))
        names = list(views)
        rms, k, d, rvecs, tvecs = cv2.calibrateCamera(
            [objects] * len(names), [views[n] for n in names], size, None, None)
        per_image = {}
        for name, rvec, tvec in zip(names, rvecs, tvecs):
            projected, _ = cv2.projectPoints(objects, rvec, tvec, k, d)
            residual = projected.reshape(-1, 2) - views[name].reshape(-1, 2)
            per_image[name] = float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))
        limit = max(outlier_factor * float(np.median(list(per_image.values()))), 0.5)
        outliers = [n for n, e in per_image.items() if e > limit]
        if not outliers or len(views) - len(outliers) < min_images:
            break
        for name in outliers:
            rejected[name] = (f'outlier: RMS {per_image[name]:.3f} px > {limit:.3f} px '
                              f'({outlier_factor:g} x median)')
            del views[name]
    distortion = np.zeros(5)
    distortion[:min(5, d.size)] = d.reshape(-1)[:5]
    return CameraCalibration(camera_matrix=k, distortion=distortion, image_size=size,
                             camera_name=camera_name, rms_px=float(rms),
                             per_image_rms_px=per_image, rejected=rejected)


def calibrate_camera_from_directory(directory: str | os.PathLike, board: tuple[int, int],
                                    square_mm: float, camera_name: str = 'camera',
                                    ) -> CameraCalibration:
    """Calibrate from every image file of a directory (unreadable files are named, not fatal).

    Raises:
        ImageReadError: Missing directory or no image files.
        CalibrationError: See :func:`calibrate_camera`.
    """
    images = {p.name: cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in list_images(directory)}
    return calibrate_camera(images, board, square_mm, camera_name)


# --- camera_info YAML -------------------------------------------------------------

def _matrix_entry(rows: int, cols: int, values: np.ndarray) -> dict:
    return {'rows': rows, 'cols': cols, 'data': [float(v) for v in np.asarray(values).ravel()]}


def camera_info_yaml(calibration: CameraCalibration) -> str:
    """The calibration as the camera_info YAML text of camera_calibration_parsers."""
    k = np.asarray(calibration.camera_matrix, float)
    projection = np.zeros((3, 4))
    projection[:3, :3] = k
    document = {
        'image_width': int(calibration.image_size[0]),
        'image_height': int(calibration.image_size[1]),
        'camera_name': calibration.camera_name,
        'camera_matrix': _matrix_entry(3, 3, k),
        'distortion_model': 'plumb_bob',
        'distortion_coefficients': _matrix_entry(1, 5, calibration.distortion),
        'rectification_matrix': _matrix_entry(3, 3, np.eye(3)),
        'projection_matrix': _matrix_entry(3, 4, projection),
    }
    return yaml.safe_dump(document, sort_keys=False, default_flow_style=None)


write_text_atomically = write_text_atomic  # the shared atomic writer


def write_camera_info(path: str | os.PathLike, calibration: CameraCalibration) -> None:
    """Write the camera_info YAML atomically."""
    write_text_atomically(path, camera_info_yaml(calibration))


def read_camera_info(path: str | os.PathLike) -> CameraCalibration:
    """Read a camera_info YAML (camera_calibration_parsers format).

    Raises:
        CalibrationError: Missing file, missing fields, wrong matrix sizes or model.
    """
    document = read_yaml_mapping(path, CalibrationError, f'camera calibration {str(path)!r}')

    def matrix(key: str, shape: tuple[int, int]) -> np.ndarray:
        entry = document.get(key)
        if not isinstance(entry, dict) or 'data' not in entry:
            raise CalibrationError(f'{str(path)!r}: {key} with rows, cols, data is missing')
        data = np.asarray(entry['data'], dtype=float)
        if data.size != shape[0] * shape[1]:
            raise CalibrationError(f'{str(path)!r}: {key} has {data.size} values, '
                                   f'expected {shape[0] * shape[1]}')
        return data.reshape(shape)

    model = document.get('distortion_model', 'plumb_bob')
    if model not in ('plumb_bob', 'rational_polynomial'):
        raise CalibrationError(f'{str(path)!r}: distortion_model {model!r} is not supported')
    k = matrix('camera_matrix', (3, 3))
    entry = document.get('distortion_coefficients') or {'data': [0.0] * 5}
    d = np.zeros(5)
    values = np.asarray(entry.get('data', []), dtype=float)[:5]
    d[:values.size] = values
    try:
        size = (int(document['image_width']), int(document['image_height']))
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f'{str(path)!r}: image_width/image_height missing') from exc
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise CalibrationError(f'{str(path)!r}: focal lengths must be > 0')
    return CameraCalibration(camera_matrix=k, distortion=d, image_size=size,
                             camera_name=str(document.get('camera_name', 'camera')))


#: RMS reprojection errors above which a camera calibration is warned about, and refused, px.
CAMERA_RMS_WARN_PX = 1.0
CAMERA_RMS_REFUSE_PX = 3.0


def camera_verdict(calibration: CameraCalibration) -> tuple[list[str], str | None]:
    """What the reprojection error says of the data: (warnings, the reason to refuse or None)."""
    figure = f'RMS reprojection error {calibration.rms_px:.3f} px'
    if calibration.rms_px > CAMERA_RMS_REFUSE_PX:
        return [], (f'{figure}: over {CAMERA_RMS_REFUSE_PX:g} px, the corners were not found '
                    'where a pinhole camera puts them (blur, a bent board, wrong board size)')
    if calibration.rms_px > CAMERA_RMS_WARN_PX:
        return [f'{figure}: over {CAMERA_RMS_WARN_PX:g} px, check the images'], None
    return [], None
