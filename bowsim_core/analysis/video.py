"""High-speed video of a bowed string -> trace CSV (``bowsim track VIDEO``).

Frames: an image sequence (a folder or glob of TIFF/PNG files, 8-16 bit, imageio) or an
AVI/MP4 container (the ffmpeg shipped by imageio-ffmpeg, decoded to 16-bit grey). The user
marks once, in a YAML geometry sidecar, a line across the string per polarisation (pixel
(column, row); start -> end is +X or +Y of spec §2) and the scale [mm/px]. Per frame the
profile along the line (averaged over a band along the string) loses its static background
(temporal median) scaled by the frame's illumination gain, then a least-squares Gaussian
(offset, amplitude, centre, width; started at the peak's centroid) gives the sub-pixel centre.
Confidence per frame: the fit's R^2 in its window (0 where the fit failed; such frames are
interpolated). Output: a trace CSV of :mod:`bowsim_core.analysis.trace` (what ``bowsim compare``
reads) and ``<trace>.confidence.csv`` (time, confidence and contrast-to-noise per line).
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy import ndimage, sparse

from bowsim_core.analysis.trace import VideoTrace, write_trace
from bowsim_core.errors import DataFileError, ParameterError, show
from bowsim_core.io import outputs
from bowsim_core.io.outputs import InputPath, OutputPath
from bowsim_core.model.params import BETA_RANGE

IMAGE_SUFFIXES = (".tif", ".tiff", ".png")
CONTAINER_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv")
GEOMETRY_KEYS = ("lines", "angles_deg", "mm_per_px", "known_length", "position", "band_px",
                 "frame_rate", "beta", "synthetic", "description")
#: The direction in the string's X-Y plane (spec §2) that a line named x or y measures [deg].
AXIS_ANGLES = {"x": 0.0, "y": 90.0}
#: Two views give X and Y only if their directions differ by at least this much [deg].
MIN_VIEW_SEPARATION_DEG = 15.0
_LINE_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
#: Default width of the averaging band along the string [px].
BAND_PX = 15.0
#: Gauss-Newton iterations of the profile fit; half-window in string widths sigma.
FIT_ITERATIONS, FIT_HALF_WINDOW = 12, 3.0
MIN_FRAMES = 16


# ---------------------------------------------------------------------------------------------
# Frames


@dataclass(frozen=True)
class Video:
    """A readable video: ``n_frames`` frames of ``shape`` (rows, columns) px.

    :param frame_rate: from the container [Hz], None for image sequences.
    :param files: the image files of a sequence, in order (empty for a container).
    :param array: frames held in memory (:meth:`from_array`), else None.
    """

    path: str
    n_frames: int
    shape: tuple[int, int]
    frame_rate: float | None
    files: tuple[str, ...] = ()
    array: np.ndarray | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_array(cls, frames: np.ndarray, frame_rate: float | None = None,
                   label: str = "<memory>") -> Video:
        """Frames (n, rows, columns) already in memory, e.g. rendered ones."""
        return cls(label, len(frames), tuple(frames.shape[1:]), frame_rate, array=frames)

    def frames(self) -> Iterator[np.ndarray]:
        """Yield the frames as float64 grey images (colour: mean of the channels)."""
        if self.array is not None:
            yield from (f.astype(np.float64) for f in self.array)
            return
        if self.files:
            import imageio.v3 as iio

            for f in self.files:
                yield _grey(_read_image(iio, f), f)
            return
        import imageio_ffmpeg

        gen = imageio_ffmpeg.read_frames(self.path, pix_fmt="gray16le", bits_per_pixel=16)
        try:
            next(gen)  # the metadata
            h, w = self.shape
            for buf in gen:
                yield np.frombuffer(buf, dtype="<u2").reshape(h, w).astype(np.float64)
        except (OSError, RuntimeError) as exc:
            raise DataFileError(self.path, None, f"decoding failed ({exc})") from exc
        finally:
            gen.close()


def _read_image(iio, path: str) -> np.ndarray:
    try:
        return np.asarray(iio.imread(path))
    except Exception as exc:  # noqa: BLE001 (imageio/pillow raise assorted types)
        raise DataFileError(path, None, f"not a readable image ({exc})") from exc


def _grey(img: np.ndarray, path: str) -> np.ndarray:
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    if img.ndim != 2:
        raise DataFileError(path, None, f"image of shape {img.shape}; expected a 2-D grey or "
                            "colour frame")
    return img.astype(np.float64)


def open_video(path: str | os.PathLike) -> Video:
    """Open a folder or glob of TIFF/PNG frames, or an AVI/MP4 (MOV, MKV) file.

    :raises DataFileError: no such file, no frames, unreadable or unequal frames.
    """
    path = str(path)
    suffix = Path(path).suffix.lower()
    if os.path.isdir(path) or glob.has_magic(path):
        pattern = os.path.join(path, "*") if os.path.isdir(path) else path
        files = tuple(sorted(f for f in glob.glob(pattern)
                             if Path(f).suffix.lower() in IMAGE_SUFFIXES))
        if not files:
            raise DataFileError(path, None, "no TIFF/PNG frames (" +
                                ", ".join(IMAGE_SUFFIXES) + ") found")
        import imageio.v3 as iio

        first = _grey(_read_image(iio, files[0]), files[0])
        return Video(path, len(files), first.shape, None, files)
    if not os.path.isfile(path):
        raise DataFileError(path, None, "no such video file or frame folder")
    if suffix in IMAGE_SUFFIXES:
        raise DataFileError(path, None, "a single image; give the folder or a glob "
                            "('frames/*.tif') of the sequence")
    if suffix not in CONTAINER_SUFFIXES:
        raise DataFileError(path, None, f"unknown video type {suffix!r}; allowed: a folder or "
                            f"glob of {', '.join(IMAGE_SUFFIXES)} frames, or "
                            f"{', '.join(CONTAINER_SUFFIXES)}")
    import imageio_ffmpeg

    try:
        gen = imageio_ffmpeg.read_frames(path, pix_fmt="gray16le", bits_per_pixel=16)
        meta = next(gen)
        gen.close()
        n, _ = imageio_ffmpeg.count_frames_and_secs(path)
    except (OSError, RuntimeError, StopIteration) as exc:
        raise DataFileError(path, None, "not a readable video: " +
                            (str(exc).strip().splitlines() or ["ffmpeg failed"])[-1]) from exc
    w, h = meta["size"]
    return Video(path, int(n), (int(h), int(w)), _container_rate(path))


def _container_rate(path: str) -> float | None:
    """Return the frame rate [Hz] the container stores, or None.

    ffmpeg writes 20000 as ``20k fps``. High-speed cameras often store a playback rate in AVI:
    give the recording rate.
    """
    import imageio_ffmpeg

    err = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", path],
                         capture_output=True, text=True, check=False).stderr
    m = re.search(r"Video:.*?(\d+(?:\.\d+)?)(k?) fps", err)
    return float(m.group(1)) * (1000 if m.group(2) else 1) if m else None


# ---------------------------------------------------------------------------------------------
# Geometry


@dataclass(frozen=True)
class Geometry:
    """Where and how to track.

    :param lines: name -> ((col0, row0), (col1, row1)) [px]: a line across the string, from
        its start to its end the + direction of what it measures.
    :param angles_deg: name -> the direction in the string's X-Y plane (spec §2, from +X
        towards +Y) that the line measures [deg]: a view sees u = X cos(theta) + Y sin(theta).
        Lines named ``x`` and ``y`` measure 0 and 90 (:data:`AXIS_ANGLES`); any other name
        needs its angle, e.g. two diagonal views at +-45 deg, or a view and its mirror image
        in one frame. X and Y are then solved for from every line (:meth:`solve`).
    :param mm_per_px: image scale [mm/px]. :param position: tracked point from the bridge [m].
    :param band_px: width of the band along the string averaged into the profile [px].
    :param frame_rate: [Hz], None: from the container.
    """

    lines: dict[str, tuple[tuple[float, float], tuple[float, float]]]
    mm_per_px: float
    position: float
    angles_deg: dict[str, float] = field(default_factory=dict)
    band_px: float = BAND_PX
    frame_rate: float | None = None
    beta: float | None = None
    synthetic: bool = False
    description: str = ""

    def angle(self, name: str) -> float:
        """Return the direction line ``name`` measures [deg]."""
        return self.angles_deg.get(name, AXIS_ANGLES.get(name, math.nan))

    def solve(self, u: dict[str, np.ndarray]) -> dict[str, np.ndarray | None]:
        """Solve for ``x`` and ``y`` (None where no line gives it) from each line's ``u``.

        ``u`` is each line's displacement [any unit; frames]: the axis lines as they are, views
        in other directions by least squares of u_k = X cos(theta_k) + Y sin(theta_k) over
        every line.
        """
        if set(self.lines) <= set(AXIS_ANGLES):
            return {c: u.get(c) for c in ("x", "y")}
        names = sorted(self.lines)
        th = np.radians([self.angle(n) for n in names])
        a = np.column_stack([np.cos(th), np.sin(th)])
        xy = np.linalg.lstsq(a, np.stack([u[n] for n in names]), rcond=None)[0]
        return {"x": xy[0], "y": xy[1]}

    def to_yaml(self) -> str:
        """Return the sidecar text (:func:`load_geometry` reads it back)."""
        d = {"lines": {c: [list(map(float, p)) for p in ln] for c, ln in self.lines.items()}}
        if self.angles_deg:
            d["angles_deg"] = {c: float(a) for c, a in self.angles_deg.items()}
        d.update(mm_per_px=self.mm_per_px, position=self.position, band_px=self.band_px)
        for k in ("frame_rate", "beta"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.synthetic:
            d["synthetic"] = True
        if self.description:
            d["description"] = self.description
        return ("# bowsim track geometry: pixel (column, row); each line's start -> end is + "
                "of its component\n" + yaml.safe_dump(d, sort_keys=False))


def _positive(where: str, key: str, value, hi: float = math.inf) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DataFileError(where, None, f"{key} = {value!r} is not a number") from None
    if not (0 < v < hi):
        raise DataFileError(where, None, f"{key} = {show(v)} is outside the allowed range "
                            f"(0, {hi:g})")
    return v


def _point(where: str, key: str, p) -> tuple[float, float]:
    if not (isinstance(p, list | tuple) and len(p) == 2):
        raise DataFileError(where, None, f"{key} = {p!r} is not a [column, row] pair")
    try:
        c, r = float(p[0]), float(p[1])
    except (TypeError, ValueError):
        raise DataFileError(where, None, f"{key} = {p!r} is not a [column, row] pair "
                            "of numbers") from None
    return c, r


def geometry_from_dict(d: dict, where: str = "<geometry>") -> Geometry:
    """Validate a geometry mapping (the YAML sidecar's keys, :data:`GEOMETRY_KEYS`).

    The scale is ``mm_per_px`` or ``known_length: {mm: <length>, px: <its length in px>}``.
    """
    if not isinstance(d, dict):
        raise DataFileError(where, None, "must be a mapping of geometry keys")
    unknown = sorted(set(d) - set(GEOMETRY_KEYS))
    if unknown:
        raise DataFileError(where, None, f"unknown key {unknown[0]!r}; allowed: "
                            f"{', '.join(GEOMETRY_KEYS)}")
    for k in ("lines", "position"):
        if k not in d:
            raise DataFileError(where, None, f"key {k!r} is missing")
    lines = d["lines"]
    if not (isinstance(lines, dict) and lines
            and all(isinstance(c, str) and _LINE_NAME.match(c) for c in lines)):
        raise DataFileError(where, None, f"lines = {lines!r}: a mapping of line names (x, y, "
                            "or any lower-case name with angles_deg) to [[col0, row0], "
                            "[col1, row1]]")
    angles = _angles(where, d.get("angles_deg", {}), lines)
    out = {}
    for c, ln in lines.items():
        if not (isinstance(ln, list | tuple) and len(ln) == 2):
            raise DataFileError(where, None, f"lines.{c} = {ln!r} is not [[col0, row0], "
                                "[col1, row1]]")
        p0, p1 = _point(where, f"lines.{c}[0]", ln[0]), _point(where, f"lines.{c}[1]", ln[1])
        if math.dist(p0, p1) < 8:
            raise DataFileError(where, None, f"lines.{c} = {ln!r} is {math.dist(p0, p1):.3g} "
                                "px long; at least 8 px are needed")
        out[c] = (p0, p1)
    if ("mm_per_px" in d) == ("known_length" in d):
        raise DataFileError(where, None, "give the scale as exactly one of mm_per_px or "
                            "known_length: {mm: ..., px: ...}")
    if "mm_per_px" in d:
        scale = _positive(where, "mm_per_px", d["mm_per_px"])
    else:
        kl = d["known_length"]
        if not (isinstance(kl, dict) and set(kl) == {"mm", "px"}):
            raise DataFileError(where, None, f"known_length = {kl!r} is not {{mm: ..., px: ...}}")
        scale = (_positive(where, "known_length.mm", kl["mm"])
                 / _positive(where, "known_length.px", kl["px"]))
    syn = d.get("synthetic", False)
    if not isinstance(syn, bool):
        raise DataFileError(where, None, f"synthetic = {syn!r} is not one of true, false")
    return Geometry(
        lines=out, angles_deg=angles, mm_per_px=scale,
        position=_positive(where, "position", d["position"]),
        band_px=_positive(where, "band_px", d.get("band_px", BAND_PX)),
        frame_rate=(None if d.get("frame_rate") is None
                    else _positive(where, "frame_rate", d["frame_rate"])),
        beta=None if d.get("beta") is None else _positive(where, "beta", d["beta"], BETA_RANGE[1]),
        synthetic=syn, description=str(d.get("description", "")))


def _angles(where: str, given, lines: dict) -> dict[str, float]:
    """Return ``angles_deg``, checked.

    One per line not named x or y, none that contradicts an axis name, and a single line
    measuring an axis or two directions at least :data:`MIN_VIEW_SEPARATION_DEG` apart.
    """
    if not isinstance(given, dict) or set(given) - set(lines):
        raise DataFileError(where, None, f"angles_deg = {given!r}: a mapping of line names "
                            f"({', '.join(lines)}) to degrees")
    out = {}
    for c, a in given.items():
        try:
            v = float(a)
        except (TypeError, ValueError):
            raise DataFileError(where, None, f"angles_deg.{c} = {a!r} is not a number"
                                ) from None
        if not (-180.0 <= v <= 180.0):
            raise DataFileError(where, None, f"angles_deg.{c} = {show(v)} is outside the "
                                "allowed range [-180, 180] deg")
        if c in AXIS_ANGLES and v != AXIS_ANGLES[c]:
            raise DataFileError(where, None, f"angles_deg.{c} = {show(v)}: a line named {c} "
                                f"measures {AXIS_ANGLES[c]:g} deg (allowed: {AXIS_ANGLES[c]:g}, "
                                "or another name for another direction)")
        out[c] = v
    missing = [c for c in lines if c not in AXIS_ANGLES and c not in out]
    if missing:
        raise DataFileError(where, None, f"angles_deg.{missing[0]} is missing: a line not "
                            "named x or y needs the direction it measures in the X-Y plane "
                            "[deg]")
    deg = [out.get(c, AXIS_ANGLES.get(c)) for c in lines]
    if len(lines) == 1 and next(iter(lines)) not in AXIS_ANGLES:
        raise DataFileError(where, None, f"one line at angles_deg = {show(deg[0])} sees "
                            "X cos(theta) + Y sin(theta) only; give a second view (or its "
                            "mirror image) in another direction, or name the line x or y")
    sep = max(abs(math.sin(math.radians(a - b))) for a in deg for b in deg)
    if len(lines) > 1 and sep < math.sin(math.radians(MIN_VIEW_SEPARATION_DEG)):
        raise DataFileError(where, None, f"the lines' directions ({', '.join(map(show, deg))} "
                            f"deg) differ by less than {MIN_VIEW_SEPARATION_DEG:g} deg: X and "
                            "Y cannot be told apart")
    return out


def load_geometry(path: str | os.PathLike) -> Geometry:
    """Read a geometry sidecar (see :class:`Geometry`, :func:`geometry_from_dict`)."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, None, "no such geometry file")
    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise DataFileError(path, None, f"not valid YAML ({exc})") from exc
    return geometry_from_dict(d, str(path))


def sample_grid(p0, p1, band_px: float) -> np.ndarray:
    """Return the sampling points [px] (2, n_s, n_band) as (row, column).

    Every 1 px along the line from ``p0`` to ``p1`` (column, row), across a band ``band_px``
    wide perpendicular to it.
    """
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    length = float(np.hypot(*(p1 - p0)))
    u = (p1 - p0) / length
    nrm = np.array([-u[1], u[0]])
    s = np.arange(int(math.floor(length)) + 1, dtype=np.float64)
    o = np.arange(int(round(band_px))) - 0.5 * (int(round(band_px)) - 1)
    pts = p0 + s[:, None, None] * u + o[None, :, None] * nrm  # (n_s, n_band, [col, row])
    return np.stack([pts[..., 1], pts[..., 0]])


def profile_operator(grid: np.ndarray, shape: tuple[int, int]) -> sparse.csr_matrix:
    """Build the sparse (n_s, rows*columns) matrix that samples the profile along the line.

    Times a flattened frame it is the profile along the line, bilinear interpolation at the
    points of ``grid`` (:func:`sample_grid`) averaged over the band.
    """
    h, w = shape
    r, c = grid[0].ravel(), grid[1].ravel()
    r0 = np.clip(np.floor(r).astype(np.int64), 0, h - 2)
    c0 = np.clip(np.floor(c).astype(np.int64), 0, w - 2)
    fr, fc = r - r0, c - c0
    n_s, n_band = grid.shape[1], grid.shape[2]
    col = np.repeat(np.arange(n_s), n_band)
    idx, wts = [], []
    for dr, dc, wt in ((0, 0, (1 - fr) * (1 - fc)), (0, 1, (1 - fr) * fc),
                       (1, 0, fr * (1 - fc)), (1, 1, fr * fc)):
        idx.append((r0 + dr) * w + c0 + dc)
        wts.append(wt / n_band)
    return sparse.csr_matrix((np.concatenate(wts), (np.tile(col, 4), np.concatenate(idx))),
                             shape=(n_s, h * w))


def check_inside(geom: Geometry, shape: tuple[int, int], where: str) -> None:
    """Check every sampling point of every line (band included) is inside the frame.

    Else raise an error of one line naming the line, its value and the frame.
    """
    h, w = shape
    for c, (p0, p1) in geom.lines.items():
        g = sample_grid(p0, p1, geom.band_px)
        if g[0].min() < 0 or g[0].max() > h - 1 or g[1].min() < 0 or g[1].max() > w - 1:
            raise ParameterError(
                f"lines.{c}", [list(p0), list(p1)], f"columns [0, {w - 1}], rows [0, {h - 1}]",
                message=f"lines.{c} = {[list(p0), list(p1)]} px with a band of "
                        f"{show(geom.band_px)} px leaves the {w} x {h} px frame of {where} "
                        f"(allowed: columns [0, {w - 1}], rows [0, {h - 1}])")


# ---------------------------------------------------------------------------------------------
# Tracking


@dataclass
class LineTrack:
    """The string along one line, per frame.

    ``position`` [px from the line start], ``confidence`` (R^2 of the fit, 0 where it failed),
    ``cnr`` (fitted amplitude / residual s.d.) per frame.
    """

    position: np.ndarray
    confidence: np.ndarray
    cnr: np.ndarray
    failed: int = 0


def remove_background(profiles: np.ndarray) -> np.ndarray:
    """Subtract the static background from profiles (frames x samples).

    The result is the profiles minus the static background (temporal median per sample)
    scaled by each frame's illumination gain (median profile / median background).
    """
    bg = np.median(profiles, axis=0)
    ref = float(np.median(bg))
    gain = np.median(profiles, axis=1) / ref if ref > 0 else np.ones(len(profiles))
    return profiles - gain[:, None] * bg[None, :]


def fit_string(r: np.ndarray, source: str = "<profiles>") -> LineTrack:
    """Fit the sub-pixel centre of the string in background-free profiles ``r``.

    ``r`` is frames x samples: centroid about each frame's peak, then a Gauss-Newton fit of
    b + A exp(-(s-mu)^2/2w^2) in a window of +-FIT_HALF_WINDOW w (w: the median width of the
    first pass).
    """
    n_f, n_s = r.shape
    s = np.arange(n_s, dtype=np.float64)
    rows = np.arange(n_f)
    k = np.argmax(ndimage.uniform_filter1d(r, 3, axis=1), axis=1)
    # first pass: centroid and second moment over +-6 px of the peak
    win = np.clip(k[:, None] + np.arange(-6, 7)[None, :], 0, n_s - 1)
    v = np.maximum(r[rows[:, None], win], 0)
    tot = np.maximum(v.sum(axis=1), 1e-300)
    mu = (v * win).sum(axis=1) / tot
    var = (v * (win - mu[:, None]) ** 2).sum(axis=1) / tot
    width = max(0.5, float(np.sqrt(np.median(var))))
    hw = int(math.ceil(FIT_HALF_WINDOW * width)) + 1
    lo = np.clip(np.rint(mu).astype(int) - hw, 0, max(0, n_s - 2 * hw - 1))
    idx = lo[:, None] + np.arange(2 * hw + 1)[None, :]
    idx = np.minimum(idx, n_s - 1)
    y, x = r[rows[:, None], idx], s[idx]
    b, a, w = y.min(axis=1), y.max(axis=1) - y.min(axis=1), np.full(n_f, width)
    for _ in range(FIT_ITERATIONS):  # Gauss-Newton on (b, A, mu, w), all frames at once
        z = (x - mu[:, None]) / w[:, None]
        g = np.exp(-0.5 * z * z)
        res = y - (b[:, None] + a[:, None] * g)
        jac = np.stack([np.ones_like(g), g, a[:, None] * g * z / w[:, None],
                        a[:, None] * g * z * z / w[:, None]], axis=2)
        jtj = np.einsum("fsi,fsj->fij", jac, jac) + 1e-9 * np.eye(4)
        step = np.linalg.solve(jtj, np.einsum("fsi,fs->fi", jac, res)[..., None])[..., 0]
        step[:, 2] = np.clip(step[:, 2], -1.0, 1.0)
        b, a, mu = b + step[:, 0], a + step[:, 1], mu + step[:, 2]
        w = np.clip(w + np.clip(step[:, 3], -0.5 * w, 0.5 * w), 0.3, 4 * width + 1)
    model = b[:, None] + a[:, None] * np.exp(-0.5 * ((x - mu[:, None]) / w[:, None]) ** 2)
    ss_res = ((y - model) ** 2).sum(axis=1)
    ss_tot = np.maximum(((y - y.mean(axis=1, keepdims=True)) ** 2).sum(axis=1), 1e-300)
    conf = np.clip(1.0 - ss_res / ss_tot, 0.0, 1.0)
    cnr = a / np.sqrt(np.maximum(ss_res / max(1, idx.shape[1] - 4), 1e-300))
    ok = np.isfinite(mu) & (a > 0) & (mu >= x[:, 0]) & (mu <= x[:, -1])
    conf[~ok] = 0.0
    if ok.sum() < 2:
        raise DataFileError(source, None, "no string found along the line (fit failed in "
                            f"{n_f - int(ok.sum())} of {n_f} frames)")
    mu = np.where(ok, mu, np.interp(rows, rows[ok], mu[ok]))
    return LineTrack(mu, conf, np.where(ok, cnr, 0.0), int((~ok).sum()))


def track(video: Video, geom: Geometry, *, frame_rate: float | None = None,
          progress: bool = False) -> tuple[VideoTrace, dict[str, LineTrack]]:
    """Track the string along each line of ``geom`` in every frame of ``video``.

    :param frame_rate: [Hz], overrides the geometry's and the container's.
    :returns: the trace (displacement [m] along each line, SI; ``synthetic`` and ``beta``
        from the geometry) and the per-line tracks.
    """
    fr = frame_rate or geom.frame_rate or video.frame_rate
    if fr is None:
        raise ParameterError("frame_rate", None, "(0, inf) Hz", message=(
            f"frame_rate is unknown for the image sequence {video.path}: give --frame-rate "
            "or frame_rate in the geometry (allowed: (0, inf) Hz)"))
    if video.n_frames < MIN_FRAMES:
        raise DataFileError(video.path, None, f"{video.n_frames} frames; at least "
                            f"{MIN_FRAMES} are needed")
    check_inside(geom, video.shape, video.path)
    ops = {c: profile_operator(sample_grid(p0, p1, geom.band_px), video.shape)
           for c, (p0, p1) in geom.lines.items()}
    prof = {c: np.empty((video.n_frames, op.shape[0]), dtype=np.float64)
            for c, op in ops.items()}
    frames = video.frames()
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, total=video.n_frames, unit="frame", file=sys.stderr,
                      desc="bowsim track", disable=None)  # no bar when stderr is no TTY
    n = 0
    for img in frames:
        if n >= video.n_frames:
            raise DataFileError(video.path, None, f"more than the {video.n_frames} frames "
                                "counted were decoded")
        if img.shape != video.shape:
            raise DataFileError(video.path, None, f"frame {n} has shape {img.shape}, frame 0 "
                                f"{video.shape}")
        for c, op in ops.items():
            prof[c][n] = op @ img.ravel()
        n += 1
    if n != video.n_frames:
        raise DataFileError(video.path, None, f"{n} frames decoded, {video.n_frames} counted")
    tracks = {c: fit_string(remove_background(p), f"{video.path} (line {c})")
              for c, p in prof.items()}
    m_per_px = geom.mm_per_px * 1e-3
    comp = geom.solve({c: t.position * m_per_px for c, t in tracks.items()})
    desc = geom.description or f"tracked from {Path(video.path).name} by bowsim track"
    tr = VideoTrace(time=np.arange(n) / fr, x=comp["x"], y=comp["y"], quantity="displacement",
                    position=geom.position, frame_rate=fr, beta=geom.beta,
                    synthetic=geom.synthetic, description=desc, source=str(video.path))
    return tr, tracks


