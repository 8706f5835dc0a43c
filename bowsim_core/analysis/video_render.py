"""SYNTHETIC high-speed videos of a simulated string, to test ``bowsim track`` on.

A bright string on a dark background, seen across its X motion (spec §2: +X = +column): a
Gaussian line of s.d. ``sigma_px`` (string highlight and optical blur), integrated over each
pixel, slightly tilted; a background with a gradient; a slow illumination drift (both scaled);
motion blur (the mean of ``sub`` images over the exposure, centred on the frame time); white
noise of s.d. contrast / CNR; 16-bit counts. ``truth_px`` is the exposure-mean string centre
at the tracking row: what a perfect tracker would report. Every file written is labelled
SYNTHETIC (names, the geometry sidecar's ``synthetic: true`` and description).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import special

from bowsim_core.analysis.video import Geometry
from bowsim_core.io import outputs
from bowsim_core.io.data import data_file

EXAMPLE_DIR = data_file("")
EXAMPLE_VIDEO = EXAMPLE_DIR / "example_video_synthetic.mp4"


@dataclass(frozen=True)
class Scene:
    """The rendered image. Lengths in px, intensities in counts (16 bit).

    :param column0: string centre at zero displacement on the tracking row.
    :param tilt: string slope [px of column per px of row].
    :param cnr: contrast-to-noise ratio, ``contrast`` / noise s.d. (inf: no noise).
    :param gradient: background change across the frame, relative.
    :param drift: illumination gain 1 + drift sin(2 pi t / clip length).
    :param exposure: exposure time / frame interval, in [0, 1].
    """

    shape: tuple[int, int] = (64, 256)
    column0: float = 128.0
    tilt: float = 0.03
    sigma_px: float = 1.5
    contrast: float = 20000.0
    background: float = 3000.0
    gradient: float = 0.4
    drift: float = 0.15
    cnr: float = 10.0
    exposure: float = 0.5
    sub: int = 4
    mm_per_px: float = 0.01
    seed: int = 0

    @property
    def row(self) -> float:
        """The tracking row (the middle of the frame)."""
        return 0.5 * (self.shape[0] - 1)

    def geometry(self, position: float, frame_rate: float, margin: float = 20.0,
                 beta: float | None = None, description: str = "") -> Geometry:
        """Return a horizontal tracking line across the string, the scale and the label.

        The line is at :attr:`row` (``margin`` px from the frame's sides); the label is
        SYNTHETIC.
        """
        w = self.shape[1]
        return Geometry(lines={"x": ((margin, self.row), (w - 1 - margin, self.row))},
                        mm_per_px=self.mm_per_px, position=position, frame_rate=frame_rate,
                        beta=beta, synthetic=True,
                        description=description or f"SYNTHETIC video rendered by bowsim: {self}")


@dataclass(frozen=True)
class Rendered:
    """Rendered frames with their times and true string positions.

    ``frames`` (n, rows, columns) uint16; ``time`` [s] (mid-exposure); ``truth_px``
    (exposure-mean centre at the tracking row, columns).
    """

    frames: np.ndarray
    time: np.ndarray
    truth_px: np.ndarray


def render(t: np.ndarray, u: np.ndarray, frame_rate: float, n_frames: int, scene: Scene,
           t_start: float = 0.0) -> Rendered:
    """Render ``n_frames`` at ``frame_rate`` [Hz] from ``t_start`` [s] of the displacement ``u``.

    ``u`` [m] is sampled at times ``t`` [s] (linear interpolation between samples).
    """
    h, w = scene.shape
    ft = t_start + np.arange(n_frames) / frame_rate
    k = (np.arange(scene.sub) + 0.5) / scene.sub - 0.5
    ts = ft[:, None] + k[None, :] * scene.exposure / frame_rate   # (n, sub)
    c = scene.column0 + np.interp(ts, t, u) * 1e3 / scene.mm_per_px
    rows = np.arange(h, dtype=np.float64) - scene.row
    centre = c[:, :, None] + scene.tilt * rows[None, None, :]       # (n, sub, rows)
    # the string only within +-6 sigma of its centres: a window of nw columns per frame
    reach = 6 * scene.sigma_px + 1
    first = np.clip(np.floor(centre.min(axis=(1, 2)) - reach).astype(np.int64), 0, w - 1)
    nw = int(min(w, np.max(np.ceil(centre.max(axis=(1, 2)) + reach) - first)))
    first = np.minimum(first, w - nw)
    amp = scene.contrast * math.sqrt(2 * math.pi) * scene.sigma_px  # peak = contrast
    bg = scene.background * (1 + scene.gradient * (np.arange(w) / (w - 1) - 0.5))
    gain = 1 + scene.drift * np.sin(2 * np.pi * (ft - ft[0]) / (n_frames / frame_rate))
    rng = np.random.default_rng(scene.seed)
    noise = 0.0 if math.isinf(scene.cnr) else scene.contrast / scene.cnr
    frames = np.empty((n_frames, h, w), dtype=np.uint16)
    for i0 in range(0, n_frames, 256):  # chunks of frames: (chunk, sub, rows, nw) stays small
        sl = slice(i0, min(n_frames, i0 + 256))
        edges = first[sl, None, None, None] + np.arange(nw + 1) - 0.5
        cdf = special.ndtr((edges - centre[sl, :, :, None]) / scene.sigma_px)
        img = np.broadcast_to(bg, (len(ft[sl]), h, w)).copy()
        win = first[sl, None, None] + np.arange(nw)[None, None, :]
        np.put_along_axis(img, np.broadcast_to(win, img.shape[:2] + (nw,)),
                          np.take_along_axis(img, np.broadcast_to(win, img.shape[:2] + (nw,)),
                                             axis=2) + amp * np.diff(cdf, axis=3).mean(axis=1),
                          axis=2)
        img = gain[sl, None, None] * img
        if noise:
            img += rng.normal(0.0, noise, img.shape)
        frames[sl] = np.clip(np.rint(img), 0, 65535).astype(np.uint16)
    return Rendered(frames, ft, c.mean(axis=1))


def write_sequence(folder: str | os.PathLike, frames: np.ndarray, suffix: str = ".png") -> Path:
    """16-bit PNG or TIFF frames ``synthetic_00000<suffix>``... in ``folder`` (created)."""
    import imageio.v3 as iio

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        iio.imwrite(folder / f"synthetic_{i:05d}{suffix}", f)
    return folder


def write_container(path: str | os.PathLike, frames: np.ndarray, frame_rate: float,
                    crf: int = 10) -> Path:
    """Write ``frames`` as an MP4 or an AVI, tagged SYNTHETIC.

    An MP4 (H.264, 8-bit yuv420p, constant quality ``crf``: what browsers and Rerun play) or
    an AVI (FFV1, lossless 16-bit grey) of ``frames``, tagged SYNTHETIC.
    """
    import imageio_ffmpeg

    path = Path(path)
    n, h, w = frames.shape
    mp4 = path.suffix.lower() == ".mp4"
    meta = ["-metadata", "comment=SYNTHETIC video rendered by bowsim"]
    with outputs.atomic_output(path) as tmp:
        if mp4:
            gen = imageio_ffmpeg.write_frames(
                str(tmp), (w, h), pix_fmt_in="gray", pix_fmt_out="yuv420p", fps=frame_rate,
                codec="libx264", macro_block_size=1, quality=None, ffmpeg_log_level="error",
                output_params=["-crf", str(crf), *meta])
            data = [np.rint(f / 257.0).astype(np.uint8) for f in frames]
        else:
            gen = imageio_ffmpeg.write_frames(
                str(tmp), (w, h), pix_fmt_in="gray16le", pix_fmt_out="gray16le",
                fps=frame_rate, codec="ffv1", macro_block_size=1, quality=None,
                ffmpeg_log_level="error", output_params=meta)
            data = [f.astype("<u2") for f in frames]
        gen.send(None)
        for f in data:
            gen.send(np.ascontiguousarray(f).tobytes())
        gen.close()
    return path


def simulated_probe(duration: float = 0.4, v_b: float = 0.05, F: float = 0.4,
                    beta: float = 0.1) -> tuple[np.ndarray, np.ndarray, float]:
    """Run the base model (spec §3 defaults, §11 start) and return the probe's motion.

    Returns times [s], X displacement at the probe [m] at the output rate, and the probe's
    distance from the bridge [m].
    """
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import simulate

    params = ModelParams()
    out = simulate(params, duration, v_b=v_b, F=F, beta=beta).output
    return (np.arange(len(out.probe_displacement_x)) / out.sample_rate,
            np.asarray(out.probe_displacement_x), params.numerics.probe_position)


def write_example_video(path: str | os.PathLike = EXAMPLE_VIDEO, n_frames: int = 1000,
                        frame_rate: float = 20_000.0) -> Geometry:
    """Regenerate the shipped SYNTHETIC MP4 and its geometry sidecar (deterministic).

    The last ``n_frames`` of a 0.4 s base-model Helmholtz run at beta = 0.1, CNR 20.
    """
    from bowsim_core.analysis.video import default_paths

    t, u, probe = simulated_probe()
    scene = Scene(shape=(48, 192), column0=96.0, cnr=20.0, seed=1)
    r = render(t, u, frame_rate, n_frames, scene, t_start=t[-1] - (n_frames + 2) / frame_rate)
    write_container(path, r.frames, frame_rate, crf=18)
    geom = scene.geometry(probe, frame_rate, beta=0.1, description=(
        "SYNTHETIC video rendered by bowsim from a base-model run (beta 0.1, v_b 0.05 m/s, "
        f"F 0.4 N, last {n_frames} frames of 0.4 s) at CNR 20"))
    outputs.write_text(default_paths(str(path))[0], geom.to_yaml())
    return geom
