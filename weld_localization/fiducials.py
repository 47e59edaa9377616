"""Fiducial markers in an image: QR codes (the paper's) and ArUco/AprilTag markers.

Joint payload format (QR)
-------------------------
The one format of the cell, :mod:`weld_core.marker_payload`:
``weldjoint:<sequence>[:<name>]`` (e.g. ``weldjoint:2:plate_A``), or a bare
sequence number (``"3"``). Any other payload is not a joint marker and is
rejected with a reason. ArUco/AprilTag markers carry only an id; it maps to a
sequence number through an optional table (default: the id is the sequence
number).

Corner convention
-----------------
Corners are returned in the paper's order I1..I4 for W1=(0,0,0), W2=(0,m,0),
W3=(m,m,0), W4=(m,0,0) of the joint frame {W}. For a QR code read upright
(finder patterns top-left, top-right, bottom-left): I1 is the top-left finder's
outer corner, I2 the top-right one, I3 the bottom-right corner (the one without
a finder pattern) and I4 the bottom-left finder's. So Y of {W} runs along the
code's top edge, X down its left edge and Z out of the printed face: stick the
code with its top edge parallel to the seam. ArUco markers use the same mapping
of their own top-left, top-right, bottom-right, bottom-left corners. The marker
size ``m`` is the edge of the dark symbol (finder outer corners), without the
quiet zone.

A QR code has finder patterns at three corners only, so its corners are refined
by straight-line fits to the outer edges of the finder patterns (sub-pixel
edge points across each edge); all four corners, the fourth included, are
the intersections of the fitted edge lines.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np

from weld_core.marker_payload import MarkerPayloadError, format_joint_payload, parse_joint_payload
from weld_localization.errors import ImageReadError, PayloadError



def make_payload(sequence_number: int, name: str = '') -> str:
    """The QR payload of a joint (:func:`weld_core.marker_payload.format_joint_payload`).

    Raises:
        PayloadError: Sequence out of 1..9999 or an invalid name.
    """
    try:
        return format_joint_payload(int(sequence_number), name or None)
    except MarkerPayloadError as exc:
        raise PayloadError(str(exc)) from exc


def parse_payload(payload: str) -> tuple[int, str]:
    """Sequence number and name ('' if none) of a joint payload.

    Raises:
        PayloadError: The text is not a joint payload; the message says why.
    """
    try:
        sequence, name = parse_joint_payload(payload)
    except MarkerPayloadError as exc:
        raise PayloadError(str(exc)) from exc
    return sequence, name or ''


@dataclass(frozen=True)
class MarkerDetection:
    """One decoded marker in one image.

    Attributes:
        marker_type: ``'qr'``, ``'aruco'`` or ``'apriltag'``.
        sequence_number: The joint's place in the welding sequence.
        name: Joint name from the payload, or ``''``.
        payload: Decoded text (QR) or ``'id=<n>'`` (ArUco).
        corners_px: (4, 2) image corners I1..I4 (paper order, see module doc), px.
        raw_corners_px: (4, 2) the detector's corners in the same order, px.
        refined: True when the corners were refined.
    """

    marker_type: str
    sequence_number: int
    name: str
    payload: str
    corners_px: np.ndarray
    raw_corners_px: np.ndarray
    refined: bool = False


@dataclass(frozen=True)
class DetectionResult:
    """Everything found in one image.

    Attributes:
        markers: Decoded joint markers.
        rejected: Why other candidates were dropped (undecodable, foreign payload).
    """

    markers: list[MarkerDetection] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)


def load_image(path: str) -> np.ndarray:
    """Read an image file as 8-bit grey.

    Raises:
        ImageReadError: The file is missing or not a readable image.
    """
    import os
    if not os.path.isfile(path):
        raise ImageReadError(f'image {path!r} does not exist')
    image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ImageReadError(f'image {path!r} is not a readable image')
    return image


def to_gray(image: np.ndarray) -> np.ndarray:
    """An 8-bit grey copy of a grey or BGR image.

    Raises:
        ImageReadError: Not a (H, W) or (H, W, 3) uint8 image.
    """
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (3, 4)):
        raise ImageReadError(f'image {a.shape} {a.dtype} is not 8-bit grey or BGR')
    if a.ndim == 2:
        return a
    return cv2.cvtColor(a, cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)


# --- QR codes -------------------------------------------------------------------

def _unit_square_homography(corners_px: np.ndarray) -> np.ndarray:
    """Homography from code coordinates (col, row in [0, 1]) to the image: TL, TR, BR, BL."""
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float32)
    return cv2.getPerspectiveTransform(square, np.asarray(corners_px, dtype=np.float32))


def _map(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.perspectiveTransform(p, h).reshape(-1, 2)


def _sample(gray: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear grey values at (N, 2) image points."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 1, 2)
    values = cv2.remap(gray, pts[:, :, 0].copy(), pts[:, :, 1].copy(), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    return values.reshape(-1).astype(np.float64)


def _finder_score(gray: np.ndarray, h: np.ndarray, modules: int, corner: int) -> float:
    """How well the 7x7 area at one code corner looks like a finder pattern (higher: more)."""
    n = float(modules)
    # module-centre samples of a finder: dark frame, light ring, dark centre
    dark = [(0.5, 3.5), (3.5, 0.5), (6.5, 3.5), (3.5, 6.5), (3.5, 3.5), (2.5, 2.5), (4.5, 4.5)]
    light = [(1.5, 3.5), (3.5, 1.5), (5.5, 3.5), (3.5, 5.5), (1.5, 1.5), (5.5, 5.5)]

    def place(cells: list[tuple[float, float]]) -> np.ndarray:
        c = np.array(cells) / n
        if corner in (1, 2):
            c[:, 0] = 1.0 - c[:, 0]
        if corner in (2, 3):
            c[:, 1] = 1.0 - c[:, 1]
        return c

    return float(_sample(gray, _map(h, place(light))).mean()
                 - _sample(gray, _map(h, place(dark))).mean())


def _orient_qr(gray: np.ndarray, corners_px: np.ndarray, modules: int) -> np.ndarray:
    """Rotate the detector's corner cycle so that index 2 is the finder-less corner."""
    h = _unit_square_homography(corners_px)
    scores = [_finder_score(gray, h, modules, k) for k in range(4)]
    missing = int(np.argmin(scores))
    return np.roll(corners_px, 2 - missing, axis=0)