def write_confidence(path: str | os.PathLike, trace: VideoTrace,
                     tracks: dict[str, LineTrack]) -> None:
    """Per frame: time [s], and per line the confidence (R^2) and contrast-to-noise ratio."""
    cs = sorted(tracks)
    head = ",".join(["time"] + [f"{k}_{c}" for c in cs for k in ("confidence", "cnr")])
    cols = [trace.time] + [a for c in cs for a in (tracks[c].confidence, tracks[c].cnr)]
    rows = [",".join(f"{v:.6g}" for v in row) for row in zip(*cols, strict=True)]
    outputs.write_text(path, "\n".join([head, *rows]) + "\n")


def confidence_path(trace_path: str | os.PathLike) -> Path:
    """``clip.trace.csv`` -> ``clip.trace.confidence.csv``."""
    p = Path(trace_path)
    return p.with_name(p.stem + ".confidence.csv")


def default_paths(video: str) -> tuple[Path, Path]:
    """Return the geometry sidecar and the trace paths of ``video``.

    ``<stem>.track.yaml``, ``<stem>.trace.csv`` beside it (a folder: inside its parent, named
    after it).
    """
    p = Path(video.rstrip("/"))
    if glob.has_magic(str(p)):
        p = p.parent
    base = p.with_suffix("") if p.suffix.lower() in CONTAINER_SUFFIXES else p
    return base.with_name(base.name + ".track.yaml"), base.with_name(base.name + ".trace.csv")


