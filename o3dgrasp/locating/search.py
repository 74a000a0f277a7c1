"""Pose hypotheses: a scan region's plane matched to a part's face, aligned in 2-D.

For a region (a plane, its pixels) and a face of a part:

1. **Rasters in the region's plane** (cells of :data:`COARSE_MM`): ``seen`` where the
   region is, ``through`` where the sensor sees past the plane (a point more than a step
   beyond it, along its ray): material there would hide that point.
2. **Coarse search**: the face's material, turned every :data:`ANGLE_STEP_DEG`, is
   correlated with ``seen - through`` by FFT (every shift at once); the best few turns
   and shifts, distinct, are kept.  Overlap with what is seen counts for the pose, cover
   where the scan sees through counts against it, and the part may lie under anything
   nearer (it is neutral), so a partly covered part is found by what shows of it.
3. **Edge alignment**: the region's border pixels that step *down* (to the floor, a part
   below, through a hole) are the part's real outline there.  They are aligned with the
   face's outline by a 2-D ICP (nearest outline point, rigid Procrustes, a shrinking
   search radius), to a fraction of a pixel; borders into something nearer (a part
   covering this one) or into no data are not outline and are left out.
4. The pose: the face's frame onto the region's plane (its normal towards the sensor) at
   the aligned turn and shift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.fft

from .model import Face, bilinear, face_cell
from .scene import Region, ScanScene, neighbour_slices

__all__ = ["Hypothesis", "RegionFrame", "align_edges", "face_hypotheses", "plane_axes", "refine", "region_frame"]

#: The coarse search's cell, mm.
COARSE_MM = 4.0
#: ... and its turn step, degrees.
ANGLE_STEP_DEG = 6.0
#: How many distinct coarse peaks are refined per face.
PEAKS = 4
#: Weight of cover where the scan sees through, against overlap with what is seen.
THROUGH_WEIGHT = 1.0


@dataclass(frozen=True, slots=True)
class RegionFrame:
    """A region's plane with in-plane axes, its points and outline edges in 2-D (mm)."""

    centre_mm: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    normal: np.ndarray
    points_2d: np.ndarray
    edges_2d: np.ndarray
    through_2d: np.ndarray
    raw_on_2d: np.ndarray
    raw_through_2d: np.ndarray
    raw_plane_2d: np.ndarray

    def world_from_plane(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = self.b1, self.b2, self.normal, self.centre_mm
        return m


@dataclass(frozen=True, slots=True)
class Hypothesis:
    """A candidate pose of a part, from one of its faces."""

    model_index: int
    face_index: int
    world_from_object: np.ndarray
    theta: float
    shift: np.ndarray
    fit_loss: float = math.inf
    sigma_mm: float = math.inf
    coarse_mm2: float = 0.0
    """The coarse correlation's value: the area the face overlaps with what is seen, less
    its cover where the scan sees through."""


def plane_axes(scene: ScanScene, region: Region) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The region's normal turned towards the sensor and two in-plane axes (``b1``, ``b2``)."""
    normal = region.normal
    towards = -scene.view.directions(region.centre_mm[None])[0]
    if normal @ towards < 0:
        normal = -normal
    helper = np.eye(3)[0] if abs(normal[0]) < 0.9 else np.eye(3)[1]
    b1 = helper - (helper @ normal) * normal
    b1 /= np.linalg.norm(b1)
    return normal, b1, np.cross(normal, b1)


def region_frame(
    scene: ScanScene, region: Region, pixels: np.ndarray, *, step_mm: float, margin_mm: float
) -> RegionFrame:
    """The region's plane frame and its 2-D rasters' inputs (see the module docstring)."""
    centre = region.centre_mm
    normal, b1, b2 = plane_axes(scene, region)
    axes = np.stack([b1, b2], axis=1)
    points_2d = (scene.points[pixels] - centre) @ axes
    # Only the pixels of the image window around the region can matter.
    bounds = _window(scene, pixels, margin_mm)
    window = _window_pixels(scene, bounds)
    edges = _down_edges(scene, pixels, bounds, centre=centre, normal=normal, step_mm=step_mm)
    on_plane = _on_plane(scene, edges, centre=centre, normal=normal) if len(edges) else np.zeros((0, 3))
    edges_2d = (on_plane[np.isfinite(on_plane[:, 0])] - centre) @ axes
    # Where the sensor sees past the plane: every valid pixel more than a step beyond it.
    height = (scene.points[window] - centre) @ normal
    with np.errstate(invalid="ignore"):
        far = window[scene.valid[window] & (height < -step_mm)]
    hit = _ray_plane(scene, scene.points[far], centre=centre, normal=normal)
    through_2d = (hit[np.isfinite(hit[:, 0])] - centre) @ axes
    # The scan's own points, for aligning the outline finer than a pixel: those on the
    # plane in the region's pixels, and those beyond it seen near the region.
    near = scene.window_points(bounds)
    in_region = np.zeros(scene.valid.size, bool)
    in_region[pixels] = True
    raw = scene.scan_mm[near]
    raw_h = (raw - centre) @ normal
    plane = np.abs(raw_h) <= 0.5 * step_mm
    on = in_region[scene.point_pixel[near]] & plane
    raw_on = (raw[on] - centre) @ axes
    raw_plane = (raw[plane & ~on] - centre) @ axes  # on the plane, outside the region
    lo = points_2d.min(axis=0) - margin_mm
    hi = points_2d.max(axis=0) + margin_mm
    cross = _ray_plane(scene, raw[raw_h < -step_mm], centre=centre, normal=normal)
    raw_through = (cross[np.isfinite(cross[:, 0])] - centre) @ axes
    raw_through = raw_through[np.all((raw_through >= lo) & (raw_through <= hi), axis=1)]
    return RegionFrame(centre, b1, b2, normal, points_2d, edges_2d, through_2d, raw_on,
                       raw_through, raw_plane)  # fmt: skip


def _window(scene: ScanScene, pixels: np.ndarray, margin_mm: float) -> tuple[int, int, int, int]:
    """The image rectangle (rows r0:r1, columns c0:c1) around *pixels* grown by
    *margin_mm* (at the pixel's size on the scan: generous for a perspective view from
    above) and by at least a pixel."""
    h, w = scene.shape
    rows, cols = np.divmod(pixels, w)
    grow = math.ceil(margin_mm / scene.image.pixel_mm) + 1
    r0, r1 = max(int(rows.min()) - grow, 0), min(int(rows.max()) + grow + 1, h)
    c0, c1 = max(int(cols.min()) - grow, 0), min(int(cols.max()) + grow + 1, w)
    return r0, r1, c0, c1


def _window_pixels(scene: ScanScene, bounds) -> np.ndarray:
    r0, r1, c0, c1 = bounds
    rr, cc = np.mgrid[r0:r1, c0:c1]
    return (rr * scene.shape[1] + cc).ravel()


def _down_edges(scene: ScanScene, pixels, bounds, *, centre, normal, step_mm: float) -> np.ndarray:
    """Image coordinates (mm, ``(K, 2)``) of the midpoints between the region's pixels and
    their neighbours more than a step beyond its plane (within the window *bounds*, which
    holds the region and its neighbours)."""
    w = scene.shape[1]
    r0, r1, c0, c1 = bounds
    wh, ww = r1 - r0, c1 - c0
    rows, cols = np.divmod(pixels, w)
    inside = np.zeros((wh, ww), bool)
    inside[rows - r0, cols - c0] = True
    height = ((scene.points[_window_pixels(scene, bounds)] - centre) @ normal).reshape(wh, ww)
    rc = []
    for dr, dc in ((0, 1), (1, 0)):
        for sign in (1, -1):
            if sign > 0:
                a, b = neighbour_slices(wh, ww, dr, dc)
            else:
                b, a = neighbour_slices(wh, ww, dr, dc)
            with np.errstate(invalid="ignore"):
                m = inside[a] & ~inside[b] & (height[b] < -step_mm)
            r, c = np.nonzero(m)
            r = r + a[0].start + r0
            c = c + a[1].start + c0
            rc.append(np.stack([r + 0.5 + sign * dr * 0.5, c + 0.5 + sign * dc * 0.5], axis=1))
    rc = np.concatenate(rc)
    img = scene.image
    return img.origin_uv + rc[:, ::-1] * img.pixel_mm


def _on_plane(scene: ScanScene, uv: np.ndarray, *, centre, normal) -> np.ndarray:
    """Where the sensor's rays through image points *uv* meet the plane."""
    view = scene.view
    if view.orthographic:
        base = uv[:, :1] * view.e1 + uv[:, 1:] * view.e2 + view.reference_mm * view.axis
        direction = np.broadcast_to(view.axis, base.shape)
    else:
        base = np.broadcast_to(view.position_mm, (len(uv), 3))
        direction = uv[:, :1] * view.e1 + uv[:, 1:] * view.e2 + view.focal_mm * view.axis
        direction = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    return _intersect(base, direction, centre=centre, normal=normal)


def _ray_plane(scene: ScanScene, points, *, centre, normal) -> np.ndarray:
    """Where the sensor's rays to *points* cross the plane (NaN: along it)."""
    d = scene.view.directions(points)
    return _intersect(points, d, centre=centre, normal=normal)


def _intersect(base, direction, *, centre, normal) -> np.ndarray:
    denom = direction @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = ((centre - base) @ normal) / denom
    lam = np.where(np.abs(denom) > 0.2, lam, np.nan)
    return base + lam[:, None] * direction


def face_hypotheses(
    frame: RegionFrame, face: Face, *, model_index: int, face_index: int, turns: int = 1
) -> list[Hypothesis]:
    """The best distinct coarse poses of *face* in the region (see the module docstring;
    :func:`align_edges` aligns them)."""
    cell = COARSE_MM
    size = face_cell(face, cell)
    lo = frame.points_2d.min(axis=0) - face.radius_mm - cell
    hi = frame.points_2d.max(axis=0) + face.radius_mm + cell
    shape = np.ceil((hi - lo) / cell).astype(np.int64)[::-1]  # rows ~ y, cols ~ x
    grid = _raster_points(frame.points_2d, lo, cell=cell, shape=shape, close=True)
    through = _raster_points(frame.through_2d, lo, cell=cell, shape=shape, close=False)
    score_grid = grid - THROUGH_WEIGHT * through * (grid == 0)
    peaks = _coarse_peaks(score_grid, face, cell=cell, size=size, turns=turns)
    out = []
    for angle, si, sj, value in peaks:
        t = lo + (np.array([sj, si]) + size // 2 + 0.5) * cell
        pose = _pose(frame, face.frame, theta=angle, shift=t)
        out.append(Hypothesis(model_index, face_index, pose, angle, t,
                              coarse_mm2=value * cell * cell))  # fmt: skip
    return out


def align_edges(frame: RegionFrame, face: Face, h: Hypothesis) -> Hypothesis:
    """A coarse hypothesis with its outline aligned on the region's down-step edges."""
    theta, shift = _align_edges(frame.edges_2d, face, angle=h.theta, shift=h.shift)
    pose = _pose(frame, face.frame, theta=theta, shift=shift)
    return Hypothesis(h.model_index, h.face_index, pose, theta, shift, coarse_mm2=h.coarse_mm2)


def refine(frame: RegionFrame, face: Face, h: Hypothesis) -> Hypothesis:
    """*h* aligned on the scan's own points (:func:`_align_points`)."""
    theta, shift, loss, sigma = _align_points(frame, face, theta=h.theta, shift=h.shift)
    pose = _pose(frame, face.frame, theta=theta, shift=shift)
    return Hypothesis(h.model_index, h.face_index, pose, theta, shift, loss, sigma)


def _raster_points(points_2d, lo, *, cell: float, shape, close: bool) -> np.ndarray:
    import cv2

    out = np.zeros(tuple(shape), np.float32)
    if len(points_2d):
        ij = np.floor((points_2d - lo) / cell).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[0])
        out[ij[ok, 1], ij[ok, 0]] = 1.0
    if close:
        out = cv2.morphologyEx(out, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    return out


#: FFT sizes the coarse search uses (fast sizes, about 25 % apart).
_FFT_SIZES = tuple(sorted({scipy.fft.next_fast_len(round(48 * 1.25**k), real=True) for k in range(24)}))


def _coarse_peaks(score_grid: np.ndarray, face: Face, *, cell: float, size: int, turns: int):
    """(angle rad, shift row, shift col, value) of the best distinct correlation peaks."""
    gh, gw = score_grid.shape
    # The correlation is circular: shift s puts the mask's corner at s and its centre at
    # s + size // 2.  For the shifts that keep the centre on the grid, the part of the
    # mask past the grid's edge wraps onto the padding when the FFT is at least
    # size // 2 + 1 longer than the grid; the other shifts are not looked at.  One square
    # FFT size from a short list, so that a face's spectra serve many regions.
    half = size // 2
    lh = lw = next(n for n in _FFT_SIZES if n >= max(gh, gw) + half + 1)
    spectra = _face_spectra(face, cell=cell, size=size, shape=(lh, lw), turns=turns)
    g = scipy.fft.rfft2(score_grid.astype(np.float32), s=(lh, lw), workers=-1)
    corr = scipy.fft.irfft2(spectra * g[None], s=(lh, lw), workers=-1)
    # Centres past the grid: shifts from grid - half to n - half (wrapped), row and column.
    corr[:, gh - half : lh - half] = -np.inf
    corr[:, :, gw - half : lw - half] = -np.inf
    flat = corr.reshape(len(corr), -1)
    best = np.argmax(flat, axis=1)
    values = flat[np.arange(len(flat)), best]
    angles = np.arange(len(corr)) * math.radians(ANGLE_STEP_DEG)
    order = np.argsort(-values, kind="stable")
    picked: list[tuple[float, int, int]] = []
    taken: list[tuple[int, int, int]] = []
    top = float(values[order[0]]) if len(order) else 0.0
    for k in order:
        if len(picked) >= PEAKS or values[k] < 0.5 * top:
            break
        si, sj = divmod(int(best[k]), lw)
        si = si if si < gh else si - lh
        sj = sj if sj < gw else sj - lw
        if any(
            min(abs(k - k2), len(corr) - abs(k - k2)) <= 2 and abs(si - a) <= 3 and abs(sj - b) <= 3
            for k2, a, b in taken
        ):
            continue
        taken.append((int(k), si, sj))
        picked.append((float(angles[k]), si, sj, float(values[k])))
    return picked


def _face_spectra(face: Face, *, cell: float, size: int, shape: tuple[int, int], turns: int) -> np.ndarray:
    """Conjugate spectra of the face's material turned every step over a 1/*turns* of a
    turn (the part turned by that about the face's normal is itself; cached on the face
    per FFT size)."""
    lh, lw = shape
    key = ("spectra", round(cell, 9), size, lh, lw, turns)
    cached = face._masks.get(key)
    if cached is None:
        masks = _turned_masks(face, cell=cell, size=size, turns=turns)
        cached = face._masks[key] = np.conj(scipy.fft.rfft2(masks, s=(lh, lw), workers=-1))
    return cached


def _turned_masks(face: Face, *, cell: float, size: int, turns: int) -> np.ndarray:
    """The face's material turned every step, ``(steps, size, size)``: one mask rasterised
    4 x finer, turned (bilinear) and averaged down to each cell (cached on the face, the
    same for every FFT size)."""
    import cv2

    key = ("turned", round(cell, 9), size, turns)
    cached = face._masks.get(key)
    if cached is not None:
        return cached
    sub = 4
    fine = face.mask(cell / sub, size * sub)
    centre = (size * sub / 2.0 - 0.5, size * sub / 2.0 - 0.5)
    count = max(1, round(360.0 / turns / ANGLE_STEP_DEG))
    masks = np.empty((count, size, size), np.float32)
    for k in range(count):
        # cv2 turns clockwise in (x right, y down) for a positive angle, which in the
        # mask's (u = column, v = row) axes is a counter-clockwise turn by -angle.
        turn = cv2.getRotationMatrix2D(centre, -k * ANGLE_STEP_DEG, 1.0)
        turned = cv2.warpAffine(fine, turn, fine.shape[::-1], flags=cv2.INTER_LINEAR)
        masks[k] = cv2.resize(turned, (size, size), interpolation=cv2.INTER_AREA)
    face._masks[key] = masks
    return masks


def _align_edges(edges_2d: np.ndarray, face: Face, *, angle: float, shift: np.ndarray):
    """2-D ICP of the face's outline onto the region's down-step edges."""
    from scipy.spatial import cKDTree

    theta, t = angle, np.asarray(shift, np.float64)
    if len(edges_2d) < 8:
        return theta, t
    tree = face._masks.get("tree")
    if tree is None:
        tree = cKDTree(face.outline_uv)
        face._masks["tree"] = tree
    for radius in (8.0, 6.0, 4.0, 3.0, 2.0, 2.0, 1.5, 1.5, 1.5, 1.5):
        rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        local = (edges_2d - t) @ rot  # region -> face coordinates
        d, idx = tree.query(local, distance_upper_bound=radius)
        ok = np.isfinite(d)
        if ok.sum() < 8:
            break
        src = face.outline_uv[idx[ok]]  # face coordinates
        dst = edges_2d[ok]
        theta, t = _procrustes_2d(src, dst)
    return theta, t


#: The fine alignment uses at most about this many points near the outline.
_MAX_FIT_POINTS = 1500
#: Points on the region's plane outside the region count as the part's own within this of
#: the outline found at the first width, mm.
PLANE_REACH_MM = 1.0


def _align_points(frame: RegionFrame, face: Face, *, theta: float, shift: np.ndarray):
    """Refine the turn and shift on the scan's own points: those on the plane should lie on
    the face's material, those seen beyond it off it (a logistic fit of the outline, with
    a narrowing width); a fraction of the point spacing, where the pixels give one pixel.
    Returns the turn, the shift and the mean loss at the finest width."""
    sdf, corner, cell = face.sdf()
    through_2d = frame.raw_through_2d
    pts = np.concatenate([frame.raw_on_2d, through_2d])
    sign = np.concatenate([np.ones(len(frame.raw_on_2d)), -np.ones(len(through_2d))])
    if len(frame.raw_on_2d) < 20:
        return theta, shift, math.inf, math.inf

    def at(q):
        return bilinear(sdf, (q[:, ::-1] - corner) / cell - 0.5, cell)

    x = np.array([theta, shift[0], shift[1]], np.float64)
    mean_loss, last = math.inf, None
    for stage, width in enumerate((1.2, 0.4)):
        c, s_ = math.cos(x[0]), math.sin(x[0])
        rot = np.array([[c, -s_], [s_, c]])
        if stage == 1 and len(frame.raw_plane_2d):
            # The part's own surface seen beyond the region joins: the points on the plane
            # inside the posed outline or within PLANE_REACH_MM of it.  That is the part on
            # the other side of a part lying across it, and its rim: the pixels at an edge
            # mix the part and what lies beyond, so the region stops short of the edge
            # while the points seen past it reach the edge; without its rim the outline
            # would be drawn inwards into that gap.
            d_plane, _, _ = at((frame.raw_plane_2d - x[1:]) @ rot)
            mine = frame.raw_plane_2d[d_plane < PLANE_REACH_MM]
            pts = np.concatenate([pts, mine])
            sign = np.concatenate([sign, np.ones(len(mine))])
        d0, _, _ = at((pts - x[1:]) @ rot)
        band = np.flatnonzero(np.abs(d0) < 4.0 * width + 2.0)
        band = band[:: max(1, len(band) // _MAX_FIT_POINTS)]
        p, sg = pts[band], sign[band]
        if len(p) < 20:
            break

        x_new, total = _newton(x, p, sg=sg, width=width, at=at)
        if np.all(np.isfinite(x_new)):
            x = x_new
            mean_loss = total / len(p)
            last = (p, sg, width)
    sigma = _pose_sigma(last, x, face, at) if last is not None else math.inf
    return float(x[0]), x[1:].copy(), mean_loss, sigma


#: The logistic fit's Newton iterations, at most, and the step (turn at the face's
#: radius, and shift) below which it has converged, mm.
_NEWTON_STEPS = 8
_NEWTON_TOL_MM = 1e-3


def _newton(x: np.ndarray, p: np.ndarray, *, sg: np.ndarray, width: float, at):
    """Minimise the logistic loss ``sum(log(1 + exp(z)))`` over (theta, tx, ty) from *x*:
    Gauss-Newton steps (the Hessian of the loss in ``z``, ``sigmoid'(z)``, times the
    outer products of the gradients of ``z``), halved until the loss falls.  Returns
    the minimiser and the loss there."""

    def terms(v):
        z, jac = _outline_terms(v, p, sg=sg, width=width, at=at)
        return z, jac * (sg / width)[:, None]

    def loss(z):
        return float(np.logaddexp(0.0, z).sum())

    radius = float(np.abs(p - x[1:]).max()) + 1.0  # the turn's lever, mm
    z, dz = terms(x)
    value = loss(z)
    for _ in range(_NEWTON_STEPS):
        sig = 0.5 * (1.0 + np.tanh(0.5 * z))
        grad = dz.T @ sig
        hess = (dz * (sig * (1.0 - sig))[:, None]).T @ dz
        hess += 1e-9 * (np.trace(hess) + 1.0) * np.eye(3)
        try:
            step = -np.linalg.solve(hess, grad)
        except np.linalg.LinAlgError:
            break
        for _ in range(6):
            z_new, dz_new = terms(x + step)
            value_new = loss(z_new)
            if value_new <= value:
                break
            step = 0.5 * step
        else:
            break
        x, z, dz, value = x + step, z_new, dz_new, value_new
        if math.hypot(step[0] * radius, float(np.linalg.norm(step[1:]))) < _NEWTON_TOL_MM:
            break
    return x, value


def _outline_terms(v: np.ndarray, p: np.ndarray, *, sg: np.ndarray, width: float, at):
    """The logistic fit's terms at the turn and shift *v* = (theta, tx, ty): each point's
    ``z`` (its signed distance to the turned outline, by side and width) and the signed
    distance's derivative by (theta, tx, ty), ``(N, 3)``."""
    c, s_ = math.cos(v[0]), math.sin(v[0])
    rot = np.array([[c, -s_], [s_, c]])
    rel = p - v[1:]
    d, gx, gy = at(rel @ rot)
    g = np.stack([gx, gy], axis=1)
    # q = R^T (p - t): dq/dt = -R^T, dq/dtheta = dR^T/dtheta (p - t)
    drot = np.array([[-s_, -c], [c, -s_]])
    jac = np.concatenate([np.sum(g * (rel @ drot), axis=1, keepdims=True), -(g @ rot.T)], axis=1)
    return sg * d / width, jac


def _pose_sigma(last, x: np.ndarray, face: Face, at) -> float:
    """How far the fitted outline could be off, mm: the turn's and the shift's standard
    deviations from the inverse of the logistic fit's Fisher information (the points'
    labels on either side of the outline are what fix it), the turn's at the face's
    radius; the larger way, combined."""
    p, sg, width = last
    z, jac = _outline_terms(x, p, sg=sg, width=width, at=at)
    sig = 0.5 * (1.0 + np.tanh(0.5 * z))
    weight = sig * (1.0 - sig) / width**2
    info = (jac * weight[:, None]).T @ jac
    try:
        cov = np.linalg.inv(info + 1e-9 * np.eye(3))
    except np.linalg.LinAlgError:
        return math.inf
    shift = float(np.sqrt(max(np.linalg.eigvalsh(cov[1:, 1:]).max(), 0.0)))
    turn = float(np.sqrt(max(cov[0, 0], 0.0))) * face.radius_mm
    return math.hypot(shift, turn)


def _procrustes_2d(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray]:
    """The turn and shift that best map *src* onto *dst* (least squares)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    sxx = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    sxy = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    theta = math.atan2(sxy, sxx)
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    return theta, md - rot @ ms


def _pose(frame: RegionFrame, object_from_face: np.ndarray, *, theta: float, shift) -> np.ndarray:
    """``world_from_object`` for the face turned by *theta* and moved by *shift* in the plane."""
    turn = np.eye(4)
    c, s = math.cos(theta), math.sin(theta)
    turn[:2, :2] = [[c, -s], [s, c]]
    turn[:2, 3] = shift
    face_from_object = np.linalg.inv(object_from_face)
    return frame.world_from_plane() @ turn @ face_from_object


#: The point-to-plane ICP's pairing radius, step by step, mm.
_ICP_RADII_MM = (8.0, 5.0, 3.0, 2.0, 1.5, 1.0)


def refine_surface(scene: ScanScene, samples_mm: np.ndarray, world_from_object: np.ndarray,
                   *, iterations: int = len(_ICP_RADII_MM)) -> np.ndarray:  # fmt: skip
    """Point-to-plane ICP of the part's surface samples that the scan sees, onto the range
    image's points and normals, in 3-D.

    For a bent part (a bracket, a channel) the faces at an angle fix what one face's
    outline leaves loose (a channel's floor is bounded by its own flanges, covering its
    edges).  Each step pairs every sample with the nearest seen pixel within a radius that
    shrinks from 8 to 1 mm and solves the linearised least squares with a small damping
    (a flat part leaves its in-plane motion to the damping: it does not slide).  Motions
    the surface does not fix (a channel along its axis, whose ends are seen edge-on) are
    left as the outline fit put them (:func:`_constrained_step`).
    """
    from scipy.spatial.transform import Rotation

    pose = world_from_object.copy()
    target, normals = scene.surface
    if len(target) < 50:
        return pose
    tree = scene.surface_tree()
    for radius in _ICP_RADII_MM[:iterations]:
        x = samples_mm @ pose[:3, :3].T + pose[:3, 3]
        d, idx = tree.query(x, distance_upper_bound=radius, workers=-1)
        ok = np.isfinite(d)
        if ok.sum() < 30:
            break
        p, qq, n = x[ok], target[idx[ok]], normals[idx[ok]]
        centre = p.mean(axis=0)
        pc = p - centre
        a = np.concatenate([np.cross(pc, n), n], axis=1)
        r = np.einsum("ij,ij->i", qq - p, n)
        step = _constrained_step(a, r, radius_mm=float(np.linalg.norm(pc, axis=1).max()) + 1e-9)
        if not np.isfinite(step).all():
            break
        turn = Rotation.from_rotvec(step[:3]).as_matrix()
        move = np.eye(4)
        move[:3, :3] = turn
        move[:3, 3] = centre + step[3:] - turn @ centre
        pose = move @ pose
        if np.linalg.norm(step[:3]) < 1e-6 and np.linalg.norm(step[3:]) < 1e-4:
            break
    return pose


#: A motion the point-to-plane pairs fix less than this share of the best-fixed one (with
#: turns measured at the samples' radius) is not moved along.
_WEAK_MOTION = 0.02


def _constrained_step(a: np.ndarray, r: np.ndarray, *, radius_mm: float) -> np.ndarray:
    """The damped least-squares step of ``a x = r`` (x: a small turn, then a shift), only
    along the motions the pairs fix: in units where a turn moves the farthest sample as
    far as a shift, the eigenvectors of the normal matrix with at least
    :data:`_WEAK_MOTION` of the largest eigenvalue (a degeneracy-aware Gauss-Newton step)."""
    scale = np.array([radius_mm] * 3 + [1.0] * 3)
    b = a / scale  # columns: turn x radius, shift
    ata = b.T @ b
    values, vectors = np.linalg.eigh(ata)
    keep = values >= _WEAK_MOTION * values[-1]
    projected = vectors[:, keep] @ ((vectors[:, keep].T @ (b.T @ r)) / values[keep])
    return projected / scale