def _edge_points(gray: np.ndarray, h: np.ndarray, start: np.ndarray, end: np.ndarray,
                 modules: int, outward: np.ndarray, module_px: float,
                 contrast: float) -> np.ndarray:
    """Sub-pixel dark-to-light edge points along one outer edge of the code.

    Every module of the outer row or column that is dark meets the light quiet
    zone on the code boundary: those places give edge points (the finder
    patterns always do, data modules where they are dark).

    Args:
        start, end: Edge end points in code coordinates.
        modules: Modules per side.
        outward: Unit outward normal in code coordinates.
        module_px: Module size in pixels (sets the search range).
        contrast: Light minus dark grey level of the code.
    """
    n = float(modules)
    ts = (np.arange(modules * 4) + 0.5) / (4 * n)
    ts = ts[(ts > 0.7 / n) & (ts < 1.0 - 0.7 / n)]  # corners are rounded by blur
    base_code = start[None] + ts[:, None] * (end - start)[None]
    base = _map(h, base_code)
    tip = _map(h, base_code + 0.1 * outward[None])
    normal = tip - base
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    inside = _sample(gray, base - 0.5 * module_px * normal)
    outside = _sample(gray, base + 0.6 * module_px * normal)
    keep = outside - inside > 0.5 * contrast
    half = 0.5 * module_px
    offsets = np.linspace(-half, half, max(int(2 * half * 4) | 1, 9))
    step = offsets[1] - offsets[0]
    points = []
    for b, d in zip(base[keep], normal[keep]):
        profile = _sample(gray, b[None] + offsets[:, None] * d[None])
        gradient = np.gradient(profile)
        k = int(np.argmax(gradient))
        if k == 0 or k == len(gradient) - 1:
            continue
        g0, g1, g2 = gradient[k - 1:k + 2]
        denominator = g0 - 2 * g1 + g2
        shift = 0.5 * (g0 - g2) / denominator if abs(denominator) > 1e-12 else 0.0
        points.append(b + (offsets[k] + float(np.clip(shift, -1, 1)) * step) * d)
    return np.array(points, dtype=np.float64).reshape(-1, 2)


def _fit_line(points: np.ndarray) -> np.ndarray:
    """Robust line (vx, vy, x0, y0): a Huber fit, then a refit without points off by > 0.5 px."""
    line = cv2.fitLine(points.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).reshape(4)
    direction, origin = line[:2].astype(np.float64), line[2:].astype(np.float64)
    offset = points - origin
    residual = np.abs(offset[:, 0] * direction[1] - offset[:, 1] * direction[0])
    inliers = points[residual < 0.5]
    if len(inliers) >= 5:
        line = cv2.fitLine(inliers.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).reshape(4)
    return line.astype(np.float64)


def _intersect(line_a: np.ndarray, line_b: np.ndarray) -> np.ndarray | None:
    (vx1, vy1, x1, y1), (vx2, vy2, x2, y2) = line_a, line_b
    matrix = np.array([[vx1, -vx2], [vy1, -vy2]])
    if abs(np.linalg.det(matrix)) < 1e-6:
        return None
    s, _ = np.linalg.solve(matrix, np.array([x2 - x1, y2 - y1]))
    return np.array([x1 + s * vx1, y1 + s * vy1])