def track_video(video_path: str, geometry_path: str | os.PathLike | None = None, *,
                frame_rate: float | None = None, progress: bool = True
                ) -> tuple[Path, VideoTrace, dict[str, LineTrack]]:
    """Track ``video_path`` with its sidecar (default ``<video>.track.yaml``, returned).

    With a progress bar: what ``bowsim track``, ``compare --track``, ``rrd --video`` and the
    bridge's ``--video`` run.
    """
    gpath = Path(geometry_path or default_paths(video_path)[0])
    tr, tracks = track(open_video(video_path), load_geometry(gpath), frame_rate=frame_rate,
                       progress=progress)
    return gpath, tr, tracks


def track_file(video_path: str, geometry_path: str | os.PathLike, out: str | os.PathLike, *,
               frame_rate: float | None = None, progress: bool = True
               ) -> tuple[VideoTrace, dict[str, LineTrack]]:
    """Run :func:`track_video`, then write the trace CSV ``out`` and its confidence CSV.

    The trace CSV is written in unit mm.
    """
    _, tr, tracks = track_video(video_path, geometry_path, frame_rate=frame_rate,
                                progress=progress)
    write_trace(out, tr, unit="mm")
    write_confidence(confidence_path(out), tr, tracks)
    return tr, tracks


def summary(trace: VideoTrace, tracks: dict[str, LineTrack]) -> str:
    """One line per line: frames, median confidence and CNR, failed frames."""
    out = []
    for c, t in sorted(tracks.items()):
        out.append(f"{c}: {t.position.size} frames at {trace.frame_rate:g} Hz, median "
                   f"confidence {np.median(t.confidence):.3f}, median CNR "
                   f"{np.median(t.cnr):.1f}, {t.failed} failed frames (interpolated)")
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# CLI


def _line(text: str) -> tuple[tuple[float, float], tuple[float, float]]:
    try:
        c0, r0, c1, r1 = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not COL0,ROW0,COL1,ROW1") from None
    return (c0, r0), (c1, r1)


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bowsim track``."""
    parser.add_argument("video", type=InputPath,
                        help="AVI/MP4 file, or a folder or quoted glob of TIFF/PNG frames")
    parser.add_argument("-g", "--geometry", type=InputPath, default=None,
                        help="geometry sidecar YAML (default <video>.track.yaml); with --line "
                             "it is written")
    parser.add_argument("-o", "--output", type=OutputPath, default=None,
                        help="trace CSV (default <video>.trace.csv); the confidence goes to "
                             "<output stem>.confidence.csv")
    parser.add_argument("--frame-rate", type=float, default=None,
                        help="frames per second [Hz] (default: the geometry's, else the file's)")
    parser.add_argument("--line", type=_line, action="append", default=None,
                        metavar="COL0,ROW0,COL1,ROW1",
                        help="mark a line across the string [px], start -> end = +X (a second "
                             "--line: +Y, from a second view); writes the geometry sidecar")
    parser.add_argument("--mm-per-px", type=float, default=None, help="scale [mm/px] (--line)")
    parser.add_argument("--position", type=float, default=None,
                        help="tracked point's distance from the bridge [m] (--line)")
    parser.add_argument("--band-px", type=float, default=BAND_PX,
                        help=f"band averaged along the string [px] (--line; default {BAND_PX:g})")


def run(args: argparse.Namespace) -> int:
    """``bowsim track VIDEO [-g GEOMETRY.yaml] [-o TRACE.csv] [--line ... --mm-per-px ...]``."""
    g_default, o_default = default_paths(args.video)
    gpath = Path(args.geometry or g_default)
    out = Path(args.output or o_default)
    if args.frame_rate is not None and not (0 < args.frame_rate < math.inf):
        raise ParameterError("frame_rate", args.frame_rate, "(0, inf) Hz")
    if args.line:
        if len(args.line) > 2:
            raise ParameterError("line", len(args.line), "1 (X) or 2 (X, then Y)",
                                 message=f"--line given {len(args.line)} times; allowed: 1 (X) "
                                         "or 2 (X, then Y)")
        for name in ("mm_per_px", "position"):
            if getattr(args, name) is None:
                raise ParameterError(name, None, "(0, inf)", message=f"--{name.replace('_', '-')}"
                                     " is required with --line (allowed: a number > 0)")
        lines = zip("xy", args.line, strict=False)  # the first line is X, a second Y
        d = {"lines": {c: [list(p0), list(p1)] for c, (p0, p1) in lines},
             "mm_per_px": args.mm_per_px, "position": args.position, "band_px": args.band_px}
        if args.frame_rate is not None:
            d["frame_rate"] = args.frame_rate
        geom = geometry_from_dict(d, "command line")
        check_inside(geom, open_video(args.video).shape, args.video)
        outputs.write_text(gpath, geom.to_yaml())
        print(f"geometry: wrote {gpath} (rerun: bowsim track {args.video} -g {gpath})")
    tr, tracks = track_file(args.video, gpath, out, frame_rate=args.frame_rate)
    print(summary(tr, tracks))
    print(f"trace:      {out}\nconfidence: {confidence_path(out)}")
    return 0