def refine_qr_corners(gray: np.ndarray, corners_px: np.ndarray, modules: int) -> np.ndarray | None:
    """Refine QR corners (I1..I4 order) by line fits to the code's outer edges.

    Each edge line is fitted to sub-pixel edge points wherever a dark module
    meets the quiet zone: along the finder patterns (always) and the dark data
    modules of the outer row or column. Every corner is the intersection of two
    fitted lines, so the fourth corner (no finder pattern) comes from the
    refined edges, not from a corner detector.

    Args:
        gray: 8-bit grey image.
        corners_px: (4, 2) corners I1 (top-left), I2, I3, I4, px.
        modules: Modules per side of the symbol (21 for version 1).

    Returns:
        (4, 2) refined corners, or None when an edge could not be fitted.
    """
    h = _unit_square_homography(corners_px)
    side_px = float(np.mean(np.linalg.norm(np.roll(corners_px, -1, axis=0) - corners_px, axis=1)))
    module_px = side_px / modules
    if module_px < 2.0:
        return None
    contrast = _finder_score(gray, h, modules, 0)
    if contrast < 20.0:
        return None
    tl, tr, br, bl = (np.array(p, float) for p in ([0, 0], [1, 0], [1, 1], [0, 1]))
    edges = {
        'top': (tl, tr, np.array([0.0, -1.0])),
        'right': (tr, br, np.array([1.0, 0.0])),
        'bottom': (bl, br, np.array([0.0, 1.0])),
        'left': (tl, bl, np.array([-1.0, 0.0])),
    }
    lines = {}
    for name, (start, end, outward) in edges.items():
        points = _edge_points(gray, h, start, end, modules, outward, module_px, contrast)
        if len(points) < 8:
            return None
        lines[name] = _fit_line(points)
    pairs = (('top', 'left'), ('top', 'right'), ('right', 'bottom'), ('bottom', 'left'))
    refined = []
    for first, second in pairs:
        corner = _intersect(lines[first], lines[second])
        if corner is None:
            return None
        refined.append(corner)
    refined = np.array(refined)
    # a refinement that moves a corner by more than a module has locked onto the wrong edge
    if np.max(np.linalg.norm(refined - corners_px, axis=1)) > module_px:
        return None
    return refined


def _modules_of(straight: np.ndarray | None) -> int | None:
    if straight is None:
        return None
    n = int(np.asarray(straight).shape[0])
    return n if n >= 21 and (n - 21) % 4 == 0 else None


def detect_qr_codes(image: np.ndarray, refine: bool = True,
                    detector: str = 'auto') -> DetectionResult:
    """Find and decode every QR code in an image.

    Args:
        image: Grey or BGR 8-bit image.
        refine: Refine the corners by edge-line fits.
        detector: ``'classic'`` (cv2.QRCodeDetector), ``'aruco'``
            (cv2.QRCodeDetectorAruco) or ``'auto'``: both, merged (each misses
            codes the other finds, e.g. the classic one at some rotations).

    Returns:
        The joint markers found, and why other codes were rejected.
    """
    gray = to_gray(image)
    if detector not in ('classic', 'aruco', 'auto'):
        raise ValueError(f'detector {detector!r} must be "classic", "aruco" or "auto"')
    candidates: list[tuple[str, np.ndarray, np.ndarray | None]] = []
    for kind in (('classic', 'aruco') if detector == 'auto' else (detector,)):
        qr = cv2.QRCodeDetector() if kind == 'classic' else cv2.QRCodeDetectorAruco()
        found = qr.detectAndDecodeMulti(gray)
        if not found[0] or found[2] is None:
            continue
        straights = found[3] if len(found) > 3 else None
        for k, (text, quad) in enumerate(zip(found[1], found[2])):
            quad = np.asarray(quad, dtype=np.float64).reshape(4, 2)
            centre = quad.mean(axis=0)
            side = np.linalg.norm(quad[1] - quad[0])
            duplicate = [i for i, (t, q, _) in enumerate(candidates)
                         if np.linalg.norm(q.mean(axis=0) - centre) < 0.25 * side]
            straight = straights[k] if straights is not None and k < len(straights) else None
            if duplicate:
                i = duplicate[0]
                if not candidates[i][0] and text:  # keep the decoded one
                    candidates[i] = (text, quad, straight)
                continue
            candidates.append((text, quad, straight))
    result = DetectionResult()
    for text, quad, straight in candidates:
        where = f'QR code at ({quad[:, 0].mean():.0f}, {quad[:, 1].mean():.0f}) px'
        if not text:
            result.rejected.append(f'{where}: found but not decodable')
            continue
        try:
            sequence, name = parse_payload(text)
        except PayloadError as exc:
            result.rejected.append(f'{where}: {exc}')
            continue
        modules = _modules_of(straight) or 21 + 4 * max(0, _version_guess(text) - 1)
        corners = _orient_qr(gray, quad, modules)
        refined = refine_qr_corners(gray, corners, modules) if refine else None
        result.markers.append(MarkerDetection(
            marker_type='qr', sequence_number=sequence, name=name, payload=text,
            corners_px=refined if refined is not None else corners, raw_corners_px=corners,
            refined=refined is not None))
    return result


def _version_guess(text: str) -> int:
    """Smallest QR version holding a byte-mode text at error level L (for module counts)."""
    capacity = [17, 32, 53, 78, 106, 134, 154, 192, 230, 271]
    for version, limit in enumerate(capacity, start=1):
        if len(text.encode()) <= limit:
            return version
    return 10


# --- ArUco / AprilTag -------------------------------------------------------------

def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """An OpenCV predefined dictionary by name, e.g. ``'DICT_4X4_50'`` or ``'DICT_APRILTAG_36h11'``.

    Raises:
        ValueError: Unknown dictionary name.
    """
    key = name.upper()
    if not key.startswith('DICT_'):
        key = 'DICT_' + key
    if not hasattr(cv2.aruco, key):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith('DICT_'))
        raise ValueError(f'unknown ArUco dictionary {name!r}; known: {", ".join(known)}')
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


def detect_aruco_markers(image: np.ndarray, dictionary: str = 'DICT_4X4_50',
                         id_to_sequence: Mapping[int, int] | None = None,
                         id_to_name: Mapping[int, str] | None = None) -> DetectionResult:
    """Find ArUco or AprilTag markers; their id gives the sequence number.

    Args:
        image: Grey or BGR 8-bit image.
        dictionary: OpenCV dictionary name (``DICT_APRILTAG_*`` for AprilTags).
        id_to_sequence: Marker id -> sequence number; default the id itself. Ids
            missing from a given table are rejected.
        id_to_name: Optional marker id -> joint name.

    Returns:
        The markers found (corners sub-pixel refined) and the rejected ids.
    """
    gray = to_gray(image)
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), parameters)
    corners, ids, _ = detector.detectMarkers(gray)
    marker_type = 'apriltag' if 'APRILTAG' in dictionary.upper() else 'aruco'
    result = DetectionResult()
    if ids is None:
        return result
    for quad, marker_id in zip(corners, ids.reshape(-1)):
        marker_id = int(marker_id)
        quad = np.asarray(quad, dtype=np.float64).reshape(4, 2)
        if id_to_sequence is not None and marker_id not in id_to_sequence:
            result.rejected.append(f'{marker_type} id {marker_id}: not in the id table')
            continue
        sequence = int(id_to_sequence[marker_id]) if id_to_sequence is not None else marker_id
        name = (id_to_name or {}).get(marker_id, '')
        result.markers.append(MarkerDetection(
            marker_type=marker_type, sequence_number=sequence, name=name,
            payload=f'id={marker_id}', corners_px=quad, raw_corners_px=quad, refined=True))
    return result


MARKER_TYPES = ('qr', 'aruco', 'both')


def detect_markers(image: np.ndarray, marker_type: str = 'qr',
                   aruco_dictionary_name: str = 'DICT_4X4_50',
                   qr_detector: str = 'auto') -> DetectionResult:
    """Every joint marker of the chosen kind in an image (what the node and the CLI run).

    Args:
        image: Grey or BGR 8-bit image.
        marker_type: ``'qr'``, ``'aruco'`` (ArUco or AprilTag, by the dictionary) or ``'both'``.
        aruco_dictionary_name: OpenCV dictionary of the ArUco/AprilTag markers.
        qr_detector: See :func:`detect_qr_codes`.

    Returns:
        The markers found and the reasons others were rejected.

    Raises:
        ValueError: Unknown marker type, dictionary or QR detector.
    """
    if marker_type not in MARKER_TYPES:
        raise ValueError(f'marker type {marker_type!r} must be one of {", ".join(MARKER_TYPES)}')
    result = DetectionResult()
    if marker_type in ('qr', 'both'):
        found = detect_qr_codes(image, detector=qr_detector)
        result.markers.extend(found.markers)
        result.rejected.extend(found.rejected)
    if marker_type in ('aruco', 'both'):
        found = detect_aruco_markers(image, aruco_dictionary_name)
        result.markers.extend(found.markers)
        result.rejected.extend(found.rejected)
    return result
